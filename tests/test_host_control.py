"""The host's control pieces against hand-computed values: trajectories, odometry, the
kinematic controller (25)-(26) and its rate (Remark 3), the actuator model and the paper's
adaptive controller (31), (35), (41)."""

from __future__ import annotations

import math

import pytest

from host.control.actuator import back_emf_torque, duty_voltage, to_duty, voltages_for
from host.control.interface import Measurement
from host.control.kinematic import KinematicGains, kinematic_control, kinematic_rate, tracking_error
from host.control.neuron import NeuronController, NeuronGains
from host.control.odometry import advance, displacement, wheel_increment_rad
from host.session import ControlSession
from model.robot import load_robot
from model.scenario import load_scenario
from model.trajectory import RefPoint, reference_at

ROBOT = load_robot()
GAINS = KinematicGains()


# --- trajectories -----------------------------------------------------------------------------


def test_paper_circle_matches_its_formula():
    ref = load_scenario("circle").reference
    for t in (0.0, 17.3, 140.0):
        p = reference_at(ref, t)
        assert p.x_m == pytest.approx(math.cos(t / 20))
        assert p.y_m == pytest.approx(math.sin(t / 20))
        assert p.theta_rad == pytest.approx(math.pi / 2 + t / 20)
        assert (p.v_m_s, p.omega_rad_s) == pytest.approx((0.05, 0.05))


def test_square_runs_its_edges_and_turns_at_corners():
    ref = load_scenario("square").reference
    assert reference_at(ref, 30.0)[:3] == pytest.approx((3.0, 1.5, math.pi / 2))
    assert reference_at(ref, 90.0)[:3] == pytest.approx((1.5, 3.0, math.pi))
    assert reference_at(ref, 150.0)[:3] == pytest.approx((0.0, 1.5, 1.5 * math.pi))
    assert reference_at(ref, 210.0)[:3] == pytest.approx((1.5, 0.0, 2 * math.pi))
    # the second lap keeps turning the same way: θr grows by 2π per lap
    assert reference_at(ref, 270.0)[:3] == pytest.approx((3.0, 1.5, 2.5 * math.pi))
    before, after = reference_at(ref, 59.999), reference_at(ref, 60.001)
    assert after.theta_rad - before.theta_rad == pytest.approx(math.pi / 2)


def test_line_and_experiment_limits():
    line = load_scenario("line").reference
    assert reference_at(line, 20.0)[:5] == pytest.approx((1.0, 0.0, 0.0, 0.05, 0.0))
    exp = load_scenario("experiment").reference
    for t in range(0, 181, 10):
        p = reference_at(exp, float(t))
        assert abs(p.v_m_s) <= 0.05 + 1e-12 and abs(p.omega_rad_s) <= 0.05 + 1e-12


def test_figure_eight_derivatives_agree_with_finite_differences():
    ref = load_scenario("figure8").reference
    h = 1e-3
    for t in (0.0, 20.0, 45.0, 67.5, 90.0, 135.0, 170.0):
        a, b, c = reference_at(ref, t - h), reference_at(ref, t), reference_at(ref, t + h)
        assert (c.theta_rad - a.theta_rad) / (2 * h) == pytest.approx(b.omega_rad_s, abs=1e-7)
        assert math.hypot(c.x_m - a.x_m, c.y_m - a.y_m) / (2 * h) == pytest.approx(b.v_m_s, rel=1e-6)
        assert (c.v_m_s - a.v_m_s) / (2 * h) == pytest.approx(b.dv_m_s2, abs=1e-8)
        assert (c.omega_rad_s - a.omega_rad_s) / (2 * h) == pytest.approx(b.domega_rad_s2, abs=1e-8)
        heading = math.atan2(c.y_m - a.y_m, c.x_m - a.x_m)
        assert math.remainder(heading - b.theta_rad, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)
    # θr is continuous over the whole loop (no 2π jumps)
    thetas = [reference_at(ref, k * 0.1).theta_rad for k in range(1801)]
    assert max(abs(b - a) for a, b in zip(thetas, thetas[1:], strict=False)) < 0.02


# --- odometry ---------------------------------------------------------------------------------


def test_one_wheel_turn_is_cpr_times_gear_counts():
    assert wheel_increment_rad(600 * 147, 600, 147.0) == pytest.approx(2 * math.pi)
    assert wheel_increment_rad(-300, 600, 147.0) == pytest.approx(-math.pi / 147)


def test_displacement_and_midpoint_heading():
    r, big_r = ROBOT.wheel_radius_m, ROBOT.half_axle_m
    assert displacement(1.0, 1.0, r, big_r) == pytest.approx((r, 0.0))
    assert displacement(1.0, -1.0, r, big_r) == pytest.approx((0.0, r / big_r))
    # Δs = 1 m while turning π/2: moves along the midpoint heading π/4
    assert advance((0.0, 0.0, 0.0), 1.0, math.pi / 2) == pytest.approx(
        (math.cos(math.pi / 4), math.sin(math.pi / 4), math.pi / 2)
    )


# --- kinematic controller ---------------------------------------------------------------------


