"""The ideal pymunk plant against the analytic plant on the paper circle, and the pymunk plant's cost.

python -m experiments.compare_plants prints both (the figures in sim_mcu/README.md): the RMS and
largest pose differences over 90 s of the paper circle scenario, past its payload change, at
0.5 ms and 0.25 ms substeps, and the wall time per simulated second with all non-idealities on
and with none.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from model.robot import RobotParams, load_robot
from model.scenario import Scenario, load_scenario
from sim_mcu.plants.analytic import AnalyticPlant
from sim_mcu.plants.pymunk import PymunkConfig, PymunkPlant, load_pymunk_config


def circle_voltages(
    robot: RobotParams, seconds: float, hold_s: float = 0.016, seed: int = 0
) -> list[tuple[float, float]]:
    """Voltages (right, left), each held hold_s, for the paper circle (v = 0.05 m/s, ω = 0.05 rad/s).

    The steady-state feed-forward u = N·Kb·(v ± R·ω)/r of (23), plus a 0.8 V sine of period 7 s on
    the difference and a uniform ±0.5 V on each wheel per hold drawn from default_rng(seed).
    """
    rng = np.random.default_rng(seed)
    k = robot.gear_ratio * robot.kb_V_s_per_rad / robot.wheel_radius_m
    v, w, big_r = 0.05, 0.05, robot.half_axle_m
    out = []
    for j in range(round(seconds / hold_s)):
        wave = 0.8 * math.sin(2.0 * math.pi * j * hold_s / 7.0)
        nr, nl = rng.uniform(-0.5, 0.5, 2)
        out.append((k * (v + big_r * w) + wave + float(nr), k * (v - big_r * w) - wave + float(nl)))
    return out


def compare_with_analytic(
    robot: RobotParams,
    scenario: Scenario,
    voltages: Sequence[tuple[float, float]],
    hold_s: float = 0.016,
    config: PymunkConfig | None = None,
    step_s: float = 0.001,
) -> tuple[float, float, float]:
    """Drive the analytic and the ideal pymunk plant alike; (RMS position diff m, RMS θ diff rad, max pos).

    Both start from the scenario (its disturbance and payload apply); each voltage pair is held for
    hold_s in calls of step(step_s); the poses are compared at the end of each hold.
    """
    cfg = replace(config or load_pymunk_config(), ideal=True)
    ana = AnalyticPlant.from_scenario(robot, scenario)
    pym = PymunkPlant.from_scenario(robot, scenario, cfg)
    calls = round(hold_s / step_s)
    sq_pos = sq_th = worst = 0.0
    for u_r, u_l in voltages:
        for _ in range(calls):
            ana.step(step_s, u_r, u_l)
            pym.step(step_s, u_r, u_l)
        xa, ya, tha = ana.pose()
        xp, yp, thp = pym.pose()
        d2 = (xa - xp) ** 2 + (ya - yp) ** 2
        sq_pos += d2
        sq_th += (tha - thp) ** 2
        worst = max(worst, math.sqrt(d2))
    count = len(voltages)
    return math.sqrt(sq_pos / count), math.sqrt(sq_th / count), worst


def main() -> None:
    robot = load_robot()
    scenario = load_scenario("circle")
    seconds = 90.0  # past the payload event at 60 s
    voltages = circle_voltages(robot, seconds, seed=scenario.seed)
    base = load_pymunk_config()
    print(f"ideal pymunk plant vs analytic plant, paper circle scenario, {seconds:g} s, step(0.001):")
    for substep in (5e-4, 2.5e-4):
        start = time.perf_counter()
        pos, th, worst = compare_with_analytic(
            robot, scenario, voltages, config=replace(base, max_substep_s=substep)
        )
        took = time.perf_counter() - start
        print(
            f"  substep {substep * 1e3:g} ms: RMS position difference {pos:.2e} m (largest {worst:.2e} m), "
            f"RMS heading difference {th:.2e} rad  [{took:.1f} s for both plants]"
        )
    for label, cfg in (("all non-idealities on", base), ("ideal", replace(base, ideal=True))):
        for substep in (5e-4, 2.5e-4):
            plant = PymunkPlant.from_scenario(robot, scenario, replace(cfg, max_substep_s=substep))
            sim_s = 10.0
            start = time.perf_counter()
            for u_r, u_l in voltages[: round(sim_s / 0.016)]:
                for _ in range(16):
                    plant.step(0.001, u_r, u_l)
            cost = (time.perf_counter() - start) / sim_s
            print(f"speed, {label}, substep {substep * 1e3:g} ms: {cost:.3f} s per simulated second")


if __name__ == "__main__":
    main()
