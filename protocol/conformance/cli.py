"""python -m protocol.conformance --port PORT: check a device against protocol v1 (SPEC.md).

Each check prints one line, ``PASS``, ``FAIL`` or ``SKIP``, its name and what it measured; the
process exits 0 when no check failed, 1 when one did and 2 when the port cannot be opened.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import TextIO

from protocol.conformance import CHECKS, NAMES
from protocol.conformance.harness import CheckFailed, Device, Skipped, reset_hook
from protocol.link import DEFAULT_BAUD, LinkError, LinkPortError


def run_checks(dev: Device, names: list[str], out: TextIO = sys.stdout) -> tuple[int, int, int]:
    """Run the named checks (hello always first); returns (passed, failed, skipped)."""
    passed = failed = skipped = 0
    width = max(map(len, NAMES))
    for check, name in zip(CHECKS, NAMES, strict=True):
        if name not in names and name != "hello":
            continue
        try:
            measured = check(dev)
            passed += 1
            print(f"PASS {name:<{width}}  {measured}", file=out, flush=True)
        except Skipped as exc:
            skipped += 1
            print(f"SKIP {name:<{width}}  {exc}", file=out, flush=True)
        except LinkPortError as exc:
            failed += 1
            print(f"FAIL {name:<{width}}  {exc}", file=out, flush=True)
            print("conformance: the port failed; the other checks were not run", file=out)
            return passed, failed, skipped
        except (CheckFailed, LinkError, OSError) as exc:
            failed += 1
            print(f"FAIL {name:<{width}}  {exc}", file=out, flush=True)
            if name == "hello":
                print(
                    "conformance: the device does not speak protocol v1; the other checks were not run",
                    file=out,
                )
                return passed, failed, skipped
            with contextlib.suppress(CheckFailed, LinkError, OSError):
                dev.settle()
    return passed, failed, skipped


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m protocol.conformance", description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", required=True, help="serial port or pyserial URL")
    ap.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    ap.add_argument("--reset-cmd", help="shell command that resets the device (for the boot_id check)")
    ap.add_argument("--reset-pid", type=int, help="reset by sending SIGUSR1 to this process (the emulator)")
    ap.add_argument("--only", help=f"comma-separated checks to run (hello always runs): {', '.join(NAMES)}")
    args = ap.parse_args(argv)
    names = NAMES if not args.only else [n.strip() for n in args.only.split(",")]
    unknown = [n for n in names if n not in NAMES]
    if unknown:
        print(
            f"conformance: error: unknown check {', '.join(unknown)}; known: {', '.join(NAMES)}",
            file=sys.stderr,
        )
        return 2
    try:
        dev = Device.open(args.port, args.baud, reset_hook(args.reset_cmd, args.reset_pid))
    except LinkError as exc:
        print(f"conformance: error: {exc}", file=sys.stderr)
        return 2
    with dev:
        passed, failed, skipped = run_checks(dev, names)
        try:
            if dev.info is not None:  # it speaks the protocol
                dev.settle()
        except (CheckFailed, LinkError, OSError) as exc:
            print(f"conformance: could not restore the defaults: {exc}", file=sys.stderr)
    print(f"conformance: {passed} passed, {failed} failed, {skipped} skipped")
    return 0 if failed == 0 else 1
