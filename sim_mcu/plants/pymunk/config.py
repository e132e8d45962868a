"""config/pymunk.toml read and checked, and the plant parameters in effect after its switches."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

# TomlTable, read_toml and display_path are model/config_file.py's TOML readers; using them keeps one style of
# error message ("<file>: <field> must be ..., got ...") for every configuration file.
from model.config_file import REPO_ROOT, TomlTable, display_path, read_toml
from model.robot import RobotParams
from model.scenario import Box, FloorPatch, read_box, read_floor_patch

DEFAULT_CONFIG = REPO_ROOT / "config" / "pymunk.toml"
# The longest internal substep allowed: the plant steps at 1 kHz or finer.
MAX_SUBSTEP_LIMIT_S = 1e-3
# With backlash on, the tooth impact (applied after the implicit tyre solve) chatters when
# tyre stiffness × substep exceeds this: measured at 0.5 ms, 1e4 N·s/m flips the sign of the
# speed change in 1.9 % of substeps (benign), 5e4 in 40 % (a limit cycle).
MAX_TYRE_STIFFNESS_X_SUBSTEP = 10.0
# The non-ideality sections of config/pymunk.toml, each with `enabled`; `ideal` turns all off.
NON_IDEALITIES = ("mass", "inertia", "backlash", "friction", "dead_zone", "saturation", "tyre", "caster")


# --- config/pymunk.toml ---------------------------------------------------------------------------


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
class EffectiveParams:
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


def effective_params(robot: RobotParams, cfg: PymunkConfig) -> EffectiveParams:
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
    return EffectiveParams(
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
