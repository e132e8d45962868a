"""The control laws against the paper's equations (shared/paper.md) written out here by hand:
the kinematic rate, the adaptive controller's first steps and (41), computed torque, the PI
baseline and the MLP's layers and tuning laws."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from host.control.baselines import (
    ComputedTorqueController,
    ComputedTorqueGains,
    PIController,
    PiGains,
    pi_voltages,
)
from host.control.interface import Measurement
from host.control.kinematic import KinematicGains, kinematic_control, kinematic_rate, tracking_error
from host.control.mlp import (
    MLPController,
    MlpGains,
    generalised_torque,
    hidden_layer,
    initial_weights,
    network_input,
    tune,
)
from host.control.neuron import NeuronController, NeuronGains
from model.robot import load_robot
from model.scenario import load_scenario
from model.trajectory import RefPoint, reference_at

ROBOT = load_robot()
GAINS = KinematicGains()
R_WHEEL, R_HALF = ROBOT.wheel_radius_m, ROBOT.half_axle_m
B_BAR = np.array([[1.0, 1.0], [R_HALF, -R_HALF]]) / R_WHEEL  # (13)
X_MAT = np.array([[1.0, R_HALF], [1.0, -R_HALF]]) / R_WHEEL  # (22)
EMF = ROBOT.gear_ratio**2 * ROBOT.kt_Nm_per_A * ROBOT.kb_V_s_per_rad / ROBOT.ra_ohm  # N² KT Kb / Ra
TO_VOLTS = ROBOT.ra_ohm / (ROBOT.gear_ratio * ROBOT.kt_Nm_per_A)  # Ra / (N KT)


def _volts(tau) -> tuple[float, float]:
    """u = (Ra/(N KT)) B̄⁻¹ τ, the inverse motor model of (31)."""
    u = TO_VOLTS * np.linalg.solve(B_BAR, np.asarray(tau, dtype=float))
    return float(u[0]), float(u[1])


def _back_emf(v) -> np.ndarray:
    """(N² KT Kb/Ra) B̄ X v."""
    return EMF * B_BAR @ X_MAT @ np.asarray(v, dtype=float)


# --- kinematic level ----------------------------------------------------------------------------


def test_kinematic_rate_is_the_derivative_of_26_with_a_large_heading_error():
    """Central differences of (26) along the motion v = vc, ω = ωc, on the figure-eight where
    vr' ≠ 0, 0.6 rad off the reference heading."""
    ref = load_scenario("figure8").reference
    t, h = 20.0, 1e-5
    r0 = reference_at(ref, t)
    assert abs(r0.dv_m_s2) > 1e-4 and abs(r0.domega_rad_s2) > 1e-5
    pose = (r0.x_m - 0.1, r0.y_m + 0.05, r0.theta_rad - 0.6)
    e = tracking_error(pose, r0)
    vc = kinematic_control(e, r0, GAINS)

    def vc_after(step):
        x, y, th = pose
        moved = (x + step * vc[0] * math.cos(th), y + step * vc[0] * math.sin(th), th + step * vc[1])
        r = reference_at(ref, t + step)
        return kinematic_control(tracking_error(moved, r), r, GAINS)

    ahead, behind = vc_after(h), vc_after(-h)
    numeric = ((ahead[0] - behind[0]) / (2 * h), (ahead[1] - behind[1]) / (2 * h))
    assert kinematic_rate(e, vc, r0, GAINS) == pytest.approx(numeric, rel=1e-6, abs=1e-9)


# --- the adaptive controller --------------------------------------------------------------------


def _m(t, dt, pose, ds, dth, ref, velocity=None):
    return Measurement(t, dt, pose, ds, dth, ref, velocity)


REF = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05, 0.002, -0.001)
POSE = (1.08, -0.02, math.pi / 2 + 0.1)