def test_tracking_error_and_kinematic_control_at_the_papers_start():
    """q(0) = [1.1, 0, π/2], qr(0) = [1, 0, π/2]: the reference is 0.1 m to the robot's left."""
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05)
    e = tracking_error((1.1, 0.0, math.pi / 2), ref)
    assert e == pytest.approx((0.0, 0.1, 0.0), abs=1e-15)
    vc = kinematic_control(e, ref, GAINS)
    assert vc == pytest.approx((0.05, 0.05 + 10 * 0.05 * 0.1))
    # e3 enters through sin and cos: heading error π/6, reference 1 m ahead
    e = tracking_error((0.0, 0.0, 0.0), RefPoint(1.0, 0.0, math.pi / 6, 0.05, 0.0))
    assert e == pytest.approx((1.0, 0.0, math.pi / 6))
    assert kinematic_control(e, RefPoint(1.0, 0.0, math.pi / 6, 0.05, 0.0), GAINS) == pytest.approx(
        (0.05 * math.cos(math.pi / 6) + 4.0, 6 * 0.05 * 0.5)
    )


def test_kinematic_rate_is_the_derivative_when_the_robot_follows_vc():
    """Remark 3: with v = vc and ω = ωc, d/dt of (26) along the motion is kinematic_rate."""
    ref = load_scenario("figure8").reference
    pose = (0.05, -0.08, 0.9)
    t, h = 10.0, 1e-5

    def command(pose, t):
        r = reference_at(ref, t)
        e = tracking_error(pose, r)
        return e, kinematic_control(e, r, GAINS), r

    e, vc, r = command(pose, t)
    rate = kinematic_rate(e, vc, r, GAINS)
    x, y, th = pose
    moved = (x + h * vc[0] * math.cos(th), y + h * vc[0] * math.sin(th), th + h * vc[1])
    _, vc2, _ = command(moved, t + h)
    assert ((vc2[0] - vc[0]) / h, (vc2[1] - vc[1]) / h) == pytest.approx(rate, rel=1e-3, abs=1e-6)


# --- actuator ---------------------------------------------------------------------------------


def test_back_emf_feedforward_is_the_motor_speed_voltage():
    """u = N Kb × wheel speed when only back-EMF is compensated."""
    force, torque = back_emf_torque(ROBOT, 0.05, 0.2)
    u_r, u_l = voltages_for(ROBOT, force, torque)
    r, big_r, nkb = ROBOT.wheel_radius_m, ROBOT.half_axle_m, ROBOT.gear_ratio * ROBOT.kb_V_s_per_rad
    assert u_r == pytest.approx(nkb * (0.05 + big_r * 0.2) / r)
    assert u_l == pytest.approx(nkb * (0.05 - big_r * 0.2) / r)


def test_duty_quantization_and_saturation():
    assert to_duty(7.774, 24.0, 1023) == 331  # 331.36 steps
    assert to_duty(-7.79, 24.0, 1023) == -332
    assert to_duty(30.0, 24.0, 1023) == 1023 and to_duty(-1e9, 24.0, 1023) == -1023
    assert duty_voltage(1023, 24.0, 1023) == 24.0
    assert duty_voltage(331, 24.0, 1023) == pytest.approx(7.7654, abs=1e-4)


# --- the adaptive controller ------------------------------------------------------------------


def _measurement(t, dt, pose, ds, dth, ref):
    return Measurement(t, dt, pose, ds, dth, ref)


def test_first_step_is_pure_back_emf_feedforward():
    ctl = NeuronController(ROBOT)
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05)
    cmd = ctl.step(_measurement(0.0, 0.0, (1.1, 0.0, math.pi / 2), 0.0, 0.0, ref))
    want = voltages_for(ROBOT, *back_emf_torque(ROBOT, 0.05, 0.1))
    # Û = 0 and Ψ = 0 at the start, so only the back-EMF term of (31) is left
    assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(want)
    assert cmd.extras["U1"] == 0.0 and cmd.extras["psi1"] == 0.0


def test_filter_and_learning_law_one_interval_by_hand():
    g = NeuronGains()
    ctl = NeuronController(ROBOT, gains=g)
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05)
    pose = (1.1, 0.0, math.pi / 2)
    ctl.step(_measurement(0.0, 0.0, pose, 0.0, 0.0, ref))
    vc0, dvc0 = ctl._vc_prev, ctl._dvc_prev
    dt, ds, dth = 0.016, 0.0007, 0.0012  # the robot moved less than commanded
    cmd = ctl.step(_measurement(dt, dt, pose, ds, dth, ref))
    ec = (vc0[0] - ds / dt, vc0[1] - dth / dt)
    assert (cmd.extras["ec1"], cmd.extras["ec2"]) == pytest.approx(ec)
    norm = math.hypot(*ec)
    want_u = [dt * 100.0 * y for y in (dvc0[0] * ec[0], dvc0[1] * ec[1], -dvc0[1] * ec[1])]
    assert [cmd.extras[k] for k in ("U1", "U2", "U3")] == pytest.approx(want_u)
    assert norm > 0
    # (35): Ψ ← Ψ e^(−akT) + (1/a)(1 − e^(−akT)) vc, from Ψ = 0
    gain = (1 - math.exp(-g.a * g.k * dt)) / g.a
    assert (cmd.extras["psi1"], cmd.extras["psi2"]) == pytest.approx((gain * cmd.vc[0], gain * cmd.vc[1]))


