"""Every plant the emulator and the in-process simulation can drive, by name."""

from __future__ import annotations

from model.robot import RobotParams
from model.scenario import Scenario
from sim_mcu.plants.interface import Plant

PLANT_KINDS = ("analytic", "pymunk")


def make_plant(kind: str, robot: RobotParams, scenario: Scenario, **options: object) -> Plant:
    """Build the plant called kind for this robot, starting as the scenario says.

    options are passed to the plant's constructor (e.g. max_substep_s for "analytic"; config, a
    PymunkConfig or the path of a config/pymunk.toml-like file, and max_substep_s for "pymunk").
    Raises ValueError listing the known kinds when kind is not one of them.
    """
    if kind == "analytic":
        from sim_mcu.plants.analytic import AnalyticPlant

        return AnalyticPlant.from_scenario(robot, scenario, **options)  # type: ignore[arg-type]
    if kind == "pymunk":
        from sim_mcu.plants.pymunk import PymunkPlant

        return PymunkPlant.from_scenario(robot, scenario, **options)  # type: ignore[arg-type]
    raise ValueError(f"unknown plant kind {kind!r}; known kinds: {', '.join(PLANT_KINDS)}")
