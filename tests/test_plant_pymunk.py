"""Behaviour of the rigid-body plant (sim_mcu/plants/pymunk/) and of config/pymunk.toml."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

import pytest

from experiments.compare_plants import circle_voltages, compare_with_analytic
from model.config_file import ConfigError
from model.robot import load_robot
from model.scenario import Box, Disturbance, FloorPatch, Load, PayloadEvent, Push, load_scenario
from sim_mcu.plants.interface import Plant
from sim_mcu.plants.pymunk import PymunkPlant
from sim_mcu.plants.pymunk.config import (
    DEFAULT_CONFIG,
    NON_IDEALITIES,
    FloorSection,
    PymunkConfig,
    WallsSection,
    load_pymunk_config,
)
from sim_mcu.plants.registry import make_plant

ROBOT = load_robot()
CONFIG = load_pymunk_config()
CONFIG_TEXT = DEFAULT_CONFIG.read_text(encoding="utf-8")
N, R_WHEEL, R_HALF = ROBOT.gear_ratio, ROBOT.wheel_radius_m, ROBOT.half_axle_m
G = 9.81


def run(plant: PymunkPlant, seconds: float, u_r: float, u_l: float, dt: float = 0.001) -> None:
    for _ in range(round(seconds / dt)):
        plant.step(dt, u_r, u_l)


def rim_slip_m(plant: PymunkPlant) -> float:
    """How much further the right rim has rolled than the robot has moved (straight runs from 0)."""
    x, y, _ = plant.pose()
    return R_WHEEL * plant.wheel_angles_rad()[0] - math.hypot(x, y)


# --- basic motion ----------------------------------------------------------------------------------


def test_equal_voltages_drive_a_straight_line_along_the_heading():
    plant = PymunkPlant(ROBOT, CONFIG, (0.5, -0.2, 0.7))
    run(plant, 1.0, 6.0, 6.0)
    x, y, th = plant.pose()
    assert th == pytest.approx(0.7, abs=1e-12)
    assert abs(plant.velocity()[1]) < 1e-12
    assert math.hypot(x - 0.5, y + 0.2) > 0.02
    assert math.atan2(y + 0.2, x - 0.5) == pytest.approx(0.7, abs=1e-9)
    assert plant.motor_angles_rad()[0] == pytest.approx(plant.motor_angles_rad()[1], abs=1e-9)


def test_opposite_voltages_spin_in_place_counter_clockwise_when_the_right_wheel_goes_forward():
    plant = PymunkPlant(ROBOT, CONFIG, (1.0, 2.0, 0.3))
    run(plant, 1.0, 6.0, -6.0)
    x, y, th = plant.pose()
    assert th > 0.3 + 0.1
    assert math.hypot(x - 1.0, y - 2.0) < 2e-3  # the axle midpoint stays put (within the tyres' give)
    right, left = plant.motor_angles_rad()
    assert right > 0.0 > left


def test_left_wheel_forward_turns_clockwise():
    plant = PymunkPlant(ROBOT, CONFIG)
    run(plant, 0.5, -6.0, 6.0)
    assert plant.pose()[2] < -0.02


def test_without_non_idealities_equal_voltages_settle_at_r_u_over_N_Kb():
    plant = PymunkPlant(ROBOT, replace(CONFIG, ideal=True))
    run(plant, 0.1, 12.0, 12.0)
    assert plant.velocity()[0] == pytest.approx(R_WHEEL * 12.0 / (N * ROBOT.kb_V_s_per_rad), rel=1e-3)


# --- the non-idealities ----------------------------------------------------------------------------


def test_wheels_stick_below_the_friction_limit_and_slip_above_it():
    # tyre only: at standstill each wheel pushes with torque_gain·u / r; the limit is μ·m·g/2
    limit_N = 0.8 * ROBOT.mass_kg * G / 2.0
    below_V = 0.5 * limit_N * R_WHEEL / ROBOT.torque_gain
    stick = PymunkPlant(ROBOT, CONFIG.only("tyre"), floor_mu=0.8)
    run(stick, 0.05, below_V, below_V)
    assert abs(rim_slip_m(stick)) < 5e-5
    assert max(abs(s) for s in stick.slip_m_s()) < 1e-4

    slip = PymunkPlant(ROBOT, CONFIG.only("tyre"), floor_mu=0.8)
    run(slip, 0.005, 24.0, 24.0)  # 7 × the limit
    v1 = slip.velocity()[0]
    run(slip, 0.005, 24.0, 24.0)
    # while slipping the floor gives μ·N per wheel: the robot accelerates at μ·g
    assert (slip.velocity()[0] - v1) / 0.005 == pytest.approx(0.8 * G, rel=0.02)
    assert min(slip.slip_m_s()) > 0.05
    assert rim_slip_m(slip) > 5e-4  # 10 ms ago both were at rest


def test_a_low_friction_patch_increases_slip():
    def slip_on(patches: tuple[FloorPatch, ...]) -> tuple[float, float]:
        cfg = replace(CONFIG.only("tyre"), floor=FloorSection(0.8, patches))
        plant = PymunkPlant(ROBOT, cfg, (0.0, 0.0, 0.0), floor_mu=0.8)
        run(plant, 0.1, 3.0, 3.0)  # 31 N per wheel at standstill: below 0.8·m·g/2 = 35 N
        return rim_slip_m(plant), plant.pose()[0]

    dry_slip, dry_x = slip_on(())
    wet_slip, wet_x = slip_on((FloorPatch((-1.0, -1.0), (1.0, 1.0), 0.05),))
    elsewhere_slip, _ = slip_on((FloorPatch((5.0, 5.0), (6.0, 6.0), 0.05),))
    assert dry_slip < 5e-5
    assert wet_slip > 10 * dry_slip and wet_slip > 2e-4
    assert wet_x < dry_x
    assert elsewhere_slip == dry_slip


def test_backlash_lets_the_motor_turn_while_the_wheel_waits():
    band = CONFIG.backlash.wheel_rad
    plant = PymunkPlant(ROBOT, CONFIG)
    # from rest, in the middle of the band: the motor crosses half of it before the wheel moves
    while plant.gear_gap_rad()[0] < 0.5 * band:
        plant.step(0.001, 4.0, 4.0)
        if plant.gear_gap_rad()[0] < 0.5 * band:
            assert plant.wheel_angles_rad()[0] == 0.0
            assert plant.motor_angles_rad()[0] > 0.0
    run(plant, 0.3, 4.0, 4.0)
    assert plant.gear_gap_rad() == pytest.approx((0.5 * band, 0.5 * band), abs=1e-12)

    # reversal: the motor (and its encoder) runs backwards while the wheel still rolls forwards
    motor0 = plant.motor_angles_rad()[0] / N
    wheel0 = plant.wheel_angles_rad()[0]
    steps = 0
    while plant.gear_gap_rad()[0] > -0.5 * band + 1e-12:
        plant.step(0.001, -4.0, -4.0)
        steps += 1
        assert steps < 200
    motor_moved = plant.motor_angles_rad()[0] / N - motor0
    wheel_moved = plant.wheel_angles_rad()[0] - wheel0
    assert motor_moved < -0.3 * band
    assert wheel_moved > 0.3 * band
    assert motor_moved - wheel_moved == pytest.approx(-band, abs=1e-9)
    assert steps > 10  # the band takes time to cross

    rigid = PymunkPlant(ROBOT, replace(CONFIG, backlash=replace(CONFIG.backlash, enabled=False)))
    run(rigid, 0.2, 4.0, 4.0)
    run(rigid, 0.05, -4.0, -4.0)
    assert rigid.motor_angles_rad()[0] / N == pytest.approx(rigid.wheel_angles_rad()[0], abs=1e-12)


def test_voltage_below_the_dead_zone_gives_no_motion():
    below = 0.9 * CONFIG.dead_zone.voltage_V
    plant = PymunkPlant(ROBOT, CONFIG, (0.1, 0.2, 0.3))
    run(plant, 0.5, below, -below)
    assert plant.pose() == pytest.approx((0.1, 0.2, 0.3), abs=1e-12)
    assert plant.motor_angles_rad() == (0.0, 0.0)
    # the same voltage moves the robot once the dead zone is switched off
    live = PymunkPlant(ROBOT, replace(CONFIG, dead_zone=replace(CONFIG.dead_zone, enabled=False)))
    run(live, 0.5, below, below)
    assert live.motor_angles_rad()[0] > 1.0


def test_saturation_caps_the_motor_voltage():
    capped = [PymunkPlant(ROBOT, CONFIG.only("saturation")) for _ in range(2)]
    run(capped[0], 0.05, 24.0, 24.0)
    run(capped[1], 0.05, CONFIG.saturation.limit_V, CONFIG.saturation.limit_V)
    assert capped[0].pose() == capped[1].pose()
    free = PymunkPlant(ROBOT, replace(CONFIG, ideal=True))
    run(free, 0.05, 24.0, 24.0)
    assert free.pose()[0] > capped[0].pose()[0]


def test_payload_reduces_the_acceleration_for_the_same_voltage():
    # without non-idealities, from rest, the acceleration is inversely proportional to the mass
    light = PymunkPlant(ROBOT, replace(CONFIG, ideal=True))
    heavy = PymunkPlant(ROBOT, replace(CONFIG, ideal=True), payload=[PayloadEvent(0.0, 1.5)])
    assert heavy.mass_kg == ROBOT.mass_kg + 1.5
    light.step(5e-5, 12.0, 12.0)
    heavy.step(5e-5, 12.0, 12.0)
    assert heavy.velocity()[0] / light.velocity()[0] == pytest.approx(9.0 / 10.5, rel=0.01)
    # With them all on, below the slip limit (6 V), the heavier robot still gains speed more
    # slowly, though less so: the rotor inertia reflected through N² outweighs the chassis.
    # (At 12 V the wheels slip at first, and the payload at the axle, by loading the wheels
    # more than the caster, gives the heavier robot more traction.)
    light = PymunkPlant(ROBOT, CONFIG)
    heavy = PymunkPlant(ROBOT, CONFIG, payload=[PayloadEvent(0.0, 1.5)])
    run(light, 0.05, 6.0, 6.0)
    run(heavy, 0.05, 6.0, 6.0)
    assert heavy.velocity()[0] < light.velocity()[0] - 5e-5


def test_payload_event_inside_a_step_takes_effect_at_its_own_time():
    plant = PymunkPlant(ROBOT, CONFIG, payload=[PayloadEvent(0.0105, 1.5)])
    plant.step(0.010, 12.0, 12.0)
    assert plant.mass_kg == ROBOT.mass_kg
    plant.step(0.001, 12.0, 12.0)
    assert plant.mass_kg == ROBOT.mass_kg + 1.5
    assert plant.t_s == 0.011


def test_caster_lines_up_behind_its_pivot_with_a_lag_of_about_trail_over_speed():
    cfg = replace(CONFIG.only("mass", "caster"), caster=replace(CONFIG.caster, initial_angle_rad=1.0))
    plant = PymunkPlant(ROBOT, cfg)
    u = 0.05 * N * ROBOT.kb_V_s_per_rad / R_WHEEL  # 0.05 m/s
    tau = CONFIG.caster.trail_m / 0.05
    run(plant, tau, u, u)
    assert 0.2 < plant.caster_angle_rad < 0.6  # about e⁻¹ of the way
    run(plant, 5 * tau, u, u)
    assert abs(plant.caster_angle_rad) < 0.02
    # and while it swung round it pushed the robot off its heading, a little
    assert 1e-4 < abs(plant.pose()[2]) < 0.05


def test_wall_stops_the_robot_while_its_wheels_spin():
    wall = WallsSection(True, 0.02, (((0.3, -1.0), (0.3, 1.0)),))
    plant = PymunkPlant(ROBOT, replace(CONFIG, walls=wall))
    run(plant, 2.0, 24.0, 24.0)  # free running it would be 9 cm further on
    x, y, th = plant.pose()
    front = x + CONFIG.chassis.front_m
    assert front == pytest.approx(0.3 - 0.01, abs=2e-3)
    assert abs(plant.velocity()[0]) < 1e-3
    assert min(plant.slip_m_s()) > 0.05
    free = PymunkPlant(ROBOT, CONFIG)
    run(free, 2.0, 24.0, 24.0)
    assert free.pose()[0] > x + 0.05


# --- agreement, determinism, time ------------------------------------------------------------------


def test_without_non_idealities_it_agrees_with_the_analytic_plant_on_the_paper_circle():
    # the figure in sim_mcu/README.md: `python -m experiments.compare_plants`
    scenario = load_scenario("circle")
    voltages = circle_voltages(ROBOT, 90.0, seed=scenario.seed)  # past the +1.5 kg at 60 s
    rms_position, rms_heading, _ = compare_with_analytic(ROBOT, scenario, voltages, config=CONFIG)
    assert rms_position < 1.0e-4  # measured 8.1e-5 m
    assert rms_heading < 5.0e-5  # measured 2.9e-5 rad


def test_same_inputs_give_identical_floats():
    rng = random.Random(7)
    voltages = [(rng.uniform(-20, 20), rng.uniform(-20, 20)) for _ in range(40)]
    scenario = replace(load_scenario("circle"), payload=(PayloadEvent(0.3, 1.5),))
    states = []
    for _ in range(2):
        plant = make_plant("pymunk", ROBOT, scenario)
        trace = []
        for u_r, u_l in voltages:
            plant.step(0.016, u_r, u_l)
            trace.append(
                (*plant.pose(), *plant.velocity(), *plant.motor_angles_rad(), plant.caster_angle_rad)
            )
        states.append(trace)
    assert states[0] == states[1]


def test_plant_time_is_the_sum_of_the_steps():
    plant = PymunkPlant(ROBOT, CONFIG)
    rng = random.Random(3)
    total = 0.0
    for _ in range(300):
        dt = rng.uniform(1e-5, 3e-3)
        plant.step(dt, 5.0, 4.0)
        total += dt
    assert plant.t_s == total


def test_make_plant_starts_the_pymunk_plant_as_the_scenario_says():
    scenario = replace(load_scenario("circle"), disturbance=Disturbance())
    plant = make_plant("pymunk", ROBOT, scenario)
    assert isinstance(plant, Plant)
    assert plant.pose() == pytest.approx(scenario.robot_initial_pose.as_tuple(), abs=1e-12)
    assert plant.velocity() == (0.0, 0.0)
    assert plant.floor_mu == scenario.floor.mu
    plant.step(0.5, 0.0, 0.0)
    assert plant.t_s == 0.5
    assert plant.velocity() == (0.0, 0.0)  # nothing pushes it


def test_step_rejects_voltages_beyond_the_supply_and_negative_time():
    plant = PymunkPlant(ROBOT, CONFIG)
    with pytest.raises(ValueError, match="within ±24.0 V"):
        plant.step(0.001, 24.5, 0.0)
    with pytest.raises(ValueError, match="within"):
        plant.step(0.001, 0.0, math.nan)
    with pytest.raises(ValueError, match="dt_s"):
        plant.step(-0.001, 0.0, 0.0)


# --- config/pymunk.toml ----------------------------------------------------------------------------


def test_config_file_loads_with_every_non_ideality_on_and_ideal_turns_them_all_off():
    assert CONFIG.source == "config/pymunk.toml"
    assert CONFIG.ideal is False
    assert all(CONFIG.is_on(name) for name in NON_IDEALITIES)
    ideal = replace(CONFIG, ideal=True)
    assert not any(ideal.is_on(name) for name in NON_IDEALITIES)
    params = PymunkPlant(ROBOT, ideal).params
    assert (params.rotor_at_wheel_kgm2, params.wheel_kgm2, params.backlash_rad) == (0.0, 0.0, 0.0)
    assert (params.coulomb_Nm, params.dead_V, params.limit_V) == (0.0, 0.0, ROBOT.supply_V)
    assert (params.tyre_slips, params.caster, params.com_x_m) == (False, False, ROBOT.com_offset_m)


def config_error(tmp_path: Path, old: str, new: str) -> str:
    assert old in CONFIG_TEXT, old
    path = tmp_path / "pymunk.toml"
    path.write_text(CONFIG_TEXT.replace(old, new, 1), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_pymunk_config(path)
    assert str(info.value).startswith(f"{path}: ")
    return str(info.value)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("wheel_rad = 0.02", "wheel_rad = -1", "backlash.wheel_rad must be a non-negative number, got -1"),
        ("rotor_kgm2 = 1.0e-6", 'rotor_kgm2 = "big"', "inertia.rotor_kgm2 must be a non-negative number"),
        ("max_substep_s = 0.0005", "max_substep_s = 0.002", "max_substep_s must be at most 0.001 s"),
        ("ideal = false", "ideal = 1", "ideal must be true or false, got 1"),
        ("default_mu = 0.8", "default_mu = 0,8", "TOML syntax error"),
        ("voltage_V = 0.8", "voltage_V = 30.0", "dead_zone.voltage_V must be below saturation.limit_V"),
        ("com_ahead_of_axle_m = 0.04", "com_ahead_of_axle_m = -0.05", "mass.com_ahead_of_axle_m must lie"),
        (
            "trail_m = 0.03",
            "trail_mm = 0.03",
            "caster.trail_m is missing (there is an unknown key caster.trail_mm",
        ),
        ("mu = 0.15", "mu = 0.15\nmuu = 1", "unknown key floor.patch[0].muu; did you mean 'mu'?"),
        (
            "max_m = [0.3, 1.3]",
            "max_m = [-0.5, 1.3]",
            "floor.patch[0].max_m must be above and right of min_m",
        ),
        ("to_m = [5.5, -2.0]", "to_m = [-2.0, -2.0]", "walls.segment[0].to_m must differ from from_m"),
    ],
)
def test_config_errors_name_the_file_and_the_field(tmp_path, old, new, message):
    assert message in config_error(tmp_path, old, new)


def test_a_missing_config_file_is_named():
    with pytest.raises(ConfigError, match="nowhere.toml: file not found"):
        load_pymunk_config(Path("nowhere.toml"))


def test_a_config_built_in_code_defaults_to_the_values_of_the_shipped_file():
    assert replace(CONFIG, source="") == PymunkConfig(
        floor=FloorSection(0.8, CONFIG.floor.patches),
        walls=replace(WallsSection(), segments=CONFIG.walls.segments),
    )


def test_push_turns_and_shoves_the_robot_only_while_it_acts():
    plant = PymunkPlant(ROBOT, CONFIG, pushes=[Push(0.05, 0.3, force_N=40.0, torque_Nm=3.0)])
    run(plant, 0.05, 0.0, 0.0)
    assert plant.pose()[2] == pytest.approx(0.0, abs=1e-9)  # nothing before the push
    run(plant, 0.3, 0.0, 0.0)
    x, _, th = plant.pose()
    assert x > 1e-4 and th > 1e-3
    run(plant, 1.0, 0.0, 0.0)
    assert abs(plant.velocity()[1]) < 1e-3  # it comes to rest after the push


def test_a_load_on_both_wheels_slows_the_robot():
    loads = [Load(0.0, right_Nm=0.5, left_Nm=0.5)]
    loaded, free = PymunkPlant(ROBOT, CONFIG, loads=loads), PymunkPlant(ROBOT, CONFIG)
    run(loaded, 1.0, 6.0, 6.0)
    run(free, 1.0, 6.0, 6.0)
    assert 0.0 < loaded.velocity()[0] < free.velocity()[0]
    # ideal: each wheel settles where its drive balances the load, torque_gain·u = damping·ω + τ
    ideal = PymunkPlant(ROBOT, replace(CONFIG, ideal=True), loads=loads)
    run(ideal, 0.5, 6.0, 6.0)
    assert ideal.velocity()[0] == pytest.approx(per_wheel_speed(6.0, coulomb=0.5), rel=2e-3)


@pytest.mark.parametrize("right_Nm, left_Nm, turn", [(0.5, 0.0, -1.0), (0.0, 0.5, 1.0)])
def test_a_load_on_one_wheel_turns_the_robot_towards_that_wheel(right_Nm, left_Nm, turn):
    plant = PymunkPlant(ROBOT, CONFIG, loads=[Load(0.0, right_Nm=right_Nm, left_Nm=left_Nm)])
    run(plant, 1.0, 6.0, 6.0)
    assert plant.velocity()[1] * turn > 0.0 and plant.pose()[2] * turn > 0.01


@pytest.mark.parametrize("sections", [("backlash",), ("backlash", "inertia", "friction")])
def test_a_load_at_the_wheel_backdrives_the_motor_through_the_closed_gear(sections):
    # the load turns the wheel back across the band until the teeth take it on the side that
    # drives forward; massless wheels (backlash alone) hold it with their tyres until then
    band = CONFIG.backlash.wheel_rad
    plant = PymunkPlant(
        ROBOT, CONFIG.only(*sections), loads=[Load(0.02, right_Nm=1.0, left_Nm=1.0, until_s=0.4)]
    )
    run(plant, 0.019, 0.0, 0.0)
    assert plant.velocity() == (0.0, 0.0)  # nothing before it
    run(plant, 0.3, 0.0, 0.0)
    assert plant.gear_gap_rad() == pytest.approx((0.5 * band, 0.5 * band), abs=1e-12)
    assert plant.velocity()[0] < 0.0 and plant.motor_angles_rad()[0] < 0.0
    run(plant, 0.5, 0.0, 0.0)
    assert abs(plant.velocity()[0]) < 1e-4  # the load has ended


def steady_speed(cfg, u: float, seconds: float = 1.5) -> float:
    """Forward speed after seconds at u on both motors, m/s."""
    plant = PymunkPlant(ROBOT, cfg)
    run(plant, seconds, u, u)
    return plant.velocity()[0]


def per_wheel_speed(u_eff: float, coulomb: float = 0.0, viscous: float = 0.0) -> float:
    """Steady speed of a straight run from the drive balance at each wheel, m/s:
    N·KT/Ra·u = (N²·KT·Kb/Ra + viscous)·ω + coulomb."""
    omega = (ROBOT.torque_gain * u_eff - coulomb) / (ROBOT.damping + viscous)
    return omega * ROBOT.wheel_radius_m


def test_dead_zone_takes_its_voltage_off_the_motor():
    dead = CONFIG.dead_zone.voltage_V
    assert steady_speed(CONFIG.only("dead_zone"), 6.0) == pytest.approx(per_wheel_speed(6.0 - dead), rel=2e-3)


def test_saturation_acts_before_the_dead_zone():
    cfg = CONFIG.only("saturation", "dead_zone")
    want = per_wheel_speed(CONFIG.saturation.limit_V - CONFIG.dead_zone.voltage_V)
    assert steady_speed(cfg, 24.0) == pytest.approx(want, rel=2e-3)


def test_drive_friction_slows_the_steady_speed_by_its_coulomb_and_viscous_parts():
    f = CONFIG.friction
    want = per_wheel_speed(6.0, f.coulomb_Nm, f.viscous_Nms_per_rad)
    assert steady_speed(CONFIG.only("friction"), 6.0) == pytest.approx(want, rel=2e-3)
    assert want < per_wheel_speed(6.0, f.coulomb_Nm) < per_wheel_speed(6.0)


def test_coulomb_friction_holds_the_robot_just_above_the_dead_zone():
    dead = CONFIG.dead_zone.voltage_V
    breakaway = dead + CONFIG.friction.coulomb_Nm / ROBOT.torque_gain  # 0.8 + 0.37 V
    held = PymunkPlant(ROBOT, CONFIG.only("dead_zone", "friction"))
    run(held, 0.5, breakaway - 0.05, breakaway - 0.05)
    assert held.velocity()[0] == 0.0 and held.wheel_angles_rad() == (0.0, 0.0)
    assert steady_speed(CONFIG.only("dead_zone", "friction"), breakaway + 0.05, 0.5) > 0.0
    assert steady_speed(CONFIG.only("dead_zone"), dead + 0.05, 0.5) > 0.0


def test_caster_rolling_resistance_costs_speed_in_proportion_to_its_load():
    with_caster = steady_speed(CONFIG.only("mass", "caster"), 6.0)
    without = steady_speed(CONFIG.only("mass"), 6.0)
    contact = CONFIG.caster.pivot_ahead_of_axle_m - CONFIG.caster.trail_m
    load = ROBOT.mass_kg * 9.81 * CONFIG.mass.com_ahead_of_axle_m / contact
    drag = CONFIG.caster.rolling_resistance * load  # N, shared by the two wheels
    expected_loss = drag * ROBOT.wheel_radius_m**2 / (2.0 * ROBOT.damping)
    assert without - with_caster == pytest.approx(expected_loss, rel=0.05)


def test_the_caster_without_the_mass_offset_is_refused():
    with pytest.raises(ValueError, match=r"caster needs \[mass\]"):
        PymunkPlant(ROBOT, CONFIG.only("caster"))


def test_a_tyre_too_stiff_for_the_substep_with_backlash_is_refused():
    stiff = replace(CONFIG, tyre=replace(CONFIG.tyre, longitudinal_N_s_per_m=5e4))
    with pytest.raises(ValueError, match="chatter"):
        PymunkPlant(ROBOT, stiff)


def test_an_initial_pose_inside_a_wall_is_refused():
    with pytest.raises(ValueError, match="into a wall"):
        PymunkPlant(ROBOT, CONFIG, (-2.0, 0.0, 0.0))  # on the room's west wall


def drive_towards(obstacles: tuple[Box, ...], seconds: float = 8.0) -> float:
    """x of a robot driven straight along +x at 12 V from the origin for seconds."""
    plant = PymunkPlant(ROBOT, CONFIG, obstacles=obstacles)
    run(plant, seconds, 12.0, 12.0)
    return plant.pose()[0]


def test_a_scenario_obstacle_stops_the_robot_only_while_it_is_there():
    box = Box((0.5, 0.0), (0.1, 1.0))
    front_face = 0.5 - 0.05 - CONFIG.chassis.front_m
    assert drive_towards((box,)) < front_face + 1e-3  # blocked
    assert drive_towards((replace(box, until_s=1.0),)) > 0.4  # gone before the robot got there
    assert drive_towards((replace(box, from_s=30.0),)) > 0.4  # not there yet
    assert drive_towards((replace(box, from_s=3.0),)) < front_face + 1e-3  # appears ahead in time


def test_a_floor_patch_acts_only_within_its_time_window():
    def slip_of_a_speed_step_at_0_3_s(patches: tuple[FloorPatch, ...]) -> float:
        plant = PymunkPlant(ROBOT, CONFIG.only("tyre"), floor_mu=0.8, patches=patches)
        run(plant, 0.3, 6.0, 6.0)
        before = rim_slip_m(plant)
        run(plant, 0.2, 24.0, 24.0)
        return rim_slip_m(plant) - before

    wet = FloorPatch((-1.0, -1.0), (1.0, 1.0), 0.05)
    dry = slip_of_a_speed_step_at_0_3_s(())
    always_wet = slip_of_a_speed_step_at_0_3_s((wet,))
    assert always_wet > 10 * dry
    assert slip_of_a_speed_step_at_0_3_s((replace(wet, from_s=5.0),)) == dry  # not there yet
    assert slip_of_a_speed_step_at_0_3_s((replace(wet, until_s=0.25),)) == pytest.approx(dry, rel=1e-6)
    assert slip_of_a_speed_step_at_0_3_s((replace(wet, from_s=0.25),)) == pytest.approx(always_wet, rel=0.02)


def test_the_hazards_scenario_wets_the_path_and_blocks_it_for_a_while():
    sc = load_scenario("circle_hazards")
    plant = PymunkPlant.from_scenario(ROBOT, sc)
    assert [p.mu for p in plant._patches if p.from_s == 20.0] == [0.1]
    assert [(b, s in plant.handles.space.shapes) for b, s in plant.handles.timed] == [
        (sc.obstacles[0], False)
    ]
    plant.step(50.5, 0.0, 0.0)
    assert all(s in plant.handles.space.shapes for _, s in plant.handles.timed)
    plant.step(40.0, 0.0, 0.0)
    assert not any(s in plant.handles.space.shapes for _, s in plant.handles.timed)