def test_first_step_after_reset_neither_learns_nor_reports_an_error_whatever_its_dt():
    weights = (1.0, 2.0, 0.5)
    for variant in ("vc", "ec"):
        ctl = NeuronController(ROBOT, gains=NeuronGains(initial_weights=weights), filter_input=variant)
        cmd = ctl.step(_m(5.0, 0.016, POSE, 0.001, 0.002, REF))
        assert (cmd.extras["ec1"], cmd.extras["ec2"]) == (0.0, 0.0)
        assert (cmd.extras["U1"], cmd.extras["U2"], cmd.extras["U3"]) == weights
        if variant == "ec":  # the filter is driven by ec = 0
            assert (cmd.extras["psi1"], cmd.extras["psi2"]) == (0.0, 0.0)


def test_a_sample_with_dt_0_changes_neither_weights_nor_filter():
    ctl = NeuronController(ROBOT, gains=NeuronGains(initial_weights=(1.0, 2.0, 0.5)))
    ctl.step(_m(0.0, 0.0, POSE, 0.0, 0.0, REF))
    first = ctl.step(_m(0.016, 0.016, POSE, 0.0005, 0.0001, REF)).extras
    again = ctl.step(_m(0.016, 0.0, POSE, 0.0, 0.0, REF)).extras
    for key in ("U1", "U2", "U3", "psi1", "psi2"):
        assert again[key] == first[key]
    assert (again["ec1"], again["ec2"]) == (0.0, 0.0)


def test_learning_law_41_with_its_e_modification_term():
    """Û ← Û + T Γ (Yᵀ ec − κ ‖ec‖ Û), from Û ≠ 0, Y of the interval's vc'."""
    g = NeuronGains(initial_weights=(2.0, 1.0, 0.5))
    ctl = NeuronController(ROBOT, gains=g)
    ctl.step(_m(0.0, 0.0, POSE, 0.0, 0.0, REF))
    e0 = tracking_error(POSE, REF)
    vc0 = kinematic_control(e0, REF, GAINS)
    dv, dw = kinematic_rate(e0, vc0, REF, GAINS)
    dt, ds, dth = 0.016, 0.0002, 0.0003
    cmd = ctl.step(_m(dt, dt, POSE, ds, dth, REF))
    ec = np.array([vc0[0] - ds / dt, vc0[1] - dth / dt])
    y = np.array([[dv, 0.0, 0.0], [0.0, dw, -dw]])
    u_hat = np.array(g.initial_weights)
    want = u_hat + dt * np.array(g.gamma) * (y.T @ ec - g.kappa * np.linalg.norm(ec) * u_hat)
    assert [cmd.extras[k] for k in ("U1", "U2", "U3")] == pytest.approx(list(want), rel=1e-12)


# --- computed torque ----------------------------------------------------------------------------


def test_computed_torque_against_its_equation_with_an_offset_centre_of_mass():
    """τ = M̄ (vc' + Kd ec) + (N² KT Kb/Ra) B̄ X v, M̄ = diag(m, I − m d²), with the m and I given
    (not the robot's), non-default Kd and d ≠ 0."""
    robot = replace(ROBOT, com_offset_m=0.05)
    gains = ComputedTorqueGains(kd=(50.0, 20.0))
    ctl = ComputedTorqueController(robot, gains=gains, mass_kg=12.0, inertia_kgm2=6.0)
    v = (0.03, 0.02)
    cmd = ctl.step(_m(1.0, 0.016, POSE, 0.0, 0.0, REF, v))
    e = tracking_error(POSE, REF)
    vc = kinematic_control(e, REF, GAINS)
    dvc = kinematic_rate(e, vc, REF, GAINS)
    ec = (vc[0] - v[0], vc[1] - v[1])
    m_bar = np.diag([12.0, 6.0 - 12.0 * 0.05**2])
    tau = m_bar @ (np.array(dvc) + np.array(gains.kd) * np.array(ec)) + _back_emf(v)
    assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(_volts(tau), rel=1e-12)
    assert cmd.vc == pytest.approx(vc) and cmd.e == pytest.approx(e)
    assert cmd.extras == pytest.approx({"ec1": ec[0], "ec2": ec[1]})
    assert set(cmd.extras) == set(ctl.log_fields)


