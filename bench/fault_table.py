"""make faults: the paper's circle on the full stack (lockstep, analytic plant) with byte faults
on the wire, at 0, 0.1, 1 and 5 % of the bytes in each direction (half dropped, half corrupted),
and the tracking indices and losses for each. Prints a Markdown table (the README has it)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RATES = (0.0, 0.001, 0.01, 0.05)


def run(rate: float, out: Path, duration_s: float) -> dict:
    half = f"{rate / 2:g}"
    cmd = [
        sys.executable, "-m", "sim_mcu.with_host", "--clock", "lockstep",
        "--fault-drop", half, "--fault-corrupt", half, "--",
        sys.executable, "-m", "host", "run", "--port", "{port}", "--duration", f"{duration_s:g}", "--out", str(out),
    ]  # fmt: skip
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return {"exit": done.returncode, "summary": summary}


def main() -> int:
    duration_s = float(sys.argv[1]) if len(sys.argv) > 1 else 140.0
    print(f"circle, {duration_s:g} s, full stack in lockstep; a fault rate is per byte and direction")
    print()
    print(
        "| bytes damaged | I(xr−x) [m] | I(yr−y) [m] | lost SAMPLEs | host receive errors | MCU CRC + framing errors | watchdog flags | exit |"
    )
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="faults-") as tmp:
        for rate in RATES:
            got = run(rate, Path(tmp) / f"r{rate}", duration_s)
            s = got["summary"]
            if s is None:
                print(f"| {rate * 100:g} % | — | — | — | — | — | — | {got['exit']} |")
                continue
            tr, lp, ln = s["tracking"], s["loop"], s["link"]
            mcu = ln["mcu_stats"]
            mcu_err = f"{mcu['crc_errors'] + mcu['framing_errors']}" if mcu else "n/a"
            print(
                f"| {rate * 100:g} % | {tr['I_x']:.4f} | {tr['I_y']:.4f} | {lp['lost_samples']} of "
                f"{tr['samples'] + lp['lost_samples']} | {ln['decoder']['errors']} | {mcu_err} | "
                f"{lp['watchdog_flags']} | {got['exit']} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
