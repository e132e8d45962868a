"""make soak's judgement (bench/soak.py): RSS growth is taken over the control loop's steady part
only, the log's progress is read from its last complete row, and a leak or a row count that
differs from the samples fails the soak."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import soak  # noqa: E402

MB = 1 << 20


def samples(rss_b: list[int], every_s: float = 10.0) -> list[dict]:
    return [
        {"wall_s": i * every_s, "run_s": i * every_s, "host_rss_b": rss, "emulator_rss_b": 30 * MB}
        for i, rss in enumerate(rss_b)
    ]


def test_growth_ignores_the_first_minute_and_the_shut_down():
    # start-up growth before 60 s, then flat, then the plot's imports after the loop ended
    rss = [10 * MB, 40 * MB, 50 * MB, 52 * MB, 53 * MB, 54 * MB, 55 * MB, 55 * MB, 55 * MB, 55 * MB, 90 * MB]
    got = soak.growth(samples(rss), "host_rss_b", end_s=100.0)
    assert got["samples"] == 4 and got["growth_b"] == 0 and got["slope_mb_per_h"] == 0.0


def test_a_steady_leak_is_measured_from_the_largest_sample():
    rss = [50 * MB] * 7 + [50 * MB + k * MB // 2 for k in range(1, 8)]
    got = soak.growth(samples(rss), "host_rss_b", end_s=200.0)
    assert got["growth_b"] == 7 * MB // 2 and got["slope_mb_per_h"] == 180.0


def test_the_log_progress_is_its_last_complete_row(tmp_path):
    log = tmp_path / "log.csv"
    assert soak.last_run_time_s(log) is None
    log.write_text("tick,seq,t,x\n1,0,0.0,1.5\n2,1,0.016,1.6\n3,2,0.0")  # the last row is being written
    assert soak.last_run_time_s(log) == 0.016


def test_the_verdict_names_each_failure():
    report = {
        "host_exit": 0,
        "host_rss": {"growth_b": 2 * MB},
        "emulator_rss": {"growth_b": 1000},
        "rows": 10,
        "samples": 11,
    }
    failed = soak.verdict(report)
    assert len(failed) == 2
    assert "host RSS grew by 2.00 MB" in failed[0] and "10 rows for 11 samples" in failed[1]
    report |= {"host_rss": {"growth_b": MB - 1}, "rows": 11}
    assert soak.verdict(report) == []