@pytest.mark.parametrize("make", [MLPController, ComputedTorqueController], ids=["mlp", "computed-torque"])
def test_velocity_controllers_say_why_they_cannot_run_on_the_robot(make):
    ctl = make(ROBOT)
    text = f"the {'MLP' if make is MLPController else 'computed-torque'} controller needs the measured velocity (Measurement.velocity), which only simulations provide"
    with pytest.raises(ValueError, match="^" + re.escape(text) + "$"):
        ctl.step(_m(0.0, 0.0, POSE, 0.0, 0.0, REF))


# --- the PI baseline ----------------------------------------------------------------------------


def _xi(v, w):
    """Wheel speeds ξ = X [v, ω] (22)."""
    return X_MAT @ np.array([v, w])


def test_pi_over_three_intervals_by_hand():
    """ε(k) = ξc(k−1) − X [Δs, Δθ](k)/T, u(k) = N Kb ξc(k) + Kp ε(k) + Ki Σ_{j<k} ε(j) T."""
    gains = PiGains(kp=2.0, ki=100.0)
    ctl = PIController(ROBOT, gains=gains)
    nkb = ROBOT.gear_ratio * ROBOT.kb_V_s_per_rad
    dt = 0.016
    poses = [
        (1.01, 0.002, math.pi / 2 + 0.02),
        (1.011, 0.003, math.pi / 2 + 0.018),
        (1.012, 0.004, math.pi / 2),
    ]
    moves = [(0.0, 0.0), (0.0006, 0.0012), (0.0009, -0.0004)]
    integral = np.zeros(2)
    xi_prev = None
    for k, (pose, (ds, dth)) in enumerate(zip(poses, moves, strict=True)):
        cmd = ctl.step(_m(k * dt, dt if k else 0.0, pose, ds, dth, REF))
        xi_c = _xi(*kinematic_control(tracking_error(pose, REF), REF, GAINS))
        err = np.zeros(2) if xi_prev is None else xi_prev - _xi(ds / dt, dth / dt)
        u = nkb * xi_c + gains.kp * err + gains.ki * integral
        assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(tuple(u), rel=1e-12)
        assert np.all(np.abs(u) < ROBOT.supply_V)  # unsaturated: the integral grows
        integral = integral + err * (dt if k else 0.0)
        want = dict(zip(ctl.log_fields, (*xi_c, *err, *integral), strict=True))
        assert cmd.extras == pytest.approx(want, rel=1e-12)
        xi_prev = xi_c


def test_pi_first_step_and_a_repeated_sample_have_no_error():
    ctl = PIController(ROBOT)
    first = ctl.step(_m(5.0, 0.016, POSE, 0.001, 0.002, REF))
    again = ctl.step(_m(5.0, 0.0, POSE, 0.0, 0.0, REF))
    for cmd in (first, again):
        assert (cmd.extras["err_r"], cmd.extras["err_l"]) == (0.0, 0.0)


def test_pi_integral_stops_at_the_supply_unless_the_error_would_reduce_the_demand():
    gains = PiGains(kp=2.0, ki=0.0)
    nkb = ROBOT.gear_ratio * ROBOT.kb_V_s_per_rad
    assert ROBOT.supply_V == 24.0
    # exactly at the supply, the error pushing further out: stop
    u, grow = pi_voltages(ROBOT, gains, (0.0, 0.0), (12.0, -12.0), (0.0, 0.0))
    assert u == [24.0, -24.0] and grow == [False, False]
    # beyond the supply by a little, a small error pushing further out: stop; pulling back: grow
    beyond = (30.0 / nkb, -30.0 / nkb)
    u, grow = pi_voltages(ROBOT, gains, beyond, (0.01, -0.01), (0.0, 0.0))
    assert u == pytest.approx([30.02, -30.02]) and grow == [False, False]
    u, grow = pi_voltages(ROBOT, gains, beyond, (-0.01, 0.01), (0.0, 0.0))
    assert grow == [True, True]


# --- the MLP ------------------------------------------------------------------------------------


def test_hidden_layer_is_the_logistic_sigmoid_with_a_bias_unit():
    z = np.array([-2.0, -0.5, 0.0, 0.5, 3.0])
    V = np.zeros((1, 7, 5))
    V[0, 0, :] = z  # the bias input's row
    x = np.zeros((1, 7))
    x[0, 0] = 1.0
    got_z, sig, dsig = hidden_layer(V, x)
    s = np.array([1.0 / (1.0 + math.exp(-v)) for v in z])
    assert got_z[0] == pytest.approx(z)
    assert sig[0] == pytest.approx([1.0, *s], rel=1e-15)
    assert dsig[0] == pytest.approx(s * (1.0 - s), rel=1e-15)


