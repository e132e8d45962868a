"""The elementwise operations the laws are written with, for one robot or for N at once.

Every law (the controllers, odometry, encoder counts, duty quantization, the analytic plant) is
written once against an `Ops`: `SCALAR` runs it on Python floats with `math` (the host's 16 ms
loop, where a numpy call on a float costs about 20 times a `math` call), `ARRAY` on numpy arrays
of shape (N,) (the batch engine). The arithmetic operators work on both; only the functions
below differ.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np


class Ops(NamedTuple):
    sin: Any
    cos: Any
    tanh: Any
    exp: Any
    hypot: Any
    floor: Any  # to an integer count (int for SCALAR, int64 for ARRAY)
    round: Any  # half to even, to an integer
    clip: Any  # clip(x, lo, hi)
    where: Any  # where(condition, a, b)
    wrap: Any  # an angle to within π of 0 (the two differ only at an exact ±π)
    full: Any  # full(n, value): n copies of value (just value for SCALAR)
    positive: Any  # positive(x): True when x (every element of it) is above 0


def _wrap_scalar(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


def _wrap_array(a: np.ndarray) -> np.ndarray:
    # π − ((π − a) mod 2π) lies in (−π, π]
    return math.pi - np.mod(math.pi - a, 2.0 * math.pi)


SCALAR = Ops(
    sin=math.sin,
    cos=math.cos,
    tanh=math.tanh,
    exp=math.exp,
    hypot=math.hypot,
    floor=math.floor,
    round=round,
    clip=lambda x, lo, hi: max(lo, min(hi, x)),
    where=lambda c, a, b: a if c else b,
    wrap=_wrap_scalar,
    full=lambda n, value: value,
    positive=lambda x: x > 0.0,
)

ARRAY = Ops(
    sin=np.sin,
    cos=np.cos,
    tanh=np.tanh,
    exp=np.exp,
    hypot=np.hypot,
    floor=lambda x: np.floor(x).astype(np.int64),
    round=lambda x: np.round(x).astype(np.int64),
    clip=np.clip,
    where=np.where,
    wrap=_wrap_array,
    full=lambda n, value: np.full(n, float(value)),
    positive=lambda x: bool(np.all(np.asarray(x) > 0.0)),
)


def ops_for(robots: int | None) -> Ops:
    """SCALAR for one robot as Python floats (robots None), ARRAY for that many robots."""
    return SCALAR if robots is None else ARRAY
