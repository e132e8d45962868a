"""The host loop's bounded timing statistics and its retry policy for requests."""

from __future__ import annotations

import math
import random

import pytest

from host import run as loop
from host.timings import Timings
from protocol.link import LinkTimeout


def exact_quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[max(1, math.ceil(q * len(ordered))) - 1]


def test_timings_quantiles_are_within_one_percent_and_the_max_is_exact():
    rng = random.Random(5)
    values = [rng.lognormvariate(math.log(0.016), 0.4) for _ in range(20_000)]
    values += [0.0, 3e-7, 0.153]  # below the floor, and one outlier
    t = Timings()
    for v in values:
        t.add(v)
    assert t.count == len(values)
    assert t.last_s == 0.153
    assert t.max_s == max(values)
    for q in (0.5, 0.9, 0.99):
        exact = exact_quantile(values, q)
        assert exact <= t.quantile_s(q) <= exact * 1.0101
    assert t.quantile_s(1.0) == max(values)


def test_timings_memory_does_not_grow_with_the_number_of_values():
    t = Timings()
    for i in range(200_000):
        t.add(0.010 + 1e-9 * (i % 1000))  # 200,000 values within 0.01 %: one or two bins
    assert len(t._bins) <= 2
    s = t.summary_ms()
    assert s["p50"] == pytest.approx(10.0, rel=0.011)


def test_empty_timings_report_nan():
    s = Timings().summary_ms()
    assert all(math.isnan(v) for v in s.values())


class Flaky:
    """A request whose first `failures` tries time out; records each try's timeout."""

    def __init__(self, failures: int) -> None:
        self.failures = failures
        self.timeouts_s: list[float] = []

    def __call__(self, timeout_s: float) -> str:
        self.timeouts_s.append(timeout_s)
        if len(self.timeouts_s) <= self.failures:
            raise LinkTimeout("no answer")
        return "answer"


def test_a_clean_line_gives_up_after_the_short_policy():
    call = Flaky(failures=10_000)
    with pytest.raises(LinkTimeout):
        loop.asked(call, 1.0)
    assert len(call.timeouts_s) == loop.ASK_ATTEMPTS
    assert sum(call.timeouts_s) == pytest.approx(1.0)


def test_a_line_that_damaged_frames_is_asked_again_for_longer():
    call = Flaky(failures=300)  # 20 % of bytes damaged: hundreds of tries before one gets through
    assert loop.asked(call, 1.0, noisy=lambda: True) == "answer"
    assert len(call.timeouts_s) == 301
    give_up = Flaky(failures=10_000)
    with pytest.raises(LinkTimeout):
        loop.asked(give_up, 1.0, noisy=lambda: True)
    assert len(give_up.timeouts_s) == loop.ASK_ATTEMPTS + loop.NOISY_ATTEMPTS
    assert sum(give_up.timeouts_s[loop.ASK_ATTEMPTS :]) == pytest.approx(loop.NOISY_TIMEOUT_S)


def test_the_short_policy_answers_without_the_long_one():
    call = Flaky(failures=3)
    assert loop.asked(call, 1.0, noisy=lambda: True) == "answer"
    assert len(call.timeouts_s) == 4
