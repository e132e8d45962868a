"""The interface every simulated robot implements, and the factory that builds one by name.

The emulated MCU drives a plant with the motor terminal voltages its PWM produces and reads the
motor-shaft angles back as encoder counts; nothing else of the plant is visible to the firmware.
A plant owns only its physical time; the emulator owns virtual time and calls step() with it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from host.params import RobotParams, Scenario

PLANT_KINDS = ("analytic", "pymunk")


@runtime_checkable
class Plant(Protocol):
    """A simulated differential-drive robot with two DC-motor drives (right, left)."""

    @property
    def t_s(self) -> float:
        """Plant time in seconds, 0 at construction."""
        ...

    def step(self, dt_s: float, u_r_V: float, u_l_V: float) -> None:
        """Advance by dt_s with the motor terminal voltages (right, left) held constant.

        The voltages are the zero-order hold of the PWM output, within ±supply_V; scenario events
        (payload changes) that fall inside the interval take effect at their own times.
        """
        ...

    def motor_angles_rad(self) -> tuple[float, float]:
        """Cumulative motor-shaft angles (right, left) since t = 0: wheel angle × N, the encoder
        side of the gear; they rise while the wheel turns forward."""
        ...

    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, theta_rad) of the robot's reference point; theta is not wrapped."""
        ...

    def velocity(self) -> tuple[float, float]:
        """(v_m_s, omega_rad_s): for logs and tests only, a real robot has no such sensor."""
        ...


def make_plant(kind: str, robot: RobotParams, scenario: Scenario, **options: object) -> Plant:
    """Build the plant called kind for this robot, starting as the scenario says.

    options are passed to the plant's constructor (e.g. max_substep_s for "analytic"; config, a
    PymunkConfig or the path of a config/pymunk.toml-like file, and max_substep_s for "pymunk").
    Raises ValueError listing the known kinds when kind is not one of them.
    """
    if kind == "analytic":
        from .plant_analytic import AnalyticPlant

        return AnalyticPlant.from_scenario(robot, scenario, **options)  # type: ignore[arg-type]
    if kind == "pymunk":
        from .plant_pymunk import PymunkPlant

        return PymunkPlant.from_scenario(robot, scenario, **options)  # type: ignore[arg-type]
    raise ValueError(f"unknown plant kind {kind!r}; known kinds: {', '.join(PLANT_KINDS)}")
