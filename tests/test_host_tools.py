"""The host-side tools against the emulator and against devices that are not a robot."""

from __future__ import annotations

import subprocess
import sys

import pytest
from simhost import REPO, Sim


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=120)


@pytest.fixture
def sim(tmp_path):
    s = Sim(tmp_path)
    yield s
    s.close()


def test_conformance_fails_against_a_loopback_that_is_no_robot():
    res = run("-m", "protocol.conformance", "--port", "loop://")
    assert res.returncode == 1
    assert "FAIL hello" in res.stdout


def test_probe_drives_the_wheels_forward_at_the_expected_speed(sim):
    res = run("-m", "host.probe", "--port", str(sim.link), "--duty", "400", "400", "--seconds", "1.5")
    assert res.returncode == 0, res.stderr
    speeds = [
        float(line.split(":")[1].split("rad/s")[0])
        for line in res.stdout.splitlines()
        if line.startswith("wheel")
    ]
    # Steady state r u/(N Kb) for u = 400/1000 * 24 V: 1.188 rad/s; the start-up transient
    # takes a little off the mean.
    assert speeds and all(1.11 < s < 1.195 for s in speeds)


@pytest.mark.parametrize("tool", ["host.probe", "protocol.conformance"])
def test_a_wrong_port_gets_one_line_naming_it(tool):
    res = run("-m", tool, "--port", "/dev/ttyUSB-not-there")
    assert res.returncode == 2
    assert "/dev/ttyUSB-not-there" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_with_host_runs_a_command_against_a_fresh_emulator_and_passes_its_exit_code():
    res = run(
        "-m",
        "sim_mcu.with_host",
        "--clock",
        "lockstep",
        "--",
        sys.executable,
        "-m",
        "host.probe",
        "--port",
        "{port}",
        "--seconds",
        "0.5",
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("READY ") and lines[-1].startswith("sim_mcu: virtual ")
    assert any(line.startswith("STATS ") for line in lines)
    res = run("-m", "sim_mcu.with_host", "--", sys.executable, "-c", "raise SystemExit(3)")
    assert res.returncode == 3


def test_probe_refuses_out_of_range_arguments_without_a_traceback():
    for args in (["--duty", "40000", "0"], ["--period-ms", "300"]):
        res = run("-m", "host.probe", "--port", "loop://", *args)
        assert res.returncode == 2 and "must be" in res.stderr and "Traceback" not in res.stderr
