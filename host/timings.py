"""Durations kept in bounded memory: a histogram with bins 1 % wide, so an hour of the loop's
timings (225,000 of each kind) costs a few KB instead of a list that grows with the run."""

from __future__ import annotations

import math

RESOLUTION = 0.01  # a bin's upper edge is 1 % above its lower edge
FLOOR_S = 1e-6  # every duration below 1 µs falls into the first bin
_LOG_STEP = math.log1p(RESOLUTION)


class Timings:
    """Count, last value, largest value and percentiles (to within 1 %) of durations in s."""

    def __init__(self) -> None:
        self._bins: dict[int, int] = {}
        self.count = 0
        self.last_s = math.nan
        self.max_s = math.nan

    def add(self, duration_s: float) -> None:
        k = 0 if duration_s <= FLOOR_S else math.ceil(math.log(duration_s / FLOOR_S) / _LOG_STEP)
        self._bins[k] = self._bins.get(k, 0) + 1
        self.count += 1
        self.last_s = duration_s
        if not duration_s <= self.max_s:  # also the first value (max_s is NaN)
            self.max_s = duration_s

    def quantile_s(self, q: float) -> float:
        """The upper edge of the bin holding the ceil(q·count)-th smallest duration (capped at the
        largest seen, so q = 1 is exact); NaN when empty."""
        if not self.count:
            return math.nan
        rank = max(1, math.ceil(q * self.count))
        seen = 0
        for k in sorted(self._bins):
            seen += self._bins[k]
            if seen >= rank:
                return min(self.max_s, FLOOR_S * math.exp(k * _LOG_STEP))
        return self.max_s

    def summary_ms(self) -> dict[str, float]:
        return {
            "p50": 1e3 * self.quantile_s(0.50),
            "p99": 1e3 * self.quantile_s(0.99),
            "max": 1e3 * self.max_s,
        }
