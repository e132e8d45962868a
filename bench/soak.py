"""make soak [DURATION=3600]: the full stack in real time for DURATION s of run time, with the
pymunk plant, watched for leaks and losses.

`python bench/soak.py --duration S [--out DIR] [-- HOST_RUN_OPTIONS ...]` starts a fresh emulator
(`sim_mcu.with_host`'s, realtime clock, pymunk plant) and `python -m host run` on the paper's
circle, samples both processes' RSS every 10 s, and at the end writes DIR/soak.json and prints it:
each process's RSS growth after the first minute of run time, late commands, watchdog trips, lost
SAMPLEs and log.csv's rows against the SAMPLEs the host counted. Exit 0 when the host completed,
both growths are under 1 MB and rows equal samples; 1 otherwise; 2 on bad arguments.

RSS is only compared while the control loop runs (run time in the log from 60 s to 1 s before
the loop ended): after it the host draws the plot, whose imports alone take tens of MB.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import psutil

from sim_mcu.with_host import EmulatorDidNotStart, emulator

REPO = Path(__file__).resolve().parent.parent
SAMPLE_EVERY_S = 10.0
WARMUP_S = 60.0  # run time before the RSS baseline: imports, caches and buffers settle
END_MARGIN_S = 1.0  # samples this close to the end may see the host's shut-down
MAX_GROWTH_B = 1 << 20
MB = float(1 << 20)


def last_run_time_s(log: Path) -> float | None:
    """Run time (column t) of log.csv's last complete row, or None before the first."""
    try:
        with log.open("rb") as f:
            header = f.readline().decode().rstrip("\n").split(",")
            header_end = f.tell()
            f.seek(max(header_end, f.seek(0, os.SEEK_END) - 4096))
            lines = f.read().split(b"\n")[:-1]  # the last piece has no newline yet, or is empty
    except (OSError, UnicodeDecodeError):
        return None
    for line in reversed(lines):
        cells = line.decode(errors="replace").split(",")
        if len(cells) == len(header):
            try:
                return float(cells[header.index("t")])
            except ValueError:
                return None
    return None


def rss_b(pid: int) -> int | None:
    try:
        return psutil.Process(pid).memory_info().rss
    except psutil.Error:
        return None


def sample_until_exit(host: subprocess.Popen, emulator_pid: int, log: Path) -> list[dict]:
    """One sample every SAMPLE_EVERY_S while the host runs: wall and run time, both RSS, load."""
    samples = []
    start = time.monotonic()
    while host.poll() is None:
        samples.append(
            {
                "wall_s": round(time.monotonic() - start, 1),
                "run_s": last_run_time_s(log),
                "host_rss_b": rss_b(host.pid),
                "emulator_rss_b": rss_b(emulator_pid),
                "load_1min": os.getloadavg()[0],
            }
        )
        with contextlib.suppress(subprocess.TimeoutExpired):
            host.wait(SAMPLE_EVERY_S)
    return samples


def growth(samples: list[dict], key: str, end_s: float) -> dict[str, float | int | None]:
    """RSS growth over the loop's steady part (run time WARMUP_S to END_MARGIN_S before end_s,
    where the loop ended): largest minus first sample, the last minus the first, and the
    least-squares slope per hour of wall time."""
    steady = [
        s
        for s in samples
        if s["run_s"] is not None and WARMUP_S <= s["run_s"] < end_s - END_MARGIN_S and s[key] is not None
    ]
    if len(steady) < 2:
        return {"samples": len(steady), "growth_b": None, "last_minus_first_b": None, "slope_mb_per_h": None}
    base = steady[0][key]
    xs = [s["wall_s"] for s in steady]
    ys = [s[key] for s in steady]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum((x - mx) ** 2 for x in xs)
    return {
        "samples": len(steady),
        "baseline_mb": round(base / MB, 2),
        "growth_b": max(ys) - base,
        "last_minus_first_b": ys[-1] - base,
        "slope_mb_per_h": round(slope * 3600 / MB, 3),
    }


def count_log(log: Path) -> dict[str, int]:
    """log.csv's complete rows, and the SAMPLE periods they span (the tick wraps at 65536)."""
    with log.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    ticks = [int(r["tick"]) for r in rows]
    spanned = 1 + sum((b - a) % 65536 for a, b in zip(ticks, ticks[1:], strict=False)) if ticks else 0
    return {"rows": len(rows), "ticks_spanned": spanned}


