"""Behaviour of the analytic plant (sim_mcu/plants/analytic.py): the paper's (9) and (23)."""

from __future__ import annotations

import math
import random
import warnings
from dataclasses import replace

import pytest

from model.robot import load_robot, load_voltage_V
from model.scenario import Disturbance, Load, PayloadEvent, Push, load_scenario
from sim_mcu.plants.analytic import AnalyticPlant
from sim_mcu.plants.interface import Plant
from sim_mcu.plants.registry import make_plant

ROBOT = load_robot()
N, KB, R_WHEEL, R_HALF = ROBOT.gear_ratio, ROBOT.kb_V_s_per_rad, ROBOT.wheel_radius_m, ROBOT.half_axle_m


def run(plant: AnalyticPlant, seconds: float, u_r: float, u_l: float, dt: float = 0.001) -> None:
    for _ in range(round(seconds / dt)):
        plant.step(dt, u_r, u_l)


def random_voltages(seconds: float, hold_s: float = 0.016, seed: int = 1) -> list[tuple[float, float]]:
    rng = random.Random(seed)
    return [(rng.uniform(-12, 12), rng.uniform(-12, 12)) for _ in range(round(seconds / hold_s))]


def test_equal_voltages_drive_a_straight_line_along_the_heading():
    plant = AnalyticPlant(ROBOT, (0.5, -0.2, 0.7))
    run(plant, 1.0, 6.0, 6.0)
    x, y, th = plant.pose()
    assert th == 0.7
    assert plant.velocity()[1] == 0.0
    assert math.hypot(x - 0.5, y + 0.2) > 0.03
    assert math.atan2(y + 0.2, x - 0.5) == pytest.approx(0.7, abs=1e-12)


@pytest.mark.parametrize("u", [24.0, 6.0, -12.0])
def test_equal_voltages_settle_at_r_u_over_N_Kb(u):
    # (23) with u_r = u_l = u, τ̄d = 0: 0 = (N KT/Ra)(2u/r) − (N² KT Kb/Ra)(2v/r²)  =>  v = r u/(N Kb)
    plant = AnalyticPlant(ROBOT)
    run(plant, 0.1, u, u)
    assert plant.velocity()[0] == pytest.approx(R_WHEEL * u / (N * KB), rel=0.005)


def test_step_response_follows_the_first_order_exponential():
    tau = ROBOT.translational_time_constant_s
    v_ss = R_WHEEL * 12.0 / (N * KB)
    plant = AnalyticPlant(ROBOT)
    for k in range(1, 11):
        plant.step(0.001, 12.0, 12.0)
        # RK4 at h/τ = 0.36 is within 5e-5·v_ss of the exponential in the first substep, less after
        assert plant.velocity()[0] == pytest.approx(
            v_ss * (1.0 - math.exp(-k * 0.001 / tau)), abs=1e-4 * v_ss
        )


def test_opposite_voltages_spin_in_place_counter_clockwise_when_the_right_wheel_goes_forward():
    plant = AnalyticPlant(ROBOT, (1.0, 2.0, 0.3))
    run(plant, 1.0, 6.0, -6.0)
    x, y, th = plant.pose()
    assert (x, y) == (1.0, 2.0)
    assert th > 0.3 + 0.1
    # steady ω from (23): (N KT/Ra)(R/r)(2u) = (N² KT Kb/Ra)(2R²/r²) ω  =>  ω = r u/(N Kb R)
    assert plant.velocity()[1] == pytest.approx(R_WHEEL * 6.0 / (N * KB * R_HALF), rel=0.005)
    right, left = plant.motor_angles_rad()
    assert right > 0.0 > left
    assert right == pytest.approx(-left, rel=1e-12)


def test_left_wheel_forward_turns_clockwise():
    plant = AnalyticPlant(ROBOT, (0.0, 0.0, 0.0))
    run(plant, 0.5, -6.0, 6.0)
    assert plant.pose()[2] < -0.05


