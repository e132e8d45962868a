"""The full stack in lockstep is a fixed function of its inputs: `make run CLOCK=lockstep` on the
paper's circle, 140 s, writes a log.csv whose SHA-256 is pinned here for each plant.

The hashes were taken before the architecture redesign (issue 12) and held through it. A change
that is meant to alter the robot's behaviour (a law, a plant, the firmware, the log's columns)
updates them in the same commit and says why; any other change must leave them as they are.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest
from simhost import REPO

LOG_SHA256 = {
    "analytic": "800160c6f0eeaf9a9ada119f9360dd12cd30e64d79dcc9a29bb61f053dcc6e95",
    "pymunk": "c3069b2768d602e46c7e20e7a574b6f181fffd47012478ebeff43436e1a89fd1",
}


@pytest.mark.parametrize("plant", sorted(LOG_SHA256))
def test_lockstep_circle_log_is_byte_identical_to_the_pinned_run(plant, tmp_path):
    out = tmp_path / "run"
    host = [sys.executable, "-m", "host", "run", "--port", "{port}", "--trajectory", "circle"]
    host += ["--scenario", "circle", "--controller", "proposed", "--duration", "140", "--out", str(out)]
    emulator = [sys.executable, "-m", "sim_mcu.with_host", "--clock", "lockstep", "--plant", plant]
    res = subprocess.run(
        [*emulator, "--scenario", "circle", "--", *host],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert hashlib.sha256((out / "log.csv").read_bytes()).hexdigest() == LOG_SHA256[plant]
