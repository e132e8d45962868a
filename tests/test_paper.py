"""The paper's figures as `make paper` reproduces them: Table 1's proposed controller on the
circle, the square's corner peaks, and the command's outputs (a quick run)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from simhost import REPO

from experiments.paper import square_corners
from experiments.simulate import simulate
from host.control.gains import load_settings
from host.control.registry import make_controller
from model.robot import load_robot
from model.scenario import load_scenario

ROBOT, SETTINGS = load_robot(), load_settings()


@pytest.mark.parametrize("name", ["proposed", "proposed-ec"])
def test_proposed_controller_reaches_table_1_on_the_circle(name):
    """Paper: I(xr − x) = 0.0239, I(yr − y) = 0.0099; measured 0.0216 and 0.0090 (−10 %, −9 %)."""
    res = simulate(make_controller(name, ROBOT, SETTINGS), ROBOT, load_scenario("circle"))
    assert res.metrics.index_x == pytest.approx(0.0239, rel=0.20)
    assert res.metrics.index_y == pytest.approx(0.0099, rel=0.20)
    weights = [abs(r[k]) for r in res.rows for k in ("U1", "U2", "U3")]
    assert max(weights) < 1.0


def test_square_errors_peak_only_at_the_corners():
    square = load_scenario("square")
    res = simulate(make_controller("proposed", ROBOT, SETTINGS), ROBOT, square)
    corners = square_corners(res, square)
    assert corners["corners_s"] == [60.0, 120.0, 180.0, 240.0]
    # measured: 0.180 m after each corner, at most 0.0004 m in the 10 s before it
    assert all(p > 0.1 for p in corners["peak_after_corner_m"])
    assert all(b < 0.005 for b in corners["max_before_corner_m"])
    # every peak of the error, over the whole run, is right after the start or a corner
    assert corners["peaks_s"] and all(corners["peaks_at_corners"]), corners["peaks_s"]
    assert len(corners["peaks_s"]) >= 5


def test_paper_command_writes_the_report_and_results(tmp_path):
    out = tmp_path / "paper"
    r = subprocess.run(
        [sys.executable, "-m", "experiments", "paper", "--quick", "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    results = json.loads((out / "results.json").read_text())
    for who in ("proposed", "mlp"):
        for key in ("I_x", "I_y", "weights"):
            assert isinstance(results["table1"][who][key], int | float)
    assert results["table1"]["proposed"]["weights"] == 3
    assert set(results["sweep"]["controllers"]) == {"proposed", "proposed-ec", "mlp", "pi", "computed-torque"}
    report = (out / "report.md").read_text()
    assert "## Table 1" in report and "## Robustness sweep" in report
    for png in ("fig5_circle_proposed.png", "fig6_square.png", "fig9_experiment.png", "sweep.png"):
        assert (out / png).stat().st_size > 10_000
