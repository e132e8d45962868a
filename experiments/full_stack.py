"""The experiment on the full stack: the firmware in the emulator and `python -m host run` over the pty."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from experiments.configuration import DEFAULTS, Configuration
from model.config_file import REPO_ROOT
from sim_mcu.with_host import EmulatorDidNotStart, die_with_parent, emulator

POLL_S = 0.5  # how often the host's log is looked at for progress


class FullStackError(Exception):
    """The emulator or the host failed; the message says which and why."""


def experiment_full_stack(
    out: Path,
    duration_s: float,
    on_time: Callable[[float], None] = lambda _: None,
    config: Configuration = DEFAULTS,
) -> dict:
    """The experiment scenario through the firmware and the pty (lockstep, pymunk plant), with
    config's settings and robot, the host's outputs into out; returns its summary.json. on_time
    gets the run's time as the host's log grows."""
    emu_args = ["--clock", "lockstep", "--plant", "pymunk", "--scenario", "experiment"]
    emu_args += config.emulator_args()
    host_args = ["--trajectory", "experiment", "--duration", f"{duration_s:g}", *config.host_args()]
    return host_on_emulator(out, emu_args, host_args, "experiment", on_time)


def host_on_emulator(
    out: Path,
    emu_args: list[str],
    host_args: list[str],
    what: str,
    on_time: Callable[[float], None] = lambda _: None,
) -> dict:
    """`python -m host run HOST_ARGS --out OUT` against a fresh `python -m sim_mcu EMU_ARGS`;
    returns the host's summary.json. Raises FullStackError naming `what` when either fails."""
    try:
        with emulator(emu_args) as emu, tempfile.TemporaryDirectory(prefix="full-stack-") as tmp:
            host_err = Path(tmp) / "host.err"
            with host_err.open("w") as err:
                host = subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "host",
                        "run",
                        "--port",
                        str(emu.link),
                        *host_args,
                        "--out",
                        str(out),
                    ],
                    cwd=REPO_ROOT,
                    stdout=subprocess.DEVNULL,
                    stderr=err,
                    preexec_fn=die_with_parent,
                )
                while host.poll() is None:
                    time.sleep(POLL_S)
                    on_time(_logged_time(out / "log.csv"))
            if host.returncode != 0:
                raise FullStackError(f"{what}: the full-stack run failed: {_last_line(host_err)}")
    except EmulatorDidNotStart as exc:
        raise FullStackError(f"{what}: {exc}") from None
    return json.loads((out / "summary.json").read_text())


def _last_line(path: Path) -> str:
    lines = path.read_text(errors="replace").strip().splitlines()
    return lines[-1] if lines else "(no message)"


def _logged_time(log: Path) -> float:
    """The run time of the last whole row of a log.csv being written (0 before any)."""
    try:
        with log.open("rb") as f:
            header = f.readline().rstrip(b"\n").split(b",")
            f.seek(max(0, log.stat().st_size - 4096))
            lines = f.read().split(b"\n")[:-1]
        return float(lines[-1].split(b",")[header.index(b"t")]) if len(lines) > 1 else 0.0
    except (OSError, ValueError, IndexError):
        return 0.0
