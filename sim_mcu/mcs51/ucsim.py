"""python -m sim_mcu.mcs51.ucsim: the firmware on a real 8-bit core, an 8052 simulated by ucsim's s51.

    python -m sim_mcu.mcs51.ucsim --link /tmp/robot8 [--image build/mcs51/firmware.ihx] [--xtal-mhz 36.864]
    python -m sim_mcu.mcs51.ucsim --measure [--image build/mcs51/firmware.ihx]

`make firmware-8bit` builds the images (firmware/mcs51/README.md). With --link, s51 runs one with
its UART on a pty and prints `READY LINK -> /dev/pts/N`; it is held back to real time whenever it
runs ahead (sim_mcu/mcs51/s51.py). SIGUSR1 power-cycles the 8052 (the data EEPROM keeps what the
firmware wrote), SIGINT or SIGTERM stop it with a one-line summary. --measure prints the
worst-case cycles of the interrupts and of handling one frame, and the PIC16F877 estimate
(sim_mcu/mcs51/cycles.py). Bad arguments get a one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from model.cli import OneLineParser, UsageError
from sim_mcu.mcs51.cycles import measure
from sim_mcu.mcs51.s51 import DEFAULT_IMAGE, DEFAULT_XTAL_HZ, Bridge, UcsimError
from sim_mcu.pty_link import LinkError, PtyLink


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m sim_mcu.mcs51.ucsim", description=__doc__.split("\n\n")[0])
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--link", type=Path, help="symlink to create for the pty, e.g. /tmp/robot8")
    mode.add_argument("--measure", action="store_true", help="worst-case cycles and the PIC16F877 estimate")
    p.add_argument("--image", type=Path, default=DEFAULT_IMAGE, help="Intel HEX image (make firmware-8bit)")
    p.add_argument("--xtal-mhz", type=float, default=DEFAULT_XTAL_HZ / 1e6, help="the image's crystal")
    return p


def _serve(image: Path, xtal_hz: int, link_path: Path) -> int:
    if not link_path.parent.is_dir():
        raise UsageError(f"--link {link_path}: folder {link_path.parent} does not exist")
    link = PtyLink(link_path)
    try:
        bridge = Bridge(image, xtal_hz, link)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: bridge.stop())
        signal.signal(signal.SIGUSR1, lambda *_: bridge.request_reset())
        print(f"READY {link_path} -> {link.pty_name}", flush=True)
        summary = bridge.run()
    finally:
        link.close()
    print(summary.line(), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        xtal_hz = round(args.xtal_mhz * 1e6)
        if not 1_000_000 <= xtal_hz <= 40_000_000:
            raise UsageError(f"--xtal-mhz must be 1..40, got {args.xtal_mhz:g}")
        if args.measure:
            print(measure(args.image, xtal_hz))
            return 0
        return _serve(args.image, xtal_hz, args.link)
    except (UsageError, UcsimError, LinkError, OSError) as exc:
        print(f"sim_mcu.mcs51.ucsim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
