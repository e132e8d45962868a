"""The robustness sweep: every controller on the same randomly drawn robots (experiments.batch)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from experiments.batch import Conditions, Fleet, run_batch
from experiments.configuration import DEFAULTS, Configuration
from experiments.dask_runner import SweepError, Task, run_sweep
from model.scenario import Scenario, load_scenario

# What the robots are drawn from, uniformly (the initial offset uniformly over the disc).
SWEEP_RANGES = {
    "mass_kg": [6.0, 15.0],
    "inertia_kgm2": [2.5, 7.5],
    "disturbance_amplitude": [0.0, 0.3],
    "initial_offset_m": [0.0, 0.2],
    "initial_heading_offset_rad": [-0.2, 0.2],
}


def sweep_fleet(scenario: Scenario, n: int, seed: int) -> Fleet:
    """n robots drawn from SWEEP_RANGES, offset from the reference's initial pose in any
    direction; the payload event as the scenario's."""
    rng = np.random.default_rng(seed)
    # The draws' order fixes every robot for a given seed: keep it.
    mass = rng.uniform(*SWEEP_RANGES["mass_kg"], n)
    inertia = rng.uniform(*SWEEP_RANGES["inertia_kgm2"], n)
    amplitude = rng.uniform(*SWEEP_RANGES["disturbance_amplitude"], n)
    radius = SWEEP_RANGES["initial_offset_m"][1] * np.sqrt(rng.uniform(0.0, 1.0, n))  # √: even over the disc
    angle = rng.uniform(-math.pi, math.pi, n)
    start = scenario.reference_initial_pose
    pose = np.column_stack(
        (
            start.x_m + radius * np.cos(angle),
            start.y_m + radius * np.sin(angle),
            start.theta_rad + rng.uniform(*SWEEP_RANGES["initial_heading_offset_rad"], n),
        )
    )
    payload = tuple((e.t_s, e.added_mass_kg * np.ones(n)) for e in scenario.payload)
    return Fleet(mass, inertia, amplitude, pose, payload)


def sweep_task(
    controller: str, n: int, seed: int, scenario: str, duration_s: float, payload: bool, config=None
) -> dict:
    """One controller on the n robots of sweep_fleet over the named scenario (its duration and,
    with payload, its payload events): each robot's I_x, I_y and max_error_m. A sweep task."""
    sc = load_scenario(scenario)
    sc = replace(sc, duration_s=duration_s, payload=sc.payload if payload else ())
    cfg = Configuration.from_params(config)
    told = Conditions(controller_robot=cfg.believed_robot())
    res = run_batch(
        controller, cfg.robot(), sc, sweep_fleet(sc, n, seed), settings=cfg.settings(), conditions=told
    )
    return {"I_x": res.index_x.tolist(), "I_y": res.index_y.tolist(), "max_error_m": res.max_error_m.tolist()}


def sweep_robots(
    names: tuple[str, ...],
    n: int,
    scenario: Scenario,
    out: Path,
    scheduler: str | None = None,
    config: Configuration = DEFAULTS,
) -> dict[str, dict[str, list[float]]]:
    """Every controller on the same n robots over the scenario, a task per controller on the
    sweep runner (its files in out/); per controller, each robot's I_x, I_y and max_error_m."""
    params = {"n": n, "seed": scenario.seed, "scenario": scenario.name, "duration_s": scenario.duration_s}
    params["payload"] = bool(scenario.payload)
    params |= config.params()
    tasks = [Task(sweep_task, {"controller": name, **params}) for name in names]
    outcome = run_sweep(tasks, out, label="sweep", scheduler=scheduler)
    if outcome.failed:
        raise SweepError(f"sweep: {len(outcome.failed)} task(s) failed: {outcome.failed[0]['error']}")
    return dict(zip(names, outcome.results, strict=True))