def test_motor_angles_are_N_times_wheel_angles_and_rise_while_moving_forward():
    plant = AnalyticPlant(ROBOT, (0.0, 0.0, 0.0))
    previous = plant.motor_angles_rad()
    assert previous == (0.0, 0.0)
    for _ in range(200):
        plant.step(0.001, 8.0, 5.0)
        now = plant.motor_angles_rad()
        assert now[0] > previous[0] and now[1] > previous[1]
        previous = now
    wheel = plant.wheel_angles_rad()
    assert now == pytest.approx((N * wheel[0], N * wheel[1]), rel=1e-15)


def test_wheel_angles_match_the_distance_travelled_in_a_straight_line():
    plant = AnalyticPlant(ROBOT, (0.0, 0.0, 1.0))
    run(plant, 2.0, 10.0, 10.0)
    x, y, _ = plant.pose()
    right, left = plant.wheel_angles_rad()
    assert R_WHEEL * right == pytest.approx(math.hypot(x, y), rel=1e-12)
    assert right == left


def test_payload_event_reduces_the_acceleration_for_the_same_voltage():
    light = AnalyticPlant(ROBOT)
    heavy = AnalyticPlant(ROBOT, payload=[PayloadEvent(0.0, 1.5)])
    assert heavy.mass_kg == ROBOT.mass_kg + 1.5
    light.step(1e-5, 12.0, 12.0)
    heavy.step(1e-5, 12.0, 12.0)
    assert heavy.velocity()[0] < light.velocity()[0]
    # from rest the initial acceleration is inversely proportional to the mass
    ratio = heavy.velocity()[0] / light.velocity()[0]
    assert ratio == pytest.approx(ROBOT.mass_kg / (ROBOT.mass_kg + 1.5), rel=1e-2)


def test_payload_event_inside_a_step_takes_effect_at_its_own_time():
    def after(event_t_s: float, substep: float = 1e-3) -> AnalyticPlant:
        plant = AnalyticPlant(ROBOT, payload=[PayloadEvent(event_t_s, 1.5)], max_substep_s=substep)
        plant.step(0.010, 12.0, 12.0)
        masses = [plant.mass_kg]
        plant.step(0.016, 3.0, 3.0)  # an event at 0.0105 s falls inside this step
        masses.append(plant.mass_kg)
        plant.step(0.004, 3.0, 3.0)
        if event_t_s == 0.0105:
            assert masses == [ROBOT.mass_kg, ROBOT.mass_kg + 1.5]
        return plant

    exact = after(0.0105, substep=1e-5).velocity()[0]
    assert after(0.0105).velocity()[0] == pytest.approx(exact, rel=2e-5)
    # applying it at the start or the end of the step instead would be visibly wrong
    for wrong_t_s in (0.010, 0.026):
        assert abs(after(wrong_t_s).velocity()[0] - exact) > 1e-4 * exact


def test_disturbance_off_and_on_give_different_motion():
    quiet = AnalyticPlant(ROBOT)
    disturbed = AnalyticPlant(ROBOT, disturbance=Disturbance(0.1, 2.0))
    for plant in (quiet, disturbed):
        run(plant, 1.0, 6.0, 4.0)
    assert quiet.pose() != disturbed.pose()
    assert quiet.velocity() != disturbed.velocity()


def test_disturbance_response_matches_the_closed_form_solution():
    # At zero voltage, m v' = −damp_v v − A sin(w t) with v(0) = 0, a linear ODE with the solution
    # v(t) = −b [k sin(wt) − w cos(wt) + w e^(−kt)] / (k² + w²),  k = damp_v/m, b = A/m.
    amp, w = 5.0, 40.0
    plant = AnalyticPlant(ROBOT, disturbance=Disturbance(amp, w))
    k = 1.0 / ROBOT.translational_time_constant_s
    b = amp / ROBOT.mass_kg
    peak = b / math.hypot(k, w)
    for step in range(1, 201):
        plant.step(0.001, 0.0, 0.0)
        t = step * 0.001
        exact = -b * (k * math.sin(w * t) - w * math.cos(w * t) + w * math.exp(-k * t)) / (k**2 + w**2)
        assert plant.velocity()[0] == pytest.approx(exact, abs=1e-4 * peak)


def _final_state(voltages: list[tuple[float, float]], substep: float) -> tuple[float, ...]:
    plant = AnalyticPlant(
        ROBOT, (0.0, 0.0, 0.0), Disturbance(0.1, 2.0), [PayloadEvent(0.5003, 1.5)], max_substep_s=substep
    )
    for u_r, u_l in voltages:
        plant.step(0.016, u_r, u_l)
    return (*plant.pose(), *plant.velocity(), *plant.motor_angles_rad())


