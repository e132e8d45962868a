"""The full stack in lockstep is a fixed function of its inputs: `make run CLOCK=lockstep` on the
paper's circle, 140 s, writes a log.csv whose SHA-256 is pinned here for each plant.

The pinned runs give I(xr-x), I(yr-y) = 0.021567, 0.0089954 (analytic) and 0.021814, 0.0084115
(pymunk). A change that is meant to alter the robot's behaviour (a law, a plant, the firmware,
the log's columns) updates them in the same commit and says why; any other change must leave
them as they are.
"""

from __future__ import annotations

import hashlib

import pytest

LOG_SHA256 = {
    "analytic": "387421618f11f830c1df4f47ccca8a9be43aacc3e882cba3cd9935fb7ccf381f",
    "pymunk": "74d4690e64f949b58d6f8afc12806a0027330d83dffeadd6d3057ff0fcca6282",
}


@pytest.mark.parametrize("plant", sorted(LOG_SHA256))
def test_lockstep_circle_log_is_byte_identical_to_the_pinned_run(plant, lockstep_circle):
    code, _, err, out = lockstep_circle(plant)
    assert code == 0, err[-2000:]
    assert hashlib.sha256((out / "log.csv").read_bytes()).hexdigest() == LOG_SHA256[plant]