def test_network_input_divides_each_input_by_its_scale():
    gains = MlpGains(input_scale=(0.1, 0.2, 0.4, 0.5, 1.0, 2.0))
    col = lambda v: np.array([v])  # noqa: E731
    x = network_input(gains, (col(0.1), col(0.2)), (col(0.3), col(0.4)), (col(0.5), col(0.6)))
    assert x[0] == pytest.approx([1.0, 1.0, 1.0, 0.75, 0.8, 0.5, 0.3])


def test_initial_hidden_weights_are_drawn_on_both_sides_of_0():
    gains = MlpGains(initial_v_range=0.7)
    W, V = initial_weights(gains, 2)
    assert np.all(W == 0.0)
    assert np.all(np.abs(V) <= 0.7) and V.min() < -0.1 and V.max() > 0.1
    assert np.array_equal(V[0], V[1])


def _lewis_step(W, V, x, ec, dt, f, g, kappa):
    """W' = F σ̂ ecᵀ − F σ̂' Vᵀx ecᵀ − κ F ‖ec‖ W,  V' = G x (σ̂'ᵀ W ec)ᵀ − κ G ‖ec‖ V, for one
    robot, written with loops."""
    hidden = V.shape[1]
    z = [sum(V[i, j] * x[i] for i in range(7)) for j in range(hidden)]
    s = [1.0 / (1.0 + math.exp(-v)) for v in z]
    sig = [1.0, *s]
    ds = [v * (1.0 - v) for v in s]
    norm = math.hypot(*ec)
    W2, V2 = W.copy(), V.copy()
    for i in range(hidden + 1):
        jac_z = 0.0 if i == 0 else ds[i - 1] * z[i - 1]  # (σ̂' Vᵀ x)_i
        for k in range(2):
            W2[i, k] += dt * f * ((sig[i] - jac_z) * ec[k] - kappa * norm * W[i, k])
    for j in range(hidden):
        back = ds[j] * sum(W[j + 1, k] * ec[k] for k in range(2))  # (σ̂'ᵀ W ec)_j
        for i in range(7):
            V2[i, j] += dt * g * (x[i] * back - kappa * norm * V[i, j])
    return W2, V2


def test_tune_is_one_euler_step_of_lewis_laws():
    rng = np.random.default_rng(3)
    W, V = rng.normal(0.0, 0.5, (1, 6, 2)), rng.normal(0.0, 0.5, (1, 7, 5))
    x = np.concatenate([[1.0], rng.normal(0.0, 1.0, 6)])[None]
    ec = np.array([[0.02, -0.03]])
    gains = MlpGains(f=300.0, g=40.0, kappa=0.5)
    z, sig, dsig = hidden_layer(V, x)
    W2, V2 = tune(W, V, x, z, sig, dsig, ec, 0.016, gains)
    want_W, want_V = _lewis_step(W[0], V[0], x[0], ec[0], 0.016, 300.0, 40.0, 0.5)
    assert W2[0] == pytest.approx(want_W, rel=1e-12)
    assert V2[0] == pytest.approx(want_V, rel=1e-12)


def test_tune_with_gains_per_robot_gives_each_robot_its_own():
    rng = np.random.default_rng(4)
    n = 3
    W, V = rng.normal(0.0, 0.5, (n, 6, 2)), rng.normal(0.0, 0.5, (n, 7, 5))
    x = np.concatenate([np.ones((n, 1)), rng.normal(0.0, 1.0, (n, 6))], axis=1)
    ec = rng.normal(0.0, 0.03, (n, 2))
    f, g = np.array([100.0, 300.0, 900.0]), np.array([10.0, 40.0, 0.0])
    z, sig, dsig = hidden_layer(V, x)
    W2, V2 = tune(W, V, x, z, sig, dsig, ec, 0.016, MlpGains(f=f, g=g, kappa=0.5))
    for i in range(n):
        want_W, want_V = _lewis_step(W[i], V[i], x[i], ec[i], 0.016, f[i], g[i], 0.5)
        assert W2[i] == pytest.approx(want_W, rel=1e-12)
        assert V2[i] == pytest.approx(want_V, rel=1e-12)