def test_halving_the_substep_changes_the_result_by_less_than_a_bound_at_fourth_order():
    voltages = random_voltages(1.0)
    s2, s1, s05 = (_final_state(voltages, h) for h in (2e-3, 1e-3, 5e-4))
    change_1 = max(abs(a - b) for a, b in zip(s1, s05, strict=True))
    change_2 = max(abs(a - b) for a, b in zip(s2, s1, strict=True))
    # the largest component is a motor angle; one encoder pulse is 2π/600 = 0.0105 rad
    assert change_1 < 1e-5
    assert change_2 / change_1 > 10.0  # RK4: about 2⁴ = 16


def test_same_inputs_give_identical_floats():
    voltages = random_voltages(0.5, seed=7)
    states = []
    for _ in range(2):
        plant = make_plant("analytic", ROBOT, load_scenario("circle"))
        for u_r, u_l in voltages:
            plant.step(0.016, u_r, u_l)
        states.append(plant.state())
    assert states[0] == states[1]


def test_pose_is_the_centre_of_mass_which_circles_the_axle_midpoint_when_spinning():
    robot = replace(ROBOT, com_offset_m=0.1)
    plant = AnalyticPlant(robot, (0.1, 0.0, 0.0))  # so the axle midpoint P is at the origin
    run(plant, 2.0, 6.0, -6.0)
    x, y, th = plant.pose()
    assert th > 0.3
    assert (x, y) == pytest.approx((0.1 * math.cos(th), 0.1 * math.sin(th)), abs=1e-9)


def test_make_plant_starts_the_analytic_plant_as_the_scenario_says():
    scenario = load_scenario("circle")
    plant = make_plant("analytic", ROBOT, scenario)
    assert isinstance(plant, Plant)
    assert plant.pose() == scenario.robot_initial_pose.as_tuple()
    assert plant.t_s == 0.0
    assert plant.velocity() == (0.0, 0.0)
    plant.step(0.5, 0.0, 0.0)
    assert plant.t_s == 0.5
    assert plant.velocity()[0] != 0.0  # the scenario's disturbance pushes it


def test_make_plant_rejects_an_unknown_kind_listing_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown plant kind 'pymunkk'; known kinds: analytic"):
        make_plant("pymunkk", ROBOT, load_scenario("circle"))


def test_step_rejects_voltages_beyond_the_supply_and_negative_time():
    plant = AnalyticPlant(ROBOT)
    with pytest.raises(ValueError, match="within ±24.0 V"):
        plant.step(0.001, 24.5, 0.0)
    with pytest.raises(ValueError, match="within"):
        plant.step(0.001, 0.0, math.nan)
    with pytest.raises(ValueError, match="dt_s"):
        plant.step(-0.001, 0.0, 0.0)


def test_default_substep_is_1_ms_for_the_paper_robot_and_shrinks_for_a_lighter_one():
    assert AnalyticPlant(ROBOT).max_substep_s == 1e-3
    light = replace(ROBOT, mass_kg=2.0)
    assert AnalyticPlant(light).max_substep_s < 0.4 * light.translational_time_constant_s


def test_a_substep_too_long_for_rk4_stability_is_refused():
    with pytest.raises(ValueError, match="too long for RK4"):
        AnalyticPlant(ROBOT, max_substep_s=0.01)


def test_a_payload_event_that_makes_the_mass_non_positive_is_refused():
    with pytest.raises(ValueError, match="must stay positive"):
        AnalyticPlant(ROBOT, payload=[PayloadEvent(1.0, -9.0)])