def soak(duration_s: float, out: Path, host_options: list[str]) -> dict:
    run_dir = out / "run"
    emu_args = ["--clock", "realtime", "--plant", "pymunk", "--scenario", "circle"]
    host_cmd = [sys.executable, "-m", "host", "run", "--trajectory", "circle", "--scenario", "circle"]
    host_cmd += ["--duration", f"{duration_s:g}", "--out", str(run_dir), *host_options]
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    with emulator(emu_args) as emu, (out / "host.log").open("w", encoding="utf-8") as host_log:
        host = subprocess.Popen(
            [*host_cmd, "--port", str(emu.link)], cwd=REPO, stdout=host_log, stderr=subprocess.STDOUT
        )
        try:
            samples = sample_until_exit(host, emu.process.pid, run_dir / "log.csv")
        finally:
            if host.poll() is None:  # interrupted: the host saves and stops the motors
                host.terminate()
                host.wait()
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text("utf-8")) if summary_path.exists() else None
    end_s = last_run_time_s(run_dir / "log.csv") or duration_s  # a run that died ended early
    report: dict = {
        "duration_s": duration_s,
        "started": started,
        "cores": os.cpu_count(),
        "host_exit": host.returncode,
        "emulator": emu.summary.splitlines()[-1] if emu.summary else "",
        "host_rss": growth(samples, "host_rss_b", end_s),
        "emulator_rss": growth(samples, "emulator_rss_b", end_s),
        "load_1min": {
            "mean": round(sum(s["load_1min"] for s in samples) / max(1, len(samples)), 2),
            "max": max((s["load_1min"] for s in samples), default=None),
        },
    }
    if summary is not None:
        loop, mcu = summary["loop"], summary["link"]["mcu_stats"] or {}
        report |= {
            "run_s": summary["duration_s"],
            "outcome": summary["outcome"],
            "samples": summary["tracking"]["samples"],
            "lost_samples": loop["lost_samples"],
            "skipped_samples": summary["link"]["skipped_samples"],
            "reboots": loop["reboots"],
            "late_commands": mcu.get("late_commands"),
            "late_flags": loop["late_flags"],
            "watchdog_trips": mcu.get("watchdog_trips"),
            "watchdog_flags": loop["watchdog_flags"],
            "host_receive_errors": summary["link"]["decoder"]["errors"],
            "latency_ms": loop["latency_ms"],
            "I_x": summary["tracking"]["I_x"],
            "I_y": summary["tracking"]["I_y"],
            **count_log(run_dir / "log.csv"),
        }
    report["rss_samples"] = samples
    return report


def verdict(report: dict) -> list[str]:
    """What failed, one line each; empty when the soak passed."""
    failed = []
    if report["host_exit"] != 0:
        failed.append(f"the host exited {report['host_exit']} ({report.get('outcome', 'no summary')})")
    for who in ("host", "emulator"):
        got = report[f"{who}_rss"]["growth_b"]
        if got is None:
            failed.append(f"{who} RSS: too few samples after the first minute (run longer than 80 s)")
        elif got >= MAX_GROWTH_B:
            failed.append(f"{who} RSS grew by {got / MB:.2f} MB after the first minute (limit 1 MB)")
    if "rows" in report and report["rows"] != report["samples"]:
        failed.append(f"log.csv has {report['rows']} rows for {report['samples']} samples")
    return failed


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--") if "--" in argv else len(argv)
    ap = argparse.ArgumentParser(prog="bench/soak.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="run time, s (default 3600)")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "soak", help="output folder")
    args = ap.parse_args(argv[:cut])
    if args.duration <= WARMUP_S + 2 * SAMPLE_EVERY_S:
        print(f"soak: error: --duration must exceed {WARMUP_S + 2 * SAMPLE_EVERY_S:g} s", file=sys.stderr)
        return 2
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"soak: error: --out {args.out}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"soak: {args.duration:g} s in real time, pymunk plant; outputs in {args.out}", flush=True)
    try:
        report = soak(args.duration, args.out, argv[cut + 1 :])
    except EmulatorDidNotStart as exc:
        print(f"soak: error: {exc} (is the firmware flashed? make flash)", file=sys.stderr)
        return 2
    failed = verdict(report)
    report["failed"] = failed
    (args.out / "soak.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(json.dumps({k: v for k, v in report.items() if k != "rss_samples"}, indent=2))
    for line in failed:
        print(f"soak: FAILED: {line}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
