"""The rigid-body plant: a pymunk 2D robot with the prototype's non-idealities (issue #4).

The paper's experiment (Section 6) ran on a robot with gear backlash, wheel slippage, actuator dead
zone and saturation and a caster that distorts turns; the analytic plant (plant_analytic.py) has
none of them, this one has all, each switchable in config/pymunk.toml (values and the reasons for
them are there). Encoder truncation and quantisation are the emulated MCU's encoder model's job:
motor_angles_rad() is the exact motor-shaft angle.

Space (build_robot_space). A top view, no gravity in the plane. One dynamic body, the chassis:
mass m and moment I (config/robot.toml; I taken about the centre of mass), origin at the axle
midpoint P, body x along the robot axis, centre of mass x_g ahead of P ([mass]; payload moves it).
A rectangular collision outline ([chassis]) meets static wall segments and boxes ([walls], and
the scenario's [[obstacle]]s, each there only within its from_s..until_s). The
wheels and the caster are not bodies: their floor forces are computed here and applied to the
chassis (body.force, body.torque) before each pymunk step. Normal loads: W = m·9.81 on three points,
the caster, whose wheel touches the floor at L_c = pivot − trail ahead of the axle, carries
W·x_g/L_c, each wheel half of the rest.

Tyre (right wheel at body y = −R, left at +R, both along body x). Slips, m/s:
    s_long = r·ω_wheel − (ground speed of the contact point along the wheel)
    s_lat  = −(sideways ground speed of the contact point)
    F0 = (C_long·s_long, C_lat·s_lat),   F = F0 · μN·tanh(|F0|/μN)/|F0|
stiff and linear for small slip, |F| → μ·N (friction circle) for large. μ is the scenario's
floor.mu, or a [[floor.patch]]'s under the contact. [tyre] off: C = rigid_N_s_per_m, no limit.

Caster: pivot at x = +pivot (ahead of the axle), wheel trailing it by e at angle β to the body axis, massless,
swivel damping c_s. The floor's sideways force on its wheel and the swivel balance each other,
e·F = −c_s·β', which with a tyre C_c on the wheel gives
    F = −c_eff·w (saturating at μ·N_c, tanh),  c_eff = C_c·c_s/(c_s + C_c·e²),  β' = −e·F/c_s
where w is the sideways speed of the chassis point under the caster wheel: the wheel turns into
its direction of travel with a time constant ≈ e/speed (0.6 s at 0.05 m/s) and pushes sideways
meanwhile. Rolling resistance −c_rr·N_c·tanh(u/1 mm/s) acts along the caster wheel.

Drive train, per wheel, in wheel units (motor angle/N; rotor inertia reflected J_R = N²·J_rotor):
    u_eff = sign(u_s)·max(0, |u_s| − u_dead),  u_s = clamp(u, ±limit_V)      dead zone, saturation
    motor torque at the wheel = (N·KT/Ra)·u_eff − (N²·KT·Kb/Ra)·ω_motor        (21), no inductance
    friction (motor side): −τ_c·sign(ω_motor) (exact stick: |torque| <= τ_c holds it at rest)
                           − b_v·ω_motor
    gear closed (teeth in contact, or no backlash): (J_R + J_w)·ω' = motor torque + friction − r·F_long
    gear open (|motor angle/N − wheel angle| < backlash/2): J_R·ω_motor' = motor torque + friction,
                                                           J_w·ω_wheel' = −r·F_long
The teeth part when the torque through them would pull, and meet in a plastic impact (the two
inertias then share one speed, momentum kept). The encoder is on the motor shaft, so after a
reversal motor_angles_rad() moves while the wheel waits for the dead band. The scenario's
disturbance τ̄d(t) of (23) is a force −τ̄d1 along the axis at the centre of mass and a torque −τ̄d2.
Payload events add a point mass at P at their times, as in the analytic plant; the mass, the
centre of mass, the moment about it and the normal loads follow, the velocities stay.

Integration. step(dt) splits dt at payload events and into n equal substeps of at most
max_substep_s (0.5 ms); time is t_end = t + dt per call, so t_s is the float sum of the dts. Per
substep: the contact forces (two wheels × along/sideways, and the caster) are found implicitly
together with the wheel speeds, from a linear system that holds the tyre curve linearised at the
current slip, the drive trains' implicit-Euler equations and the chassis' velocity response
(its mobility 1/m, 1/I at each contact): the stiff parts (tyres up to 1e7 N·s/m, the drive's
2.8 ms back-EMF time constant, a 2e-4 kg·m² wheel alone in the dead band) are then unconditionally
stable. Stuck/sliding drives and closed/open gears are guessed from the last substep and revised
until consistent (about 1.04 solves per substep). The forces go to pymunk, which steps the chassis
(semi-implicit Euler; its velocity update is the one the solve predicted) and resolves wall contacts.
No random numbers are drawn; for equal inputs the results are equal floats (pymunk is
deterministic for identical call sequences; tested).

Pose and velocity are those of the analytic plant: pose() is C as config/robot.toml places it
(com_offset_m ahead of P, 0 for the paper), not the [mass] centre of mass; velocity() is P's
speed along the axis and ω.

Measured with `python -m sim_mcu.plant_pymunk` (paper circle scenario with its disturbance and
its +1.5 kg at 60 s, 90 s, the voltages of circle_voltages(): the feed-forward for v = 0.05 m/s,
ω = 0.05 rad/s, a 0.8 V sine on the difference and ±0.5 V noise per 16 ms; step(0.001) calls;
poses every 16 ms), the ideal pymunk plant (ideal = true) against the analytic plant:
    substep 0.5 ms:  RMS position difference 8.1e-05 m (largest 1.03e-04 m), RMS heading 2.9e-05 rad
    substep 0.25 ms: RMS position difference 4.1e-05 m (largest 5.2e-05 m),  RMS heading 1.5e-05 rad
First order (implicit Euler): halving the substep halves it (the analytic plant is good to 2e-8 m).
For scale, one encoder pulse is 3.7e-06 m at the rim and the paper's tracking errors are ~1e-2 m.
Cost per simulated second, step(0.001) calls, same command (one core of the development machine):
    all non-idealities on: 0.030 s at 0.5 ms substeps, 0.070 s at 0.25 ms
    ideal:                 0.021 s at 0.5 ms,           0.038 s at 0.25 ms
(0.079-0.085 s and 0.054-0.057 s before the substep was flattened; the results are the same floats)
so 0.5 ms is the default.

Known limits. The tyre force is proportional to slip speed (a damper, not a bristle spring), so
under a steady load below the friction limit a wheel creeps instead of sticking: a 5 N push at
0 V creeps at 0.25 mm/s. The tooth impact is applied after the implicit solve, so a tyre much
stiffer than the default chatters with backlash on (refused: MAX_TYRE_STIFFNESS_X_SUBSTEP). A
caster at exactly 0 rad stays leading on a reversal from a dead-straight run (an unstable
balance nothing tips over).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import pymunk

# chipmunk's C functions, which pymunk's Body properties wrap: the substep reads and writes the
# chassis and steps the space through them directly (a Python wrapper call each saved, 2000
# substeps a second). These are pymunk internals, valid for the version requirements.lock pins
# (7.3.1); tests/test_plant_pymunk.py would fail on one that moved them.
from pymunk._chipmunk_cffi import lib as _cp

# TomlTable, read_toml and display_path are model/config_file.py's TOML readers; using them keeps one style of
# error message ("<file>: <field> must be ..., got ...") for every configuration file.
from model.config_file import REPO_ROOT, TomlTable, display_path, read_toml
from model.robot import RobotParams
from model.scenario import (
    Box,
    Disturbance,
    FloorPatch,
    InitialPose,
    PayloadEvent,
    Push,
    Scenario,
    read_box,
    read_floor_patch,
)

from .plant import Timeline, check_step, substeps

DEFAULT_CONFIG = REPO_ROOT / "config" / "pymunk.toml"
GRAVITY_M_S2 = 9.81
# The longest internal substep allowed: the plant steps at 1 kHz or finer.
MAX_SUBSTEP_LIMIT_S = 1e-3
# With backlash on, the tooth impact (applied after the implicit tyre solve) chatters when
# tyre stiffness × substep exceeds this: measured at 0.5 ms, 1e4 N·s/m flips the sign of the
# speed change in 1.9 % of substeps (benign), 5e4 in 40 % (a limit cycle).
MAX_TYRE_STIFFNESS_X_SUBSTEP = 10.0
# The non-ideality sections of config/pymunk.toml, each with `enabled`; `ideal` turns all off.
NON_IDEALITIES = ("mass", "inertia", "backlash", "friction", "dead_zone", "saturation", "tyre", "caster")
# Speed below which the caster's rolling resistance fades out linearly-smoothly (tanh), m/s.
_ROLLING_SMOOTHING_M_S = 1e-3
# How many times one substep may revise its guess of which drives stick or which gears are open.
_MAX_MODE_PASSES = 6


# --- configuration: config/pymunk.toml ------------------------------------------------------------


@dataclass(frozen=True)
class MassSection:
    enabled: bool = True
    com_ahead_of_axle_m: float = 0.04  # signed, + ahead of the axle (the paper's d)


@dataclass(frozen=True)
class InertiaSection:
    enabled: bool = True
    rotor_kgm2: float = 1.0e-6  # at the motor shaft; × N² at the wheel
    wheel_kgm2: float = 2.0e-4  # each wheel about its axle


@dataclass(frozen=True)
class BacklashSection:
    enabled: bool = True
    wheel_rad: float = 0.02  # total dead band at the wheel


@dataclass(frozen=True)
class FrictionSection:
    enabled: bool = True
    coulomb_Nm: float = 0.2  # at the wheel, on the motor side of the backlash
    viscous_Nms_per_rad: float = 0.02


@dataclass(frozen=True)
class DeadZoneSection:
    enabled: bool = True
    voltage_V: float = 0.8


@dataclass(frozen=True)
class SaturationSection:
    enabled: bool = True
    limit_V: float = 22.0


@dataclass(frozen=True)
class TyreSection:
    enabled: bool = True
    longitudinal_N_s_per_m: float = 10000.0
    lateral_N_s_per_m: float = 10000.0
    rigid_N_s_per_m: float = 1.0e7  # both directions, no friction limit, when disabled


@dataclass(frozen=True)
class CasterSection:
    enabled: bool = True
    pivot_ahead_of_axle_m: float = 0.20  # signed: + ahead of the axle (a front caster)
    trail_m: float = 0.03
    swivel_damping_Nms_per_rad: float = 0.05
    lateral_N_s_per_m: float = 10000.0
    rolling_resistance: float = 0.02
    initial_angle_rad: float = 0.0


@dataclass(frozen=True)
class ChassisSection:
    front_m: float = 0.27
    rear_m: float = 0.12
    width_m: float = 0.36
    wall_friction: float = 0.3


@dataclass(frozen=True)
class FloorSection:
    default_mu: float = 0.8  # when the scenario has no [floor]
    patches: tuple[FloorPatch, ...] = ()


@dataclass(frozen=True)
class WallsSection:
    enabled: bool = True
    thickness_m: float = 0.02
    segments: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = ()
    boxes: tuple[Box, ...] = ()


@dataclass(frozen=True)
class PymunkConfig:
    """config/pymunk.toml: the non-idealities, the chassis outline, the floor and the walls."""

    ideal: bool = False
    max_substep_s: float = 5e-4
    mass: MassSection = MassSection()
    inertia: InertiaSection = InertiaSection()
    backlash: BacklashSection = BacklashSection()
    friction: FrictionSection = FrictionSection()
    dead_zone: DeadZoneSection = DeadZoneSection()
    saturation: SaturationSection = SaturationSection()
    tyre: TyreSection = TyreSection()
    caster: CasterSection = CasterSection()
    chassis: ChassisSection = ChassisSection()
    floor: FloorSection = FloorSection()
    walls: WallsSection = WallsSection()
    source: str = field(default="", compare=False)

    def is_on(self, section: str) -> bool:
        """Whether the non-ideality section (one of NON_IDEALITIES) is in effect."""
        if section not in NON_IDEALITIES:
            raise ValueError(f"unknown non-ideality {section!r}; known: {', '.join(NON_IDEALITIES)}")
        return not self.ideal and getattr(self, section).enabled

    def only(self, *sections: str) -> PymunkConfig:
        """A copy with exactly these non-idealities on (ideal = false), the others off."""
        for name in sections:
            if name not in NON_IDEALITIES:
                raise ValueError(f"unknown non-ideality {name!r}; known: {', '.join(NON_IDEALITIES)}")
        changes = {name: replace(getattr(self, name), enabled=name in sections) for name in NON_IDEALITIES}
        return replace(self, ideal=False, **changes)


def load_pymunk_config(path: str | Path = DEFAULT_CONFIG) -> PymunkConfig:
    """Read and check config/pymunk.toml (or another file of that form); ConfigError names the field."""
    path = Path(path)
    top = TomlTable(display_path(path), read_toml(path))
    ideal = top.boolean("ideal", default=False)
    substep = top.number("max_substep_s", positive=True)
    if substep > MAX_SUBSTEP_LIMIT_S:
        raise top.error(
            "max_substep_s", f"must be at most {MAX_SUBSTEP_LIMIT_S!r} s (1 kHz), got {substep!r}"
        )

    t = top.table("mass")
    mass = MassSection(t.boolean("enabled"), t.number("com_ahead_of_axle_m"))
    t.finish()
    t = top.table("inertia")
    inertia = InertiaSection(
        t.boolean("enabled"),
        t.number("rotor_kgm2", nonnegative=True),
        t.number("wheel_kgm2", nonnegative=True),
    )
    t.finish()
    t = top.table("backlash")
    backlash = BacklashSection(t.boolean("enabled"), t.number("wheel_rad", nonnegative=True))
    t.finish()
    t = top.table("friction")
    friction = FrictionSection(
        t.boolean("enabled"),
        t.number("coulomb_Nm", nonnegative=True),
        t.number("viscous_Nms_per_rad", nonnegative=True),
    )
    t.finish()
    t = top.table("dead_zone")
    dead_zone = DeadZoneSection(t.boolean("enabled"), t.number("voltage_V", nonnegative=True))
    t.finish()
    t = top.table("saturation")
    saturation = SaturationSection(t.boolean("enabled"), t.number("limit_V", positive=True))
    t.finish()
    if dead_zone.enabled and saturation.enabled and dead_zone.voltage_V >= saturation.limit_V:
        raise top.error(
            "dead_zone.voltage_V",
            f"must be below saturation.limit_V = {saturation.limit_V!r}, got {dead_zone.voltage_V!r}",
        )
    t = top.table("tyre")
    tyre = TyreSection(
        t.boolean("enabled"),
        t.number("longitudinal_N_s_per_m", positive=True),
        t.number("lateral_N_s_per_m", positive=True),
        t.number("rigid_N_s_per_m", positive=True),
    )
    t.finish()
    t = top.table("caster")
    caster = CasterSection(
        t.boolean("enabled"),
        t.number("pivot_ahead_of_axle_m"),
        t.number("trail_m", positive=True),
        t.number("swivel_damping_Nms_per_rad", positive=True),
        t.number("lateral_N_s_per_m", positive=True),
        t.number("rolling_resistance", nonnegative=True),
        t.number("initial_angle_rad"),
    )
    t.finish()
    # The caster wheel touches the floor trail_m behind its pivot; the robot stands on the
    # axle and that point only if the centre of mass lies between them.
    contact = caster.pivot_ahead_of_axle_m - caster.trail_m
    if contact == 0.0 or not 0.0 <= mass.com_ahead_of_axle_m / contact < 1.0:
        raise top.error(
            "mass.com_ahead_of_axle_m",
            f"must lie between the axle (0) and the caster's contact point "
            f"(caster.pivot_ahead_of_axle_m − caster.trail_m = {contact:.4g} m), or the robot tips over; "
            f"got {mass.com_ahead_of_axle_m!r}",
        )
    t = top.table("chassis")
    chassis = ChassisSection(
        t.number("front_m", positive=True),
        t.number("rear_m", positive=True),
        t.number("width_m", positive=True),
        t.number("wall_friction", nonnegative=True),
    )
    t.finish()
    t = top.table("floor")
    default_mu = t.number("default_mu", nonnegative=True)
    patches = [read_floor_patch(p) for p in t.tables("patch")]
    floor = FloorSection(default_mu, tuple(patches))
    t.finish()
    t = top.table("walls")
    enabled = t.boolean("enabled")
    thickness = t.number("thickness_m", positive=True)
    segments = []
    for s in t.tables("segment"):
        a, b = s.point("from_m"), s.point("to_m")
        if a == b:
            raise s.error("to_m", f"must differ from from_m, got {list(b)} for both")
        segments.append((a, b))
        s.finish()
    boxes = [read_box(b) for b in t.tables("box")]
    walls = WallsSection(enabled, thickness, tuple(segments), tuple(boxes))
    t.finish()
    top.finish()
    return PymunkConfig(
        ideal=ideal,
        max_substep_s=substep,
        mass=mass,
        inertia=inertia,
        backlash=backlash,
        friction=friction,
        dead_zone=dead_zone,
        saturation=saturation,
        tyre=tyre,
        caster=caster,
        chassis=chassis,
        floor=floor,
        walls=walls,
        source=top.file,
    )


# --- the values in effect ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Effective:
    """The plant's parameters after the switches: a disabled non-ideality has its ideal value."""

    com_x_m: float  # chassis centre of mass, body x (ahead of P), without payload
    rotor_at_wheel_kgm2: float  # N² × rotor inertia
    wheel_kgm2: float
    backlash_rad: float
    coulomb_Nm: float
    viscous_Nms_per_rad: float
    dead_V: float
    limit_V: float
    tyre_slips: bool
    c_long: float  # N per m/s
    c_lat: float
    caster: bool
    caster_pivot_m: float
    caster_trail_m: float
    caster_swivel: float
    caster_c_lat: float
    caster_rolling: float


