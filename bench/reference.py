"""The yardstick of `make bench`: the machine's cores and load, and a fixed pure-Python loop
timed in the same run, against which every CPU-bound figure is also given.

A figure divided by the reference is "reference iterations": how many iterations of the loop
below the same work costs. On a faster or less loaded machine both shrink together, so the ratio
holds where the raw figure does not.
"""

from __future__ import annotations

import gc
import os
import statistics
import time

REF_ITERATIONS = 200_000


def reference_loop(n: int) -> float:
    """The reference workload: float multiply-adds, an int mask and a loop, all interpreted."""
    acc = 0.0
    for i in range(n):
        acc += (i & 7) * 0.5
    return acc


def reference_ns(rounds: int = 7) -> float:
    """Median wall time of one iteration of reference_loop, ns."""
    times = []
    gc.disable()
    try:
        for _ in range(rounds):
            start = time.perf_counter_ns()
            reference_loop(REF_ITERATIONS)
            times.append((time.perf_counter_ns() - start) / REF_ITERATIONS)
    finally:
        gc.enable()
    return statistics.median(times)


def machine() -> dict[str, object]:
    """Cores (all, and usable by this process), load average and the CPU's model name."""
    model = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cores": os.cpu_count(),
        "usable_cores": len(os.sched_getaffinity(0)),
        "cpu": model,
        "load_avg_1m": os.getloadavg()[0],
    }
