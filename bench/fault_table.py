"""make faults: the paper's circle on the full stack (lockstep, analytic plant) with byte faults
on the wire, at 0, 0.1, 1, 5, 10 and 20 % of the bytes in each direction (half dropped, half
corrupted), and the tracking indices and losses for each. Prints a Markdown table (the README has
it), then each index as a multiple of the fault-free one. Exit 1 when a run did not exit 0.

    python bench/fault_table.py [DURATION_S] [--rates 0.1,0.2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RATES = (0.0, 0.001, 0.01, 0.05, 0.10, 0.20)


def run(rate: float, out: Path, duration_s: float) -> dict:
    half = f"{rate / 2:g}"
    cmd = [
        sys.executable, "-m", "sim_mcu.with_host", "--clock", "lockstep",
        "--fault-drop", half, "--fault-corrupt", half, "--",
        sys.executable, "-m", "host", "run", "--port", "{port}", "--duration", f"{duration_s:g}", "--out", str(out),
    ]  # fmt: skip
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    if summary is not None and not summary["tracking"]["samples"]:
        summary = None  # set up, but never ran: the outcome says why
    why = done.stderr.strip().splitlines()[-1] if done.returncode and done.stderr.strip() else ""
    return {"exit": done.returncode, "summary": summary, "why": why}


def row(rate: float, got: dict) -> str:
    s = got["summary"]
    if s is None:
        return f"| {rate * 100:g} % | — | — | — | — | — | — | {got['exit']} |"
    tr, lp, ln = s["tracking"], s["loop"], s["link"]
    mcu = ln["mcu_stats"]
    mcu_err = f"{mcu['crc_errors'] + mcu['framing_errors']}" if mcu else "n/a"
    return (
        f"| {rate * 100:g} % | {tr['I_x']:.4f} | {tr['I_y']:.4f} | {lp['lost_samples']} of "
        f"{tr['samples'] + lp['lost_samples']} | {ln['decoder']['errors']} | {mcu_err} | "
        f"{lp['watchdog_flags']} | {got['exit']} |"
    )


def rates_arg(text: str) -> tuple[float, ...]:
    try:
        rates = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"rates must be numbers separated by commas, got {text!r}") from None
    if not all(0.0 <= r <= 1.0 for r in rates):
        raise argparse.ArgumentTypeError(f"rates must be 0..1, got {text!r}")
    return rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/fault_table.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("duration_s", nargs="?", type=float, default=140.0, help="run time of each run, s")
    ap.add_argument("--rates", type=rates_arg, default=RATES, help="fault rates, e.g. 0,0.1")
    args = ap.parse_args(argv)
    print(f"circle, {args.duration_s:g} s, full stack in lockstep; a fault rate is per byte and direction")
    print()
    print(
        "| bytes damaged | I(xr−x) [m] | I(yr−y) [m] | lost SAMPLEs | host receive errors | MCU CRC + framing errors | watchdog flags | exit |"
    )
    print("|---|---|---|---|---|---|---|---|")
    results = {}
    with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
        for rate in args.rates:
            results[rate] = run(rate, Path(tmp) / f"r{rate}", args.duration_s)
            print(row(rate, results[rate]), flush=True)
    print()
    nominal = (results.get(0.0) or {}).get("summary")
    for rate, got in results.items():
        if rate and nominal and got["summary"]:
            ratio = [got["summary"]["tracking"][k] / nominal["tracking"][k] for k in ("I_x", "I_y")]
            print(f"{rate * 100:g} %: I(xr−x) {ratio[0]:.2f}x, I(yr−y) {ratio[1]:.2f}x the fault-free run")
    failed = [rate for rate, got in results.items() if got["exit"] != 0]
    for rate in failed:
        got = results[rate]
        print(f"fault_table: the run at {rate * 100:g} % exited {got['exit']}: {got['why']}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