def test_generalised_torque_adds_back_emf_and_kd_per_channel():
    gains = MlpGains(kd=(1000.0, 150.0))
    f_hat = np.array([[3.0, -2.0]])
    vc = (np.array([0.1]), np.array([0.05]))
    ec = np.array([[0.01, -0.02]])
    force, torque = generalised_torque(ROBOT, gains, f_hat, vc, ec)
    emf = _back_emf((0.1, 0.05))
    assert (force[0], torque[0]) == pytest.approx((3.0 + emf[0] + 10.0, -2.0 + emf[1] - 3.0), rel=1e-12)


def test_mlp_step_by_hand_for_one_robot_on_python_floats():
    gains = MlpGains()
    ctl = MLPController(ROBOT, gains=gains)
    rng = np.random.default_rng(5)
    ctl.W = rng.normal(0.0, 2.0, (1, 6, 2))
    W0, V0 = ctl.W[0].copy(), ctl.V[0].copy()
    v = (0.04, 0.03)
    cmd = ctl.step(_m(1.0, 0.016, POSE, 0.0, 0.0, REF, v))
    e = tracking_error(POSE, REF)
    vc = kinematic_control(e, REF, GAINS)
    dvc = kinematic_rate(e, vc, REF, GAINS)
    x = np.array([1.0, *(np.array([*vc, *dvc, *v]) / np.array(gains.input_scale))])
    z = V0.T @ x
    sig = np.concatenate([[1.0], 1.0 / (1.0 + np.exp(-z))])
    f_hat = W0.T @ sig
    ec = np.array(vc) - np.array(v)
    tau = f_hat + _back_emf(vc) + np.array(gains.kd) * ec
    assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(_volts(tau), rel=1e-12)
    assert (cmd.extras["f1"], cmd.extras["f2"]) == pytest.approx(tuple(f_hat), rel=1e-12)
    assert (cmd.extras["ec1"], cmd.extras["ec2"]) == pytest.approx(tuple(ec), rel=1e-12)
    # one robot: Python floats, as every scalar controller gives the host's loop
    assert all(type(value) is float for value in (*cmd.e, *cmd.vc, cmd.u_r_V, cmd.u_l_V))
    assert all(type(value) is float for value in cmd.extras.values())


def test_mlp_for_three_robots_with_a_dt_each_follows_each_robots_scalar_run():
    dts = [0.016, 0.008, 0.032]
    scalars = [MLPController(ROBOT) for _ in dts]
    fleet = MLPController(ROBOT)
    fleet.reset(robots=3)
    poses = [POSE, (1.05, 0.01, math.pi / 2 - 0.05), (0.97, -0.03, math.pi / 2 + 0.2)]
    velocities = [(0.04, 0.03), (0.05, 0.06), (0.02, 0.01)]
    for k in range(3):
        dt = [0.0] * 3 if k == 0 else dts
        want = [
            c.step(_m(k * 0.016, d, pose, 0.0, 0.0, REF, vel))
            for c, d, pose, vel in zip(scalars, dt, poses, velocities, strict=True)
        ]
        cols = [np.array(c) for c in zip(*poses, strict=True)]
        vel_cols = tuple(np.array(c) for c in zip(*velocities, strict=True))
        got = fleet.step(_m(k * 0.016, np.array(dt), tuple(cols), np.zeros(3), np.zeros(3), REF, vel_cols))
        for key in fleet.log_fields:
            assert np.shape(got.extras[key]) == (3,)
        for i, cmd in enumerate(want):
            assert (got.u_r_V[i], got.u_l_V[i]) == pytest.approx((cmd.u_r_V, cmd.u_l_V), rel=1e-9)
            assert got.extras["W_norm"][i] == pytest.approx(cmd.extras["W_norm"], rel=1e-9, abs=1e-15)
