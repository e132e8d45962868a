"""The full stack in lockstep is a fixed function of its inputs: `make run CLOCK=lockstep` on the
paper's circle, 140 s, writes a log.csv whose SHA-256 is pinned here for each plant.

The pinned runs give I(xr-x), I(yr-y) = 0.021572, 0.009006 (analytic) and 0.021816, 0.0084147
(pymunk). A change that is meant to alter the robot's behaviour (a law, a plant, the firmware,
the log's columns) updates them in the same commit and says why; any other change must leave
them as they are.
"""

from __future__ import annotations

import hashlib

import pytest

LOG_SHA256 = {
    "analytic": "af1d36143b9196c4b31270c720e26a5c3ab14fe130cb96c0441712b7a91daec9",
    "pymunk": "218999841c53da0de237f6c435fcdc476ed808ad982c8f9895bd7feecea5bde9",
}


@pytest.mark.parametrize("plant", sorted(LOG_SHA256))
def test_lockstep_circle_log_is_byte_identical_to_the_pinned_run(plant, lockstep_circle):
    code, _, err, out = lockstep_circle(plant)
    assert code == 0, err[-2000:]
    assert hashlib.sha256((out / "log.csv").read_bytes()).hexdigest() == LOG_SHA256[plant]