def _effective(robot: RobotParams, cfg: PymunkConfig) -> _Effective:
    """The parameters in force; raises ValueError for combinations the model cannot run."""
    on = cfg.is_on
    rigid = cfg.tyre.rigid_N_s_per_m
    if on("saturation") and cfg.saturation.limit_V > robot.supply_V:
        raise ValueError(
            f"saturation.limit_V = {cfg.saturation.limit_V!r} V exceeds the supply, {robot.supply_V!r} V"
        )
    if on("caster") and not on("mass"):
        raise ValueError(
            "the caster needs [mass] on: it carries load, and so has any effect, only when the "
            "centre of mass is ahead of the axle (config/robot.toml puts it on the axle)"
        )
    stiffest = max(cfg.tyre.longitudinal_N_s_per_m, cfg.tyre.lateral_N_s_per_m)
    if on("backlash") and on("tyre") and stiffest * cfg.max_substep_s > MAX_TYRE_STIFFNESS_X_SUBSTEP:
        raise ValueError(
            f"with backlash on, a tyre stiffness of {stiffest!r} N·s/m at {cfg.max_substep_s!r} s substeps "
            f"makes the gear contact chatter (stiffness × substep must be at most "
            f"{MAX_TYRE_STIFFNESS_X_SUBSTEP!r}): lower the stiffness or max_substep_s"
        )
    return _Effective(
        com_x_m=cfg.mass.com_ahead_of_axle_m if on("mass") else robot.com_offset_m,
        rotor_at_wheel_kgm2=robot.gear_ratio**2 * cfg.inertia.rotor_kgm2 if on("inertia") else 0.0,
        wheel_kgm2=cfg.inertia.wheel_kgm2 if on("inertia") else 0.0,
        backlash_rad=cfg.backlash.wheel_rad if on("backlash") else 0.0,
        coulomb_Nm=cfg.friction.coulomb_Nm if on("friction") else 0.0,
        viscous_Nms_per_rad=cfg.friction.viscous_Nms_per_rad if on("friction") else 0.0,
        dead_V=cfg.dead_zone.voltage_V if on("dead_zone") else 0.0,
        limit_V=min(cfg.saturation.limit_V, robot.supply_V) if on("saturation") else robot.supply_V,
        tyre_slips=on("tyre"),
        c_long=cfg.tyre.longitudinal_N_s_per_m if on("tyre") else rigid,
        c_lat=cfg.tyre.lateral_N_s_per_m if on("tyre") else rigid,
        caster=on("caster"),
        caster_pivot_m=cfg.caster.pivot_ahead_of_axle_m,
        caster_trail_m=cfg.caster.trail_m,
        caster_swivel=cfg.caster.swivel_damping_Nms_per_rad,
        caster_c_lat=cfg.caster.lateral_N_s_per_m,
        caster_rolling=cfg.caster.rolling_resistance,
    )