def test_push_moves_the_robot_and_acts_exactly_over_its_span():
    pushes = [Push(0.0105, 0.2, force_N=50.0, torque_Nm=2.0)]
    coarse = AnalyticPlant(ROBOT, pushes=pushes)
    fine = AnalyticPlant(ROBOT, pushes=pushes)
    for _ in range(400):
        coarse.step(0.001, 0.0, 0.0)
    for _ in range(1000):
        fine.step(0.0004, 0.0, 0.0)
    x, _, th = coarse.pose()
    assert x > 1e-3 and th > 1e-3  # forward and counter-clockwise
    assert coarse.pose() == pytest.approx(fine.pose(), abs=1e-9)
    # a force on a robot whose motors are shorted settles at F / (2 N² KT Kb / (Ra r²))
    during = AnalyticPlant(ROBOT, pushes=[Push(0.0, 1.0, force_N=50.0)])
    for _ in range(300):
        during.step(0.001, 0.0, 0.0)
    assert during.velocity()[0] == pytest.approx(
        50.0 * ROBOT.wheel_radius_m**2 / (2 * ROBOT.damping), rel=1e-3
    )


def test_a_load_on_both_wheels_settles_at_the_speed_of_its_volts_less():
    # (23): a wheel torque τ enters as torque_gain·u does, so it is τ/torque_gain volts off u
    u, tau = 6.0, 1.0
    loaded = AnalyticPlant(ROBOT, loads=[Load(0.0, right_Nm=tau, left_Nm=tau)])
    run(loaded, 0.1, u, u)
    u_net = u - tau * ROBOT.ra_ohm / (N * ROBOT.kt_Nm_per_A)
    assert loaded.velocity() == pytest.approx((R_WHEEL * u_net / (N * KB), 0.0), rel=0.005)
    lighter = AnalyticPlant(ROBOT)
    run(lighter, 0.1, u - load_voltage_V(ROBOT, tau), u - load_voltage_V(ROBOT, tau))
    assert loaded.state() == lighter.state()


@pytest.mark.parametrize("right_Nm, left_Nm, turn", [(1.0, 0.0, -1.0), (0.0, 1.0, 1.0)])
def test_a_load_on_one_wheel_turns_the_robot_towards_that_wheel(right_Nm, left_Nm, turn):
    u = 6.0
    plant = AnalyticPlant(ROBOT, loads=[Load(0.0, right_Nm=right_Nm, left_Nm=left_Nm)])
    run(plant, 0.6, u, u)  # 9 time constants of ω
    drop_r, drop_l = load_voltage_V(ROBOT, right_Nm), load_voltage_V(ROBOT, left_Nm)
    v_ss = R_WHEEL * (2.0 * u - drop_r - drop_l) / (2.0 * N * KB)
    w_ss = R_WHEEL * (drop_l - drop_r) / (2.0 * R_HALF * N * KB)
    assert plant.velocity() == pytest.approx((v_ss, w_ss), rel=1e-3)
    assert math.copysign(1.0, w_ss) == turn and plant.pose()[2] * turn > 0.0


def test_a_load_acts_exactly_from_its_start_until_its_end():
    # at 0 V the motors are shorted: a load on both wheels rolls the robot back, as a slope would
    loads = [Load(0.0105, right_Nm=1.0, left_Nm=1.0, until_s=0.2105)]
    coarse, fine, free = (
        AnalyticPlant(ROBOT, loads=loads),
        AnalyticPlant(ROBOT, loads=loads),
        AnalyticPlant(ROBOT),
    )
    coarse.step(0.010, 0.0, 0.0)
    free.step(0.010, 0.0, 0.0)
    assert coarse.state() == free.state()  # nothing before it
    run(coarse, 0.2, 0.0, 0.0)
    run(fine, 0.21, 0.0, 0.0, dt=0.0003)
    assert coarse.velocity()[0] == pytest.approx(-R_WHEEL * load_voltage_V(ROBOT, 1.0) / (N * KB), rel=1e-3)
    assert coarse.pose() == pytest.approx(fine.pose(), abs=1e-9)
    run(coarse, 0.4, 0.0, 0.0)
    x, y, th = coarse.pose()
    assert x < -1e-3 and y == 0.0 and th == 0.0
    assert abs(coarse.velocity()[0]) < 1e-12  # and nothing after it


def test_the_plant_warns_about_the_scenario_parts_it_does_not_model():
    with pytest.warns(
        UserWarning, match="ignores the floor patches and obstacles of scenario 'circle_hazards'"
    ):
        AnalyticPlant.from_scenario(ROBOT, load_scenario("circle_hazards"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the paper's circle has nothing it ignores
        AnalyticPlant.from_scenario(ROBOT, load_scenario("circle"))
