"""The robot's body, motors and encoders: config/robot.toml, the one source of these facts for
the host, the simulators and the experiments."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

from .config_file import REPO_ROOT, Override, read_table

DEFAULT_ROBOT = REPO_ROOT / "config" / "robot.toml"
SECTIONS = ("robot", "motor", "encoder")  # the robot file's tables, for routing `--set` overrides


@dataclass(frozen=True)
class RobotParams:
    """Robot body, drive motors and encoders (the paper's Sections 2 and 6), SI units."""

    mass_kg: float  # m
    inertia_kgm2: float  # I, about the vertical axis
    wheel_radius_m: float  # r
    half_axle_m: float  # R (the wheels are 2R apart)
    com_offset_m: float  # d, axle midpoint P to centre of mass C
    gear_ratio: float  # N, motor turns per wheel turn
    kt_Nm_per_A: float  # KT
    kb_V_s_per_rad: float  # Kb
    ra_ohm: float  # Ra
    supply_V: float
    rated_torque_Nm: float
    rated_speed_rpm: float
    encoder_cpr: int  # encoder counts per motor-shaft revolution (x1: one per pulse)
    source: str = field(default="", compare=False)  # the file it was loaded from

    @property
    def torque_gain(self) -> float:
        """N·KT/Ra in N·m/V: wheel torque per volt at standstill, the input gain of (21)."""
        return self.gear_ratio * self.kt_Nm_per_A / self.ra_ohm

    @property
    def damping(self) -> float:
        """N²·KT·Kb/Ra in N·m·s/rad: wheel torque lost per rad/s of wheel speed (back-EMF), (21)."""
        return self.gear_ratio**2 * self.kt_Nm_per_A * self.kb_V_s_per_rad / self.ra_ohm

    @property
    def axle_m(self) -> float:
        """2R, the distance between the wheels."""
        return 2.0 * self.half_axle_m

    @property
    def reduced_inertia_kgm2(self) -> float:
        """I − m·d², the lower diagonal entry of M̄ in (13)."""
        return self.inertia_kgm2 - self.mass_kg * self.com_offset_m**2

    @property
    def weights(self) -> tuple[float, float, float]:
        """The true parameter vector U = [m, I, m·d²] of (15), which Û estimates."""
        return (self.mass_kg, self.inertia_kgm2, self.mass_kg * self.com_offset_m**2)

    def motor_speed_rad_s(self, torque_Nm: float, voltage_V: float | None = None) -> float:
        """Steady motor-shaft speed delivering torque_Nm at voltage_V (default: the supply)."""
        u = self.supply_V if voltage_V is None else voltage_V
        return (u - self.ra_ohm * torque_Nm / self.kt_Nm_per_A) / self.kb_V_s_per_rad

    @property
    def no_load_speed_rad_s(self) -> float:
        """Motor-shaft speed at the supply voltage with no load."""
        return self.motor_speed_rad_s(0.0)

    @property
    def stall_torque_Nm(self) -> float:
        """Motor-shaft torque at the supply voltage at standstill."""
        return self.kt_Nm_per_A * self.supply_V / self.ra_ohm

    @property
    def translational_time_constant_s(self) -> float:
        """m·r²/(2·N²·KT·Kb/Ra): how fast v settles after a voltage step ((23), no disturbance)."""
        return self.mass_kg * self.wheel_radius_m**2 / (2.0 * self.damping)


def load_voltage_V(robot: RobotParams, load_Nm):
    """The motor voltage a wheel load is worth, V: in (23) a torque at a wheel's axle enters as
    the motor's torque_gain·u does, so a load load_Nm (+ against forward rotation) is the same as
    load_Nm / torque_gain volts taken off that motor's terminal voltage, after the driver (its
    dead zone and saturation). One robot (a float) or N (an array)."""
    return load_Nm / robot.torque_gain


def load_robot(path: str | Path = DEFAULT_ROBOT, overrides: tuple[Override, ...] = ()) -> RobotParams:
    """Read and check a robot file (default config/robot.toml), with `--set` overrides of its
    SECTIONS put in place."""
    top = read_table(Path(path), overrides)
    schema = tuple(f.name for f in fields(RobotParams))  # each table holds some of them
    body = top.table("robot", schema)
    motor = top.table("motor", schema)
    encoder = top.table("encoder", schema)
    params = RobotParams(
        mass_kg=body.number("mass_kg", positive=True),
        inertia_kgm2=body.number("inertia_kgm2", positive=True),
        wheel_radius_m=body.number("wheel_radius_m", positive=True),
        half_axle_m=body.number("half_axle_m", positive=True),
        com_offset_m=body.number("com_offset_m", nonnegative=True),
        gear_ratio=motor.number("gear_ratio", positive=True),
        kt_Nm_per_A=motor.number("kt_Nm_per_A", positive=True),
        kb_V_s_per_rad=motor.number("kb_V_s_per_rad", positive=True),
        ra_ohm=motor.number("ra_ohm", positive=True),
        supply_V=motor.number("supply_V", positive=True),
        rated_torque_Nm=motor.number("rated_torque_Nm", positive=True),
        rated_speed_rpm=motor.number("rated_speed_rpm", positive=True),
        encoder_cpr=encoder.integer("encoder_cpr", minimum=1),
        source=top.file,
    )
    for table in (body, motor, encoder, top):
        table.finish()
    if params.reduced_inertia_kgm2 <= 0.0:
        limit = math.sqrt(params.inertia_kgm2 / params.mass_kg)
        raise body.error(
            "com_offset_m",
            f"must be below sqrt(I/m) = {limit:.4g} m so that I − m·d² > 0, got {params.com_offset_m!r}",
        )
    return params
