"""The sweep runner (experiments/dask_runner.py) on real Dask: a scheduler and workers started here on
127.0.0.1 give the local cluster's results, a lost worker loses nothing, a killed sweep resumes
computing only what was missing, and a killed sweep leaves no emulator or host behind. Every
process a test starts is stopped by its PID (its process group)."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from simhost import REPO

from experiments.atlas import full_stack as atlas_full_stack
from experiments.atlas import points as atlas
from experiments.atlas.run import run_atlas
from experiments.dask_runner import Task, run_sweep

DASK = Path(sys.executable).parent / "dask"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(args, cwd=REPO, start_new_session=True, **kw)


def _stop(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> None:
    """The process and everything in its process group."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
            proc.wait(timeout=20)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


class Cluster:
    def __init__(self, workers: int) -> None:
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        self.scheduler = _start(
            [
                str(DASK),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--no-dashboard",
                "--dashboard-address",
                "127.0.0.1:0",
            ],
            **quiet,
        )
        self.workers = [
            _start(
                [str(DASK), "worker", self.address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"]
                + ["--host", "127.0.0.1", "--name", f"w{i}"],
                **quiet,
            )
            for i in range(workers)
        ]
        from dask.distributed import Client

        with Client(self.address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)

    def close(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            _stop(proc)


@pytest.fixture
def cluster():
    c = Cluster(2)
    yield c
    c.close()


def test_an_external_cluster_gives_the_local_results(cluster, tmp_path):
    logs = tmp_path / "logs"
    some = ("proposed", "proposed-actuator", "pi")  # both full-stack controllers
    remote = run_atlas(
        tmp_path / "remote",
        quick=True,
        duration_s=2.0,
        scheduler=cluster.address,
        keep_logs=logs,
        controllers=some,
    )
    local = run_atlas(tmp_path / "local", quick=True, duration_s=2.0, workers=2, controllers=some)
    assert remote == local
    assert (tmp_path / "remote/results.json").read_bytes() == (tmp_path / "local/results.json").read_bytes()
    runs = (
        len(atlas_full_stack.QUICK_POINTS) * len(atlas_full_stack.PLANTS) * len(atlas_full_stack.CONTROLLERS)
    )
    assert len(remote["full_stack"]) == runs == 8 and all(r["I_x"] is not None for r in remote["full_stack"])
    assert remote["failed_tasks"] == []
    kept = sorted(logs.glob("*/log.csv"))  # asked for: the full-stack logs came back, one per run
    assert len(kept) == runs and all(f.read_text().startswith("tick,") for f in kept)


def _pass_tasks(duration_s: float) -> list[Task]:
    axes, maps, passes = atlas.plan(quick=True)
    return [Task(atlas.pass_task, atlas.pass_params(p, duration_s, i)) for i, p in enumerate(passes)]


def test_a_lost_worker_loses_and_duplicates_nothing(cluster, tmp_path):
    tasks = _pass_tasks(3.0)
    outcome = {}
    sweep = threading.Thread(
        target=lambda: outcome.update(r=run_sweep(tasks, tmp_path, scheduler=cluster.address))
    )
    sweep.start()
    end = time.monotonic() + 120
    while not list((tmp_path / "tasks").glob("*.json")) and time.monotonic() < end:
        time.sleep(0.05)
    finished_at_kill = len(list((tmp_path / "tasks").glob("*.json")))
    _stop(cluster.workers[0], signal.SIGKILL)  # mid-sweep: a task done, both workers busy
    assert 1 <= finished_at_kill < len(tasks) - 2
    sweep.join(timeout=300)
    result = outcome["r"]
    assert result.failed == [] and result.ran == len(tasks)
    assert all(r is not None for r in result.results)
    assert sorted(p.name for p in (tmp_path / "tasks").glob("*.json")) == [
        f"{i:05d}.json" for i in range(len(tasks))
    ]
    want = run_sweep(tasks, tmp_path / "again", workers=1)
    assert result.results == want.results


SPEC = """engine = "batch"
controllers = ["proposed", "pi"]
seeds = 6
seed = 3
duration_s = 4.0
[axes]
motor_model_error = [0.7]
"""


def _sweep_cmd(spec: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "experiments",
        "sweep",
        "--spec",
        str(spec),
        "--out",
        str(out),
        "--workers",
        "1",
        *extra,
    ]


def test_a_killed_sweep_resumes_computing_only_what_was_missing(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    proc = _start(_sweep_cmd(spec, out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 120
    while len(list((out / "tasks").glob("*.json"))) < 2 and time.monotonic() < end:
        time.sleep(0.05)
    _stop(proc, signal.SIGKILL)
    done = len(list((out / "tasks").glob("*.json")))
    assert 2 <= done < 6
    res = subprocess.run(
        _sweep_cmd(spec, out, "--resume"), cwd=REPO, capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    ran = int(re.search(r"sweep: (\d+) of 6 tasks run", res.stdout).group(1))
    assert ran == 6 - done
    fresh = subprocess.run(
        _sweep_cmd(spec, tmp_path / "fresh"), cwd=REPO, capture_output=True, text=True, timeout=300
    )
    assert fresh.returncode == 0
    assert (out / "results.json").read_bytes() == (tmp_path / "fresh" / "results.json").read_bytes()


def _stack_processes() -> set[int]:
    """PIDs of emulators and hosts running now."""
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"sim_mcu" in cmd or (b"host" in cmd and b"run" in cmd):
                found.add(int(entry.name))
    return found


def test_a_killed_full_stack_sweep_leaves_no_process_behind(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'engine = "full_stack"\ncontrollers = ["proposed"]\nduration_s = 60.0\nplant = "pymunk"\n'
        "[axes]\nmotor_model_error = [0.7, 1.3]\n"
    )
    before = _stack_processes()
    proc = _start(_sweep_cmd(spec, tmp_path / "out"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 60
    while len(_stack_processes() - before) < 2 and time.monotonic() < end:  # an emulator and its host
        time.sleep(0.1)
    assert len(_stack_processes() - before) >= 2, "the full-stack run did not start"
    _stop(proc, signal.SIGKILL)
    end = time.monotonic() + 20
    while _stack_processes() - before and time.monotonic() < end:
        time.sleep(0.1)
    assert _stack_processes() - before == set()


def flaky(n: int, attempts_dir: str) -> int:
    """A task that fails every time for n == 2, and records each attempt."""
    marker = Path(attempts_dir) / f"{n}-{time.monotonic_ns()}"
    marker.write_text("")
    if n == 2:
        raise RuntimeError("task 2 always fails")
    return n * n


def test_a_failing_task_is_retried_once_reported_with_its_parameters_and_the_sweep_goes_on(tmp_path):
    attempts = tmp_path / "attempts"
    attempts.mkdir()
    tasks = [Task(flaky, {"n": n, "attempts_dir": str(attempts)}) for n in range(4)]
    outcome = run_sweep(tasks, tmp_path / "out", workers=1)
    assert outcome.results == [0, 1, None, 9] and outcome.ran == 3
    assert [f["index"] for f in outcome.failed] == [2] and outcome.failed[0]["params"]["n"] == 2
    assert "task 2 always fails" in outcome.failed[0]["error"]
    assert len(list(attempts.glob("2-*"))) == 2  # tried, then retried once
    assert all(len(list(attempts.glob(f"{n}-*"))) == 1 for n in (0, 1, 3))
    assert json.loads((tmp_path / "out" / "failed.json").read_text())[0]["index"] == 2