# --- the pymunk space -----------------------------------------------------------------------------


class RobotSpace(NamedTuple):
    """What build_robot_space returns: the space and the handles the plant steps and reads."""

    space: pymunk.Space
    chassis: pymunk.Body  # origin at the axle midpoint P, body x along the robot axis
    outline: pymunk.Poly  # the chassis collision shape
    walls: tuple[pymunk.Shape, ...]  # every static shape, in the space or not
    timed: tuple[tuple[Box, pymunk.Shape], ...]  # boxes there only for a while


def build_robot_space(
    cfg: PymunkConfig,
    mass_kg: float,
    moment_kgm2: float,
    com_x_m: float,
    pose_p: tuple[float, float, float],
    obstacles: tuple[Box, ...] = (),
) -> RobotSpace:
    """A top-view pymunk space (no gravity in the plane) with the chassis at pose_p, the walls of
    cfg and the scenario's obstacles; boxes with a time window are in the space only if they
    are there at t = 0 (the plant adds and removes them as their windows open and close).

    The chassis body's origin is the axle midpoint P (body.position is P, body.angle the heading);
    its centre of gravity is com_x_m ahead of P; mass_kg and moment_kgm2 (about the centre of
    gravity) are set on the body, the collision shape carries no mass. The wheels and the caster
    are not pymunk bodies: their forces are applied to the chassis by the plant.
    """
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = 1.0
    space.collision_slop = 5e-4  # m of allowed overlap (pymunk's default, 0.1, is for pixels)
    body = pymunk.Body(mass_kg, moment_kgm2)
    body.center_of_gravity = (com_x_m, 0.0)
    x, y, theta = pose_p
    body.angle = theta  # before the position: setting the angle rotates about the centre of gravity
    body.position = (x, y)
    ch = cfg.chassis
    half_w = 0.5 * ch.width_m
    outline = pymunk.Poly(
        body, [(ch.front_m, -half_w), (ch.front_m, half_w), (-ch.rear_m, half_w), (-ch.rear_m, -half_w)]
    )
    outline.friction = ch.wall_friction
    outline.elasticity = 0.0
    space.add(body, outline)
    walls: list[pymunk.Shape] = []
    boxes = list(obstacles)
    if cfg.walls.enabled:
        radius = 0.5 * cfg.walls.thickness_m
        walls += [pymunk.Segment(space.static_body, a, b, radius) for a, b in cfg.walls.segments]
        boxes += cfg.walls.boxes
    timed = []
    for box in boxes:
        c, s = math.cos(box.angle_rad), math.sin(box.angle_rad)
        hx, hy = 0.5 * box.size_m[0], 0.5 * box.size_m[1]
        corners = [(sx * hx, sy * hy) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        cx, cy = box.center_m
        shape = pymunk.Poly(space.static_body, [(cx + c * u - s * v, cy + s * u + c * v) for u, v in corners])
        walls.append(shape)
        if box.from_s > 0.0 or box.until_s < math.inf:
            timed.append((box, shape))
    for shape in walls:
        shape.friction = ch.wall_friction
        shape.elasticity = 0.0
    timed_shapes = {id(shape) for _, shape in timed}
    space.add(*[w for w in walls if id(w) not in timed_shapes], *[w for b, w in timed if b.active(0.0)])
    return RobotSpace(space, body, outline, tuple(walls), tuple(timed))


# --- the tyre -----------------------------------------------------------------------------------------


def tyre_force(
    slip_long_m_s: float, slip_lat_m_s: float, c_long: float, c_lat: float, limit_N: float
) -> tuple[float, float, float, float, float, float]:
    """Contact force of one wheel and its Jacobian: (Fx, Fy, dFx/dsx, dFx/dsy, dFy/dsx, dFy/dsy).

    F = F0·μN·tanh(|F0|/μN)/|F0| with F0 = (c_long·sx, c_lat·sy): linear (stiff) for small slip,
    |F| → μN (limit_N) for large, along F0 (friction circle). Slips in m/s, forces in N.
    """
    ux, uy = c_long * slip_long_m_s, c_lat * slip_lat_m_s
    if limit_N <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    k = math.hypot(ux, uy)
    z = k / limit_N
    if z < 1e-4:
        # series: φ = tanh(z)/z ≈ 1 − z²/3, φ'(k)/k ≈ −2/(3 μN²)
        phi = 1.0 - z * z / 3.0
        g = -2.0 / (3.0 * limit_N * limit_N)
    else:
        th = math.tanh(z)
        phi = th / z
        g = (1.0 - th * th - phi) / (k * k)  # φ'(k)/k, φ'(k) = (sech²z − φ)/k
    gx, gy = g * ux, g * uy
    return (
        phi * ux,
        phi * uy,
        (phi + gx * ux) * c_long,
        gx * uy * c_lat,
        gy * ux * c_long,
        (phi + gy * uy) * c_lat,
    )


def _solve5(rows: list[tuple[float, ...]]) -> list[float]:
    """x with a·x = b for five unknowns; rows: [a_i0, ..., a_i4, b_i] each (the list is reordered).

    Gaussian elimination with partial pivoting: the pivot is the first row with the largest
    |entry|, and each elimination leaves the remaining rows without their first column. Unrolled
    because it runs every substep; `if f` skips a row with nothing to eliminate.
    """
    # unknown 0
    piv, big = 0, abs(rows[0][0])
    for i in (1, 2, 3, 4):
        mag = abs(rows[i][0])
        if mag > big:
            piv, big = i, mag
    if piv:
        rows[0], rows[piv] = rows[piv], rows[0]
    a00, a01, a02, a03, a04, b0 = rows[0]
    inv = 1.0 / a00
    rest = []
    for o0, o1, o2, o3, o4, ob in rows[1:]:
        f = o0 * inv
        rest.append(
            (o1 - f * a01, o2 - f * a02, o3 - f * a03, o4 - f * a04, ob - f * b0)
            if f
            else (o1, o2, o3, o4, ob)
        )
    # unknown 1
    piv, big = 0, abs(rest[0][0])
    for i in (1, 2, 3):
        mag = abs(rest[i][0])
        if mag > big:
            piv, big = i, mag
    if piv:
        rest[0], rest[piv] = rest[piv], rest[0]
    a11, a12, a13, a14, b1 = rest[0]
    inv = 1.0 / a11
    rows = rest
    rest = []
    for o1, o2, o3, o4, ob in rows[1:]:
        f = o1 * inv
        rest.append((o2 - f * a12, o3 - f * a13, o4 - f * a14, ob - f * b1) if f else (o2, o3, o4, ob))
    # unknown 2
    piv, big = 0, abs(rest[0][0])
    for i in (1, 2):
        mag = abs(rest[i][0])
        if mag > big:
            piv, big = i, mag
    if piv:
        rest[0], rest[piv] = rest[piv], rest[0]
    a22, a23, a24, b2 = rest[0]
    inv = 1.0 / a22
    rows = rest
    rest = []
    for o2, o3, o4, ob in rows[1:]:
        f = o2 * inv
        rest.append((o3 - f * a23, o4 - f * a24, ob - f * b2) if f else (o3, o4, ob))
    # unknown 3, and 4 from the last row
    (a33, a34, b3), (o3, o4, ob) = rest
    if abs(o3) > abs(a33):
        (a33, a34, b3), (o3, o4, ob) = (o3, o4, ob), (a33, a34, b3)
    f = o3 * (1.0 / a33)
    if f:
        o4, ob = o4 - f * a34, ob - f * b3
    # back substitution, the last unknown first; each row subtracts its known terms in order
    x4 = ob / o4
    x3 = (b3 - a34 * x4) / a33
    x2 = (b2 - a23 * x3 - a24 * x4) / a22
    x1 = (b1 - a12 * x2 - a13 * x3 - a14 * x4) / a11
    x0 = (b0 - a01 * x1 - a02 * x2 - a03 * x3 - a04 * x4) / a00
    return [x0, x1, x2, x3, x4]


def _tyre_linearisation(
    slip_long_m_s: float, slip_lat_m_s: float, p: _Effective, limit_N: float
) -> tuple[float, float, float, float, float, float]:
    """The tyre force linearised about the slips, F ≈ b + J·slip: (b_long, b_lat, J_ll, J_lt, J_tl, J_tt).

    Without [tyre] the rigid contact: b = 0, J = diag(c_long, c_lat).
    """
    if not p.tyre_slips:
        return (0.0, 0.0, p.c_long, 0.0, 0.0, p.c_lat)
    s_long, s_lat = slip_long_m_s, slip_lat_m_s
    fx, fy, jxx, jxy, jyx, jyy = tyre_force(s_long, s_lat, p.c_long, p.c_lat, limit_N)
    return (fx - jxx * s_long - jxy * s_lat, fy - jyx * s_long - jyy * s_lat, jxx, jxy, jyx, jyy)


def _tyre_rows(
    lin: tuple[float, float, float, float, float, float],
    ma: tuple[float, ...],
    mb: tuple[float, ...],
    q: float,
    pred_a: float,
    pred_b: float,
) -> tuple[list[float], list[float]]:
    """One wheel's two tyre equations as rows [coefficients of the 5 forces..., right-hand side]:
    F = b + J·(slip after the substep), slip = (q − ma·F − pred_a, −mb·F − pred_b), with ma, mb
    the longitudinal and lateral mobility rows (ma including the drive's own compliance). The
    caller adds the 1 of F itself on the diagonal."""
    b_l, b_t, jll, jlt, jtl, jtt = lin
    m0, m1, m2, m3, m4 = ma
    n0, n1, n2, n3, n4 = mb
    row_a = [
        jll * m0 + jlt * n0,
        jll * m1 + jlt * n1,
        jll * m2 + jlt * n2,
        jll * m3 + jlt * n3,
        jll * m4 + jlt * n4,
    ]
    row_b = [
        jtl * m0 + jtt * n0,
        jtl * m1 + jtt * n1,
        jtl * m2 + jtt * n2,
        jtl * m3 + jtt * n3,
        jtl * m4 + jtt * n4,
    ]
    row_a.append(b_l + jll * (q - pred_a) - jlt * pred_b)
    row_b.append(b_t + jtl * (q - pred_a) - jtt * pred_b)
    return row_a, row_b


def _mu_under(x_m: float, y_m: float, floor_mu: float, patches: tuple[FloorPatch, ...]) -> float:
    """Floor friction at the world point (x_m, y_m): the last of the patches containing it, else floor_mu."""
    mu = floor_mu
    for patch in patches:
        if patch.contains(x_m, y_m):
            mu = patch.mu
    return mu


class _Mobility(NamedTuple):
    """The chassis' and drives' response over a substep h, the same while the mass is."""

    # h·(e_j · e_k/(m, m, I)): velocity change along wheel contact direction j per unit force along
    # k, rows and columns right long, right lat, left long, left lat (e = (ex, ey, z = r × e))
    hw: tuple[tuple[float, float, float, float], ...]
    z_over_i: tuple[
        float, float, float
    ]  # z/I of the directions right long, right lat (= left lat), left long
    k_engaged: float  # (J_R + J_w)/h + damping: a closed gear's implicit-Euler stiffness
    k_wheel: float  # J_w/h: a wheel alone in the dead band
    k_motor: float  # J_R/h + damping: a motor alone in the dead band


class _Piece(NamedTuple):
    """What stays the same over the substeps of one piece of a step (step() splits at every
    event, so pushes, patches, obstacles and the payload change only between pieces)."""

    mobility: _Mobility
    push_f: float  # the scenario's pushes: force along the axis, N, and torque, N·m
    push_t: float
    patches: tuple[FloorPatch, ...]  # the floor patches there now
    limit_wheel: float  # μN of each wheel off the patches (math.inf: no limit)
    limit_caster: float  # μN of the caster off the patches


# --- the plant --------------------------------------------------------------------------------------


class PymunkPlant:
    """A pymunk chassis on two motor-driven tyred wheels and a caster; implements sim_mcu.plant.Plant."""

    def __init__(
        self,
        robot: RobotParams,
        config: PymunkConfig | None = None,
        initial_pose: InitialPose | tuple[float, float, float] = (0.0, 0.0, 0.0),
        disturbance: Disturbance | None = None,
        payload: Iterable[PayloadEvent] = (),
        floor_mu: float | None = None,
        pushes: Iterable[Push] = (),
        patches: Iterable[FloorPatch] = (),
        obstacles: Iterable[Box] = (),
        *,
        max_substep_s: float | None = None,
    ) -> None:
        self.robot = robot
        self.config = cfg = config if config is not None else load_pymunk_config()
        self.params = p = _effective(robot, cfg)
        # constants of the substep
        self._wheel_r, self._big_r = robot.wheel_radius_m, robot.half_axle_m
        cs, c_lat, e = p.caster_swivel, p.caster_c_lat, p.caster_trail_m
        self._caster_c_eff = c_lat * cs / (cs + c_lat * e * e)  # the caster wheel's sideways damping
        self._half_gap = 0.5 * p.backlash_rad
        self.floor_mu = cfg.floor.default_mu if floor_mu is None else float(floor_mu)
        if not (math.isfinite(self.floor_mu) and self.floor_mu >= 0.0):
            raise ValueError(f"floor_mu must be a non-negative number, got {floor_mu!r}")
        self._patches = tuple(patch for patch in (*cfg.floor.patches, *patches) if patch.enabled)
        obstacles = tuple(obstacles)
        self.max_substep_s = cfg.max_substep_s if max_substep_s is None else max_substep_s
        if not (math.isfinite(self.max_substep_s) and 0.0 < self.max_substep_s <= MAX_SUBSTEP_LIMIT_S):
            raise ValueError(
                f"max_substep_s must be in (0, {MAX_SUBSTEP_LIMIT_S}] s, got {self.max_substep_s!r}"
            )

        # Patches and boxes come and go at piece boundaries, as payload events do.
        windows = [*self._patches, *obstacles, *(cfg.walls.boxes if cfg.walls.enabled else ())]
        edges = [t for w in windows for t in (w.from_s, w.until_s) if 0.0 < t < math.inf]
        self._timeline = Timeline(payload, pushes, edges)
        # every time at which step() must split or something changes; the times between are quiet
        pushes_edges = [e for q in self._timeline.pushes for e in (q.t_s, q.t_s + q.duration_s)]
        self._changes = sorted({*edges, *pushes_edges, *(ev.t_s for ev in self._timeline.payload)})
        mass = robot.mass_kg
        for event in self._timeline.payload:
            mass += event.added_mass_kg
            if mass <= 0.0:
                raise ValueError(f"payload events make the mass {mass!r} kg; it must stay positive")
        dist = disturbance or Disturbance()
        self._dist_amp, self._dist_freq = dist.amplitude, dist.frequency_rad_s

        # The reported pose is that of the host's C (config/robot.toml's d ahead of P), as in the
        # analytic plant; the chassis body's origin is P.
        pose = initial_pose.as_tuple() if isinstance(initial_pose, InitialPose) else tuple(initial_pose)
        x, y, theta = (float(c) for c in pose)
        d = robot.com_offset_m
        self._payload_kg = 0.0
        m, moment, com_x = self._mass_properties()
        self.handles = build_robot_space(
            cfg, m, moment, com_x, (x - d * math.cos(theta), y - d * math.sin(theta), theta), obstacles
        )
        self._body = self.handles.chassis
        self._cp_body = self._body._body  # chipmunk's cpBody*, for _substep
        self._space = self.handles.space
        # _substep steps chipmunk's cpSpace directly: pymunk's Space.step adds only the bookkeeping
        # for callbacks and for adding or removing during a step, which this space never has
        self._cp_space = self._space._space
        walls = set(self.handles.walls)
        if any(hit.shape in walls for hit in self._space.shape_query(self.handles.outline)):
            raise ValueError(
                f"the robot's initial pose ({x!r}, {y!r}, {theta!r}) puts its chassis into a wall "
                "of config/pymunk.toml"
            )
        self._set_mass(m, moment, com_x)

        # Per drive (index 0 right, 1 left), in wheel units (motor angle / N):
        self._w = [0.0, 0.0]  # wheel speed, rad/s
        self._wm = [0.0, 0.0]  # motor speed / N
        self._th_w = [0.0, 0.0]  # wheel angle
        self._phi_m = [0.0, 0.0]  # motor angle / N
        # gear: +1 / −1 teeth in contact driving forward / backward, 0 open (in the dead band);
        # with no backlash the gear is rigid and _side stays 0 with _engaged True.
        self._engaged = [p.backlash_rad == 0.0] * 2
        self._side = [0, 0]
        self._sigma = [0, 0]  # sign of the drive's friction while engaged; 0 = stuck (Coulomb)
        self._beta = cfg.caster.initial_angle_rad  # caster wheel angle to the body x axis
        self._t = 0.0
        self._apply_due_events()
        self._next_change = self._change_after(self._t)
        # caches of step(): the drive torques of the last voltages, the last piece's constants
        self._voltages: tuple[float, float] | None = None
        self._drive = (0.0, 0.0)
        self._last_piece: tuple[float, float, int, float, _Piece] | None = None

    @classmethod
    def from_scenario(
        cls,
        robot: RobotParams,
        scenario: Scenario,
        config: PymunkConfig | str | Path | None = None,
        **options: Any,
    ) -> PymunkPlant:
        """A plant starting as the scenario says; its floor.mu is the floor friction."""
        if config is not None and not isinstance(config, PymunkConfig):
            config = load_pymunk_config(config)
        mu = scenario.floor.mu if scenario.floor is not None else None
        return cls(
            robot,
            config,
            scenario.robot_initial_pose,
            scenario.disturbance,
            scenario.payload,
            mu,
            scenario.pushes,
            scenario.floor.patches if scenario.floor is not None else (),
            scenario.obstacles,
            **options,
        )

    # --- Plant interface -------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Plant time in seconds, 0 at construction."""
        return self._t

    @property
    def mass_kg(self) -> float:
        """The robot's mass now, payload included."""
        return self._mass

    def step(self, dt_s: float, u_r_V: float, u_l_V: float) -> None:
        """Advance by dt_s with the motor voltages (right, left) held; splits at payload events
        and at the starts and ends of pushes."""
        check_step(dt_s, u_r_V, u_l_V, self.robot.supply_V)
        if (u_r_V, u_l_V) != self._voltages:  # the emulator holds them for many steps
            self._voltages = (u_r_V, u_l_V)
            self._drive = (self._drive_torque(u_r_V), self._drive_torque(u_l_V))
        t_end = self._t + dt_s
        if t_end < self._next_change:
            # nothing starts, ends or happens within (t, t_end]: one piece, like the last
            self._integrate(self._t, t_end)
            self._t = t_end
            return
        for start, stop in self._timeline.pieces(self._t, t_end):
            self._last_piece = None  # pushes, patches or the mass may change at its ends
            self._integrate(start, stop)
            self._t = stop
            self._apply_due_events()
            self._sync_obstacles()
        self._last_piece = None
        self._next_change = self._change_after(self._t)

    def _integrate(self, start: float, stop: float) -> None:
        """Integrate one piece, from start to stop, in equal substeps."""
        span = stop - start
        if span <= 0.0:
            return
        last = self._last_piece
        if last is not None and last[0] == span and last[1] == self.max_substep_s:
            n, h, piece = last[2], last[3], last[4]
        else:
            n = substeps(span, self.max_substep_s)
            h = span / n
            piece = self._piece(h, start + 0.5 * h)
            self._last_piece = (span, self.max_substep_s, n, h, piece)
        drive = self._drive
        for i in range(n):
            self._substep(h, start + (i + 0.5) * h, drive, piece)

    def _change_after(self, t_s: float) -> float:
        """The first time after t_s at which a push, patch, obstacle or payload starts or ends (inf: none)."""
        i = bisect.bisect_right(self._changes, t_s)
        return self._changes[i] if i < len(self._changes) else math.inf

    def motor_angles_rad(self) -> tuple[float, float]:
        """Cumulative motor-shaft angles (right, left), the encoder side of the gear and its backlash."""
        n = self.robot.gear_ratio
        return (n * self._phi_m[0], n * self._phi_m[1])

    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, theta_rad) of C as config/robot.toml places it (d ahead of P); theta unwrapped."""
        body = self._body
        x, y = body.position
        th = body.angle
        d = self.robot.com_offset_m
        return (x + d * math.cos(th), y + d * math.sin(th), th)

    def velocity(self) -> tuple[float, float]:
        """(v_m_s, omega_rad_s): the axle midpoint's speed along the robot axis and the turn rate."""
        body = self._body
        vx, vy = body.velocity
        th = body.angle
        return (math.cos(th) * vx + math.sin(th) * vy, body.angular_velocity)

    # --- extra read-outs for tests and logs --------------------------------------------------------

    def wheel_angles_rad(self) -> tuple[float, float]:
        """Cumulative wheel angles (right, left): the far side of the gear from the encoder."""
        return (self._th_w[0], self._th_w[1])

    def gear_gap_rad(self) -> tuple[float, float]:
        """Motor angle / N − wheel angle (right, left): within ±backlash/2, + when driving forward."""
        return (self._phi_m[0] - self._th_w[0], self._phi_m[1] - self._th_w[1])

    def slip_m_s(self) -> tuple[float, float]:
        """Rim speed − ground speed of the contact point along the wheel (right, left), m/s."""
        ux, _, om = self._body_velocity()
        big_r = self.robot.half_axle_m
        r = self.robot.wheel_radius_m
        return (r * self._w[0] - (ux + om * big_r), r * self._w[1] - (ux - om * big_r))

    @property
    def caster_angle_rad(self) -> float:
        """Caster wheel angle to the robot axis (0 = trailing straight behind its pivot)."""
        return self._beta

    # --- internals -------------------------------------------------------------------------------

    def _drive_torque(self, u_V: float) -> float:
        """Wheel torque at standstill, N·KT·u_eff/Ra, after saturation and dead zone."""
        p = self.params
        u = max(-p.limit_V, min(p.limit_V, u_V))
        mag = abs(u) - p.dead_V
        if mag <= 0.0:
            return 0.0
        return self.robot.torque_gain * math.copysign(mag, u)

    def _mass_properties(self) -> tuple[float, float, float]:
        """(mass, moment about the centre of gravity, centre of gravity x) with the payload at P."""
        m0, x0, i0 = self.robot.mass_kg, self.params.com_x_m, self.robot.inertia_kgm2
        m = m0 + self._payload_kg
        xg = m0 * x0 / m
        moment = i0 + m0 * (x0 - xg) ** 2 + self._payload_kg * xg**2
        return m, moment, xg

    def _set_mass(self, mass: float, moment: float, com_x: float) -> None:
        body = self._body
        pos = body.position
        vel = body.velocity_at_local_point((com_x, 0.0))
        body.mass = mass
        body.moment = moment
        body.center_of_gravity = (com_x, 0.0)
        body.position = pos
        body.velocity = vel
        self._mass, self._moment, self._xg = mass, moment, com_x
        self._inv_m, self._inv_i = 1.0 / mass, 1.0 / moment
        self._last_mobility: tuple[float, _Mobility] | None = None  # (h, its _Mobility)
        p = self.params
        weight = mass * GRAVITY_M_S2
        contact = p.caster_pivot_m - p.caster_trail_m  # caster contact, + ahead of the axle
        self._load_caster = weight * max(0.0, com_x / contact)
        self._load_wheel = 0.5 * (weight - self._load_caster)

    def _sync_obstacles(self) -> None:
        """Put in the space exactly the timed boxes that are there now."""
        present = self._space.shapes  # a view
        for box, shape in self.handles.timed:
            if box.active(self._t) and shape not in present:
                self._space.add(shape)
            elif not box.active(self._t) and shape in present:
                self._space.remove(shape)

    def _apply_due_events(self) -> None:
        added = self._timeline.take_payload(self._t)
        if added:
            self._payload_kg += added
            m, moment, xg = self._mass_properties()
            if moment <= 0.0:
                raise ValueError("payload events make the moment of inertia non-positive")
            self._set_mass(m, moment, xg)

    def _body_velocity(self) -> tuple[float, float, float]:
        """(ux, uy, ω): the centre of gravity's velocity in body axes and the turn rate."""
        body = self._body
        vx, vy = body.velocity
        th = body.angle
        c, s = math.cos(th), math.sin(th)
        return (c * vx + s * vy, -s * vx + c * vy, body.angular_velocity)

    def _piece(self, h: float, t_mid: float) -> _Piece:
        """The constants of a piece with substep h; t_mid: the middle of its first substep."""
        # step(0.001) gives one substep length for long stretches (t + dt − t rounds alike)
        mobility = self._last_mobility
        if mobility is None or mobility[0] != h:
            mobility = self._last_mobility = (h, self._mobility(h))
        # step() splits at the pushes' edges, so t_mid is inside or out for the whole piece
        push_f, push_t = self._timeline.push(t_mid)
        return _Piece(
            mobility[1],
            push_f,
            push_t,
            tuple(patch for patch in self._patches if patch.active(self._t)),
            self.floor_mu * self._load_wheel if self.params.tyre_slips else math.inf,
            self.floor_mu * self._load_caster,
        )

    def _mobility(self, h: float) -> _Mobility:
        """The chassis' mobility at the wheel contacts and the drives' stiffnesses for substep h."""
        p = self.params
        big_r, xg = self._big_r, self._xg
        inv_m, inv_i = self._inv_m, self._inv_i
        rows = ((1.0, 0.0, big_r), (0.0, 1.0, -xg), (1.0, 0.0, -big_r), (0.0, 1.0, -xg))
        weighted = [(ex * inv_m, ey * inv_m, z * inv_i) for ex, ey, z in rows]
        damp = self.robot.damping + p.viscous_Nms_per_rad
        return _Mobility(
            hw=tuple(
                tuple(h * (ej[0] * wk[0] + ej[1] * wk[1] + ej[2] * wk[2]) for wk in weighted) for ej in rows
            ),
            z_over_i=(weighted[0][2], weighted[1][2], weighted[2][2]),
            k_engaged=(p.rotor_at_wheel_kgm2 + p.wheel_kgm2) / h + damp,
            k_wheel=p.wheel_kgm2 / h,
            k_motor=p.rotor_at_wheel_kgm2 / h + damp,
        )

    def _substep(self, h: float, t_mid: float, drive: tuple[float, float], piece: _Piece) -> None:
        """One implicit step of the wheels, tyres and caster, then one pymunk step of length h."""
        # The hot loop (2000 calls per simulated second), hence flat: the body is read and
        # written through chipmunk directly, what a piece holds constant is in `piece`, the
        # contact forces are always five (right long, right lat, left long, left lat, caster
        # lat; without the caster its equation is F = 0) and the 5×5 solve is unrolled. The
        # arithmetic is that of the plain form: with rows e_k = (ex, ey, z = r × e about the
        # centre of gravity), w_k = (ex/m, ey/m, z/I), the mobility is h·(e_j·w_k) and the
        # predicted velocities pred_j = vel_j + h·(e_j·(gx/m, gy/m, gt/I)), each sum taken in
        # that order; terms that are exactly 1·x or 0·x are written x or left out.
        p = self.params
        cp_body = self._cp_body
        r, big_r = self._wheel_r, self._big_r
        xg, inv_m, inv_i = self._xg, self._inv_m, self._inv_i
        mob = piece.mobility
        th = _cp.cpBodyGetAngle(cp_body)
        c, s = math.cos(th), math.sin(th)
        v_world = _cp.cpBodyGetVelocity(cp_body)
        vx, vy = v_world.x, v_world.y
        om = _cp.cpBodyGetAngularVelocity(cp_body)
        ux, uy = c * vx + s * vy, -s * vx + c * vy

        # Explicit forces in body axes (gx, gy) and torque about the centre of gravity (gt):
        # the scenario's τ̄d of (23) (a force against the robot axis and a torque against ω) ...
        dist = self._dist_amp * math.sin(self._dist_freq * t_mid) if self._dist_amp else 0.0
        # ... the scenario's pushes (the same over the piece) ...
        gx, gy, gt = -dist + piece.push_f, 0.0, -dist + piece.push_t
        # ... and the caster's rolling resistance along its wheel.
        caster = p.caster and self._load_caster > 0.0
        if caster:
            cb, sb = math.cos(self._beta), math.sin(self._beta)
            e = p.caster_trail_m
            pcx, pcy = p.caster_pivot_m - e * cb, -e * sb  # contact point, body axes from P
            vcx, vcy = ux - om * pcy, uy + om * (pcx - xg)
            roll = (
                -p.caster_rolling
                * self._load_caster
                * math.tanh((cb * vcx + sb * vcy) / _ROLLING_SMOOTHING_M_S)
            )
            gx += roll * cb
            gy += roll * sb
            gt += (pcx - xg) * roll * sb - pcy * roll * cb

        # Contact directions: right long (1, 0, R), right lat (0, 1, −x_g), left long (1, 0, −R),
        # left lat (0, 1, −x_g) [, caster lat (−sin β, cos β, z4)]; force k along direction k.
        # vel: rigid-body velocity of each contact point along its direction; pred: the same
        # after the explicit forces alone; hw: mobility, the wheels' part from the piece.
        vel_rl, vel_rt, vel_ll = ux + om * big_r, uy - om * xg, ux - om * big_r
        vel_lt = vel_rt
        gw0, gw1, gw2 = gx * inv_m, gy * inv_m, gt * inv_i
        pred = (
            vel_rl + h * (gw0 + big_r * gw2),
            vel_rt + h * (gw1 - xg * gw2),
            vel_ll + h * (gw0 - big_r * gw2),
            vel_lt + h * (gw1 - xg * gw2),
        )
        hw0, hw1, hw2, hw3 = mob.hw
        if caster:
            ex4, ey4, z4 = -sb, cb, (pcx - xg) * cb + pcy * sb
            vel_c = -sb * vcx + cb * vcy
            pred_c = vel_c + h * (ex4 * gw0 + ey4 * gw1 + z4 * gw2)
            wx4, wy4, wz4 = ex4 * inv_m, ey4 * inv_m, z4 * inv_i
            # the caster's column (each wheel direction against it) and its own row
            col1 = h * (wy4 - xg * wz4)
            hw0 = (*hw0, h * (wx4 + big_r * wz4))
            hw1 = (*hw1, col1)
            hw2 = (*hw2, h * (wx4 - big_r * wz4))
            hw3 = (*hw3, col1)
            zr, zx, zl = mob.z_over_i
            row1 = h * (ey4 * inv_m + z4 * zx)
            hw4 = (
                h * (wx4 + z4 * zr),
                row1,
                h * (wx4 + z4 * zl),
                row1,
                h * (ex4 * wx4 + ey4 * wy4 + z4 * wz4),
            )
        else:
            hw0, hw1, hw2, hw3 = (*hw0, 0.0), (*hw1, 0.0), (*hw2, 0.0), (*hw3, 0.0)

        # tyre linearisations (F ≈ b + J·slip) about the slips at the start of the substep
        w_now = self._w
        engaged, sigma, side = self._engaged, self._sigma, self._side
        jw = p.wheel_kgm2
        massless = [not engaged[0] and jw == 0.0, not engaged[1] and jw == 0.0]
        patches = piece.patches
        if not p.tyre_slips:
            limits = (math.inf, math.inf)
        elif patches:
            pos = _cp.cpBodyGetPosition(cp_body)
            px, py = pos.x, pos.y
            load = self._load_wheel
            limits = (
                _mu_under(px + s * big_r, py - c * big_r, self.floor_mu, patches) * load,
                _mu_under(px - s * big_r, py + c * big_r, self.floor_mu, patches) * load,
            )
        else:
            limits = (piece.limit_wheel, piece.limit_wheel)
        tyre = [
            _tyre_linearisation(0.0 if massless[0] else r * w_now[0] - vel_rl, -vel_rt, p, limits[0]),
            _tyre_linearisation(0.0 if massless[1] else r * w_now[1] - vel_ll, -vel_lt, p, limits[1]),
        ]
        if caster:
            # massless caster with swivel damping cs: the floor's sideways force on its wheel,
            # F = −c_eff·(sideways speed of the chassis point at the contact), saturating at μN
            c_eff = self._caster_c_eff
            if patches:
                pos = _cp.cpBodyGetPosition(cp_body)
                px, py = pos.x, pos.y
                mu_c = _mu_under(px + c * pcx - s * pcy, py + s * pcx + c * pcy, self.floor_mu, patches)
                limit_c = mu_c * self._load_caster
            else:
                limit_c = piece.limit_caster
            if limit_c > 0.0:
                th_z = math.tanh(-c_eff * vel_c / limit_c)
                k_c = c_eff * (1.0 - th_z * th_z)
                b_c = limit_c * th_z + k_c * vel_c
            else:
                k_c = b_c = 0.0
            row_c = (
                k_c * hw4[0],
                k_c * hw4[1],
                k_c * hw4[2],
                k_c * hw4[3],
                k_c * hw4[4] + 1.0,
                b_c - k_c * pred_c,
            )
        else:
            row_c = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0)

        je = p.rotor_at_wheel_kgm2 + jw
        tau_c = p.coulomb_Nm
        for _ in range(_MAX_MODE_PASSES):
            # each drive: wheel speed = (A − r·F_long)/K, i.e. rim slip = q − p·F_long − ground speed
            coef = []
            for i in (0, 1):
                if engaged[i]:
                    if tau_c > 0.0 and sigma[i] == 0:
                        coef.append((0.0, 0.0, 0.0, 0.0))  # stuck: wheel speed 0
                        continue
                    k_i = mob.k_engaged
                    a_i = je * w_now[i] / h + drive[i] - tau_c * sigma[i]
                elif jw > 0.0:
                    k_i = mob.k_wheel
                    a_i = jw * w_now[i] / h
                else:
                    coef.append((0.0, 0.0, 0.0, 0.0))  # massless free wheel: F_long = 0
                    continue
                coef.append((r * r / k_i, r * a_i / k_i, k_i, a_i))
            # the linear system, rows [coefficients of the five forces..., right-hand side]
            p_r, p_l = coef[0][0], coef[1][0]
            ra, rb = _tyre_rows(
                tyre[0], (hw0[0] + p_r, hw0[1], hw0[2], hw0[3], hw0[4]), hw1, coef[0][1], pred[0], pred[1]
            )
            la, lb = _tyre_rows(
                tyre[1], (hw2[0], hw2[1], hw2[2] + p_l, hw2[3], hw2[4]), hw3, coef[1][1], pred[2], pred[3]
            )
            ra[0] += 1.0
            rb[1] += 1.0
            la[2] += 1.0
            lb[3] += 1.0
            if massless[0]:
                ra = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            if massless[1]:
                la = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
            force = _solve5([ra, rb, la, lb, row_c])
            # the linearisation may overshoot the friction circle within a substep: clip
            for i in (0, 1):
                f_l, f_t = force[2 * i], force[2 * i + 1]
                mag = math.hypot(f_l, f_t)
                if mag > limits[i]:
                    force[2 * i], force[2 * i + 1] = f_l * limits[i] / mag, f_t * limits[i] / mag
            if caster and abs(force[4]) > limit_c:
                force[4] = math.copysign(limit_c, force[4])
            # new wheel speeds, and whether the guessed modes (stuck / sliding, gear closed / open) hold
            w_new = [0.0, 0.0]
            consistent = True
            for i in (0, 1):
                f_l = force[2 * i]
                k_i, a_i = coef[i][2], coef[i][3]
                if massless[i]:
                    hw_i = (hw0, hw2)[i]
                    w_new[i] = (pred[2 * i] + sum(hw_i[k] * force[k] for k in range(5))) / r
                    continue
                w_new[i] = (a_i - r * f_l) / k_i if k_i else 0.0
                if not engaged[i]:
                    continue
                if tau_c > 0.0:
                    if sigma[i] == 0:
                        need = je * w_now[i] / h + drive[i] - r * f_l  # torque friction must hold
                        if abs(need) > tau_c:
                            sigma[i] = 1 if need > 0.0 else -1
                            consistent = False
                    elif w_new[i] * sigma[i] < 0.0:
                        sigma[i] = 0
                        consistent = False
                if side[i]:
                    gear_torque = jw * (w_new[i] - w_now[i]) / h + r * f_l
                    if gear_torque * side[i] < 0.0:  # the teeth would pull: they part
                        engaged[i] = False
                        side[i] = 0
                        if jw == 0.0:
                            massless[i] = True
                            tyre[i] = _tyre_linearisation(0.0, -(vel_rt, vel_lt)[i], p, limits[i])
                        consistent = False
            if consistent:
                break

        f0, f1, f2, f3, f4 = force
        fx_b = f0 + f2 + gx
        fy_b = f1 + f3 + gy
        torque = gt + (big_r * f0 - xg * f1 - big_r * f2 - xg * f3)
        if caster:
            fx_b += ex4 * f4
            fy_b += ey4 * f4
            torque += z4 * f4
            # swivel: c_s·β' balances the trail's moment of the sideways force
            self._beta += h * (-e * f4 / p.caster_swivel)
        _cp.cpBodySetForce(cp_body, (c * fx_b - s * fy_b, s * fx_b + c * fy_b))
        _cp.cpBodySetTorque(cp_body, torque)
        _cp.cpSpaceStep(self._cp_space, h)

        # drive trains
        half_gap = self._half_gap
        jr = p.rotor_at_wheel_kgm2
        for i in (0, 1):
            w_i = w_new[i]
            self._w[i] = w_i
            self._th_w[i] += h * w_i
            if engaged[i]:
                self._wm[i] = w_i
                self._phi_m[i] += h * w_i
                continue
            # open gear: the motor runs on its own (implicit Euler, exact Coulomb stick)
            k_m = mob.k_motor
            a_m = jr * self._wm[i] / h + drive[i]
            if a_m > tau_c:
                wm = (a_m - tau_c) / k_m
            elif a_m < -tau_c:
                wm = (a_m + tau_c) / k_m
            else:
                wm = 0.0
            self._wm[i] = wm
            self._phi_m[i] += h * wm
            gap = self._phi_m[i] - self._th_w[i]
            if abs(gap) >= half_gap:
                # the teeth meet: a plastic impact, the two inertias then share one speed
                side_i = 1 if gap > 0.0 else -1
                self._th_w[i] = self._phi_m[i] - side_i * half_gap
                total = jr + jw
                common = (jr * wm + jw * self._w[i]) / total if total > 0.0 else self._w[i]
                self._w[i] = self._wm[i] = common
                engaged[i] = True
                side[i] = side_i
                sigma[i] = (common > 0.0) - (common < 0.0)


# --- agreement with the analytic plant and speed: python -m sim_mcu.plant_pymunk ------------------


def circle_voltages(
    robot: RobotParams, seconds: float, hold_s: float = 0.016, seed: int = 0
) -> list[tuple[float, float]]:
    """Voltages (right, left), each held hold_s, for the paper circle (v = 0.05 m/s, ω = 0.05 rad/s).

    The steady-state feed-forward u = N·Kb·(v ± R·ω)/r of (23), plus a 0.8 V sine of period 7 s on
    the difference and a uniform ±0.5 V on each wheel per hold drawn from default_rng(seed).
    """
    import numpy as np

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
    from .plant_analytic import AnalyticPlant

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
    import time

    from model.robot import load_robot
    from model.scenario import load_scenario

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
