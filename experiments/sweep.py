"""The robustness sweep: every controller on the same randomly drawn robots (experiments.batch)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from experiments.batch import Fleet, run_batch
from model.robot import load_robot
from model.scenario import Scenario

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


def _sweep_one(job: tuple[str, int, int, Scenario]) -> dict[str, list[float]]:
    name, n, seed, scenario = job
    res = run_batch(name, load_robot(), scenario, sweep_fleet(scenario, n, seed))
    return {"I_x": res.index_x.tolist(), "I_y": res.index_y.tolist(), "max_error_m": res.max_error_m.tolist()}


def run_sweep(
    names: tuple[str, ...], n: int, scenario: Scenario, on_done: Callable[[str], None] = lambda _: None
) -> dict[str, dict[str, list[float]]]:
    """Every controller on the same n robots over the scenario, one process per core; per
    controller, each robot's I_x, I_y and max_error_m."""
    with ProcessPoolExecutor(max_workers=min(len(names), os.cpu_count() or 1)) as pool:
        futures = {pool.submit(_sweep_one, (name, n, scenario.seed, scenario)): name for name in names}
        results = {}
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            on_done(futures[future])
    return {name: results[name] for name in names}