def test_ec_filter_variant_is_driven_by_the_velocity_error():
    ctl = NeuronController(ROBOT, filter_input="ec")
    assert ctl.name == "proposed-ec"
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05)
    pose = (1.0, 0.0, math.pi / 2)
    ctl.step(_measurement(0.0, 0.0, pose, 0.0, 0.0, ref))
    vc0 = ctl._vc_prev
    cmd = ctl.step(_measurement(0.016, 0.016, pose, vc0[0] * 0.016, vc0[1] * 0.016, ref))
    assert cmd.extras["psi1"] == pytest.approx(0.0, abs=1e-15)  # followed exactly: ec = 0
    with pytest.raises(ValueError, match="filter_input"):
        NeuronController(ROBOT, filter_input="v")


def test_session_integrates_counts_across_a_16_bit_wrap():
    ctl = NeuronController(ROBOT)
    ref = load_scenario("line").reference
    session = ControlSession(ctl, ROBOT, ref, (0.0, 0.0, 0.0), 600, 1023)
    session.step(65000, 65000, 0.016)
    step = session.step(464, 464, 0.016)  # +1000 counts each, through the 16-bit wrap
    d = wheel_increment_rad(1000, 600, ROBOT.gear_ratio) * ROBOT.wheel_radius_m
    assert session.pose == pytest.approx((d, 0.0, 0.0))
    assert step.row["t"] == pytest.approx(0.016) and step.row["v"] == pytest.approx(d / 0.016)
    assert -1023 <= step.duty_r <= 1023


def test_control_law_31_against_the_papers_matrices():
    """u = (Ra/(N KT)) B̄⁻¹ [Y(vc') Û + (N² KT Kb/Ra) B̄ X vc + Kv tanh(D Ψ)] with the matrices
    written out as in the paper, for Û and Ψ away from 0."""
    import numpy as np

    g = NeuronGains()
    ctl = NeuronController(ROBOT, gains=g)
    ctl.weights = [9.5, 4.0, 0.7]
    ctl.psi = [30.0, -45.0]
    ref = load_scenario("figure8").reference
    pose = (0.05, -0.08, 0.9)
    r_t = reference_at(ref, 10.0)
    cmd = ctl.step(_measurement(10.0, 0.0, pose, 0.0, 0.0, r_t))  # dt = 0: Ψ and Û stay
    e = tracking_error(pose, r_t)
    vc = kinematic_control(e, r_t, GAINS)
    dv, dw = kinematic_rate(e, vc, r_t, GAINS)
    r, big_r = ROBOT.wheel_radius_m, ROBOT.half_axle_m
    n, kt, kb, ra = ROBOT.gear_ratio, ROBOT.kt_Nm_per_A, ROBOT.kb_V_s_per_rad, ROBOT.ra_ohm
    b_bar = np.array([[1.0, 1.0], [big_r, -big_r]]) / r
    x_mat = np.array([[1.0 / r, big_r / r], [1.0 / r, -big_r / r]])
    y_mat = np.array([[dv, 0.0, 0.0], [0.0, dw, -dw]])
    neuron = g.kv * np.tanh(g.delta * np.array([30.0, -45.0]))
    inner = y_mat @ np.array([9.5, 4.0, 0.7]) + (n**2 * kt * kb / ra) * b_bar @ x_mat @ np.array(vc) + neuron
    u = (ra / (n * kt)) * np.linalg.solve(b_bar, inner)
    assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(tuple(u), rel=1e-12)


def test_learning_law_moves_the_weights_towards_the_robots_inertia():
    """On the square the corners excite vc' and the robot lags its command: (41) raises Û1 (m)
    and Û2 − Û3 (I − m d²), whose true values are 9 and 5; Γ negated would lower them."""
    from experiments.simulate import simulate

    square = load_scenario("square")
    res = simulate(NeuronController(ROBOT), ROBOT, square, duration_s=80.0)
    last = res.rows[-1]
    assert last["U1"] > 1e-4 and last["U2"] - last["U3"] > 0.05  # measured 0.0014 and 0.21 after 250 s


def test_paper_filter_settles_at_vc_over_a():
    """(35) driven by vc: Ψ → vc/a on the circle's steady state; driven by ec: Ψ stays near 0."""
    from experiments.simulate import simulate

    circle = load_scenario("circle")
    for variant, want in (("vc", 1.0), ("ec", 0.0)):
        res = simulate(NeuronController(ROBOT, filter_input=variant), ROBOT, circle, duration_s=60.0)
        last = res.rows[-1]
        assert last["psi1"] == pytest.approx(want * last["vc"] / 3.0, abs=1e-3)  # vc/a = 0.0167
        assert last["psi2"] == pytest.approx(want * last["wc"] / 3.0, abs=1e-3)
