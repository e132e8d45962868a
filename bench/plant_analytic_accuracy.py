"""The analytic plant's accuracy against its substep and its cost per step:
`python bench/plant_analytic_accuracy.py` (prints the figures quoted in sim_mcu/README.md)."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from model.robot import load_robot
from model.scenario import PayloadEvent, load_scenario
from sim_mcu.plants.analytic import AnalyticPlant


def _drive(
    plant: AnalyticPlant, voltages: Sequence[tuple[float, float]], hold_steps: int
) -> list[tuple[float, ...]]:
    """Hold each voltage pair for hold_steps calls of step(0.001); the state after every call."""
    states = []
    for u_r, u_l in voltages:
        for _ in range(hold_steps):
            plant.step(0.001, u_r, u_l)
            states.append((*plant.pose(), *plant.velocity(), *plant.motor_angles_rad()))
    return states


def main() -> None:
    robot = load_robot()
    scenario = load_scenario("circle")
    scenario = replace(scenario, payload=(PayloadEvent(5.0005, 1.5),))
    rng = random.Random(scenario.seed)
    seconds, hold = 10.0, 16
    voltages = [(rng.uniform(-12, 12), rng.uniform(-12, 12)) for _ in range(int(seconds * 1000 / hold))]

    def run(substep: float) -> list[tuple[float, ...]]:
        return _drive(AnalyticPlant.from_scenario(robot, scenario, max_substep_s=substep), voltages, hold)

    ref = run(1e-5)
    print(f"{seconds:g} s, random voltages held {hold} ms, largest error over the 1 ms samples")
    print("against a run with 10 µs substeps:")
    for substep in (1e-3, 5e-4, 2.5e-4):
        err = [0.0] * 4
        for (x, y, th, v, _, pr, pl), (xr, yr, thr, vr, _, prr, plr) in zip(run(substep), ref, strict=True):
            now = (math.hypot(x - xr, y - yr), abs(th - thr), abs(v - vr), max(abs(pr - prr), abs(pl - plr)))
            err = [max(a, b) for a, b in zip(err, now, strict=True)]
        print(
            f"  substep {substep * 1e3:g} ms: position {err[0]:.1e} m, θ {err[1]:.1e} rad, "
            f"v {err[2]:.1e} m/s, motor angles {err[3]:.1e} rad"
        )
    plant = AnalyticPlant.from_scenario(robot, scenario)
    calls = 100_000
    start = time.perf_counter()
    for k in range(calls):
        plant.step(0.001, 6.0 + (k & 64) * 0.05, 6.0)
    per_call = (time.perf_counter() - start) / calls
    print(f"default substep {plant.max_substep_s * 1e3:g} ms: step(0.001) takes {per_call * 1e6:.1f} µs")

    r, big_r = robot.wheel_radius_m, robot.half_axle_m
    m_inv = np.linalg.inv(np.diag([robot.mass_kg, robot.reduced_inertia_kgm2]))
    b_bar = np.array([[1.0, 1.0], [big_r, -big_r]]) / r
    x_mat = np.array([[1.0, big_r], [1.0, -big_r]]) / r
    u, v = np.array([6.0, 5.0]), np.array([0.1, 0.01])
    start = time.perf_counter()
    for _ in range(calls):
        m_inv @ (robot.torque_gain * (b_bar @ u) - robot.damping * (b_bar @ (x_mat @ v)))
    per_eval = (time.perf_counter() - start) / calls
    print(f"for comparison, one numpy evaluation of the 2x2 dynamics takes {per_eval * 1e6:.1f} µs")


if __name__ == "__main__":
    main()
