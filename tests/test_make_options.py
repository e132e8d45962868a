"""The make targets take the options `make help` lists, and pass them on (dry runs: make -n)."""

from __future__ import annotations

import subprocess

from simhost import REPO


def _dry(*args: str) -> str:
    r = subprocess.run(["make", "-n", *args], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_paper_and_atlas_take_quick_and_atlas_takes_controllers():
    assert "-m experiments paper --out runs/paper --quick" in _dry("paper", "QUICK=1")
    assert "--quick" not in _dry("paper")
    atlas = _dry("atlas", "QUICK=1", "CONTROLLERS=proposed,pi")
    assert "--quick" in atlas and "--controllers proposed,pi" in atlas


def test_help_lists_each_targets_variables():
    text = subprocess.run(["make", "help"], cwd=REPO, capture_output=True, text=True, timeout=60).stdout
    for variable in (
        "DURATION=",
        "CLOCK=",
        "TRAJECTORY=",
        "PLANT=",
        "CONTROLLER=",
        "OUT=",
        "LIVE=",
        "SWEEP_OUT=",
    ):
        assert variable in text, variable
    assert "make clean       remove build/" in text


def test_run_and_the_experiments_take_config_robot_and_set():
    run = " ".join(
        _dry("run", "CONFIG=my.toml", "ROBOT=bot.toml", "SET=proposed.kv=2 motor.ra_ohm=2.5").split()
    )
    emulator, host = run.split(" -- ")
    # the emulator simulates the robot: the robot file and its sections' overrides only
    assert "--robot bot.toml --set 'motor.ra_ohm=2.5'" in emulator and "proposed.kv" not in emulator
    assert "--config my.toml --robot bot.toml --set 'proposed.kv=2' --set 'motor.ra_ohm=2.5'" in host
    for target in ("paper", "atlas", "sweep"):
        dry = " ".join(_dry(target, "CONFIG=my.toml", "SET=pi.kp=3").split())
        assert "--config my.toml --set 'pi.kp=3'" in dry, target


def test_the_emulators_set_filter_names_the_robot_files_sections():
    from model.robot import SECTIONS

    makefile = (REPO / "Makefile").read_text()
    assert f"$(filter {' '.join(s + '.%' for s in SECTIONS)},$(SET))" in makefile


def test_paper_atlas_and_sweep_take_a_tls_scheduler_and_its_files():
    tls = ["SCHEDULER=tls://10.0.0.5:8786", "TLS_CA=ca.pem", "TLS_CERT=client.pem", "TLS_KEY=client.key"]
    for target in ("paper", "atlas", "sweep"):
        assert (
            "--scheduler tls://10.0.0.5:8786 --tls-ca ca.pem --tls-cert client.pem --tls-key client.key"
            in _dry(target, *tls)
        ), target
        assert "--tls-" not in _dry(target)
    text = subprocess.run(["make", "help"], cwd=REPO, capture_output=True, text=True, timeout=60).stdout
    assert all(v in text for v in ("TLS_CA=", "TLS_CERT=", "TLS_KEY="))


def test_believe_reaches_the_host_and_not_the_emulator():
    run = " ".join(
        _dry("run", "SET=motor.ra_ohm=2.5", "BELIEVE=motor.kt_Nm_per_A=0.03 robot.mass_kg=8").split()
    )
    emulator, host = run.split(" -- ")
    assert (
        "--set 'motor.ra_ohm=2.5'" in emulator and "kt_Nm_per_A" not in emulator and "mass_kg" not in emulator
    )
    assert "--set 'motor.ra_ohm=2.5' --believe 'motor.kt_Nm_per_A=0.03' --believe 'robot.mass_kg=8'" in host
    for target in ("paper", "atlas", "sweep"):
        dry = " ".join(_dry(target, "SET=pi.kp=3", "BELIEVE=motor.kt_Nm_per_A=0.03").split())
        assert "--set 'pi.kp=3' --believe 'motor.kt_Nm_per_A=0.03'" in dry, target
    text = subprocess.run(["make", "help"], cwd=REPO, capture_output=True, text=True, timeout=60).stdout
    assert "BELIEVE=" in text


def test_a_misspelt_trajectory_gets_the_trajectory_error_before_the_emulator_starts():
    lines = _dry("run", "TRAJECTORY=cirlce").splitlines()
    check = lines.index(".venv/bin/python -m model.scenario --what trajectory cirlce")
    assert check < next(k for k, line in enumerate(lines) if "-m sim_mcu.with_host" in line)
    r = subprocess.run(
        [".venv/bin/python", "-m", "model.scenario", "--what", "trajectory", "cirlce"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.startswith("error: unknown trajectory 'cirlce'; did you mean 'circle'?")
    assert r.stderr.count("\n") == 1
