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
