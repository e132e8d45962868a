"""The MLP baseline (host/control/mlp.py), the practical baselines (host/control/baselines.py), the controller
factory (host/control/registry.py) and the batch engine (experiments/batch.py)."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from experiments import batch
from experiments.simulate import simulate
from host.control.baselines import ComputedTorqueController, PIController
from host.control.gains import DEFAULT_SETTINGS, load_settings
from host.control.interface import Measurement
from host.control.kinematic import KinematicGains, kinematic_control, kinematic_rate, tracking_error
from host.control.mlp import MLPController, MlpGains, initial_weights
from host.control.registry import CONTROLLERS, make_controller
from model.config_file import ConfigError
from model.elementwise import ARRAY
from model.robot import load_robot
from model.scenario import Disturbance, InitialPose, PayloadEvent, load_scenario
from model.trajectory import RefPoint
from sim_mcu.plants.analytic import AnalyticPlant

ROBOT = load_robot()
CIRCLE = load_scenario("circle")
SETTINGS = load_settings()
NKB = ROBOT.gear_ratio * ROBOT.kb_V_s_per_rad  # volts per rad/s of wheel speed (back-EMF)


def at_reference(ref: RefPoint, velocity=None, dt_s=0.016) -> Measurement:
    return Measurement(1.0, dt_s, (ref.x_m, ref.y_m, ref.theta_rad), 0.0, 0.0, ref, velocity)


# --- the MLP ---------------------------------------------------------------------------------------


def test_mlp_tracks_the_paper_circle_with_bounded_weights():
    result = simulate(MLPController(ROBOT, SETTINGS.kinematic, SETTINGS.mlp), ROBOT, CIRCLE)
    assert result.metrics.index_x < 0.05
    assert result.metrics.index_y < 0.05
    w_norms = [row["W_norm"] for row in result.rows]
    v_norms = [row["V_norm"] for row in result.rows]
    assert max(w_norms) > 0.01  # it learns something ...
    assert max(w_norms) < 20.0 and max(v_norms) < 20.0  # ... and stays bounded
    assert all(math.isfinite(w) for w in w_norms + v_norms)


def test_mlp_refuses_to_run_without_a_velocity_measurement():
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05)
    with pytest.raises(ValueError, match="velocity"):
        MLPController(ROBOT).step(at_reference(ref))


def test_mlp_has_47_weights_in_two_layers():
    gains = MlpGains()
    W, V = initial_weights(gains, 1)
    assert W.shape == (1, 6, 2) and V.shape == (1, 7, 5)
    assert gains.weight_count == W[0].size + V[0].size == 47
    assert not W.any() and V.any()  # W(0) = 0, V(0) random


def test_mlp_untrained_with_no_velocity_error_applies_the_back_emf_voltage_and_keeps_its_weights():
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05)
    mlp = MLPController(ROBOT)
    w0, v0 = mlp.W.copy(), mlp.V.copy()
    cmd = mlp.step(at_reference(ref, velocity=(0.05, 0.05)))
    # e = 0, so vc = (vr, ωr) = v: f̂ = 0 (W = 0), Kd ec = 0, and u is the back-EMF of each wheel
    big_r, r = ROBOT.half_axle_m, ROBOT.wheel_radius_m
    assert cmd.u_r_V == pytest.approx(NKB * (0.05 + big_r * 0.05) / r)
    assert cmd.u_l_V == pytest.approx(NKB * (0.05 - big_r * 0.05) / r)
    assert np.array_equal(mlp.W, w0) and np.array_equal(mlp.V, v0)


def test_mlp_reset_restarts_the_same_network():
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05)
    mlp = MLPController(ROBOT)
    first = mlp.step(at_reference(ref, velocity=(0.0, 0.0)))
    mlp.step(at_reference(ref, velocity=(0.0, 0.0)))
    mlp.reset()
    assert mlp.step(at_reference(ref, velocity=(0.0, 0.0))) == first


# --- the practical baselines -----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["pi", "computed-torque"])
def test_baseline_tracks_the_paper_circle(name):
    result = simulate(make_controller(name, ROBOT, SETTINGS), ROBOT, CIRCLE)
    assert result.metrics.index_x < 0.05
    assert result.metrics.index_y < 0.05
    assert result.metrics.max_position_error_m < 0.11  # the initial 0.1 m offset only shrinks


def test_pi_feeds_the_back_emf_forward_and_integrates_the_measured_speed_error():
    ref = RefPoint(0.0, 0.0, 0.0, 0.05, 0.0)
    pi = PIController(ROBOT)
    first = pi.step(at_reference(ref, dt_s=0.0))
    xi = 0.05 / ROBOT.wheel_radius_m  # both wheels, rad/s
    assert first.u_r_V == pytest.approx(NKB * xi) and first.u_l_V == pytest.approx(NKB * xi)
    # the robot did not move during the interval: the error is the whole wheel speed
    second = pi.step(at_reference(ref, dt_s=0.016))
    g = pi.gains
    assert second.u_r_V == pytest.approx(NKB * xi + g.kp * xi)  # the sum is of earlier intervals
    assert pi.integral == pytest.approx([xi * 0.016, xi * 0.016])
    third = pi.step(at_reference(ref, dt_s=0.016))
    assert third.u_l_V == pytest.approx(NKB * xi + g.kp * xi + g.ki * xi * 0.016)


def test_computed_torque_is_mass_times_the_velocity_error_gain_plus_back_emf():
    ref = RefPoint(0.0, 0.0, 0.0, 0.05, 0.0)
    ct = ComputedTorqueController(ROBOT)
    cmd = ct.step(at_reference(ref, velocity=(0.0, 0.0)))
    # e = 0, vc = (0.05, 0), vc' = 0, v = 0: force = m kd_v 0.05, torque = 0
    force = ROBOT.mass_kg * ct.gains.kd[0] * 0.05
    expected = 0.5 * ROBOT.wheel_radius_m / ROBOT.torque_gain * force
    assert cmd.u_r_V == pytest.approx(expected) and cmd.u_l_V == pytest.approx(expected)
    with pytest.raises(ValueError, match="velocity"):
        ct.step(at_reference(ref))


# --- the factory and the settings ------------------------------------------------------------------


def test_factory_builds_every_named_controller():
    for name in CONTROLLERS:
        assert make_controller(name, ROBOT, SETTINGS).name == name


def test_unknown_controller_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown controller 'lqr'.*proposed-ec.*computed-torque"):
        make_controller("lqr", ROBOT, SETTINGS)
    with pytest.raises(ValueError, match="unknown controller 'propsed'; did you mean 'proposed'\\?"):
        make_controller("propsed", ROBOT, SETTINGS)
    with pytest.raises(ValueError, match="known controllers"):
        batch.run_batch("lqr", ROBOT, CIRCLE, duration_s=0.016)


def test_a_bad_mlp_gain_is_reported_by_its_field(tmp_path):
    text = DEFAULT_SETTINGS.read_text(encoding="utf-8")
    bad = tmp_path / "controller.toml"
    bad.write_text(text.replace("kd = [1000.0, 150.0]", "kd = [1000.0]"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"mlp\.kd must be a list of 2 numbers"):
        load_settings(bad)


# --- the batch engine ------------------------------------------------------------------------------


def test_kinematic_laws_on_arrays_agree_with_the_scalar_path():
    rng = random.Random(3)
    gains = KinematicGains()
    for _ in range(50):
        pose = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-7, 7))
        ref = RefPoint(*(rng.uniform(-2, 2) for _ in range(2)), rng.uniform(-7, 7), 0.05, 0.05, 0.01, -0.02)
        e = tracking_error(pose, ref)
        vc = kinematic_control(e, ref, gains)
        dvc = kinematic_rate(e, vc, ref, gains)
        eb = tracking_error(tuple(np.array([c]) for c in pose), ref, ARRAY)
        vcb = kinematic_control(eb, ref, gains, ARRAY)
        dvcb = kinematic_rate(eb, vcb, ref, gains, ARRAY)
        assert [float(c[0]) for c in (*eb[:2], *vcb, *dvcb)] == pytest.approx([*e[:2], *vc, *dvc], abs=1e-12)
        assert math.remainder(float(eb[2][0]) - e[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert -math.pi <= e[2] <= math.pi and -math.pi < float(eb[2][0]) <= math.pi


@pytest.mark.parametrize("name", CONTROLLERS)
def test_each_controller_stepping_n_robots_gives_each_the_commands_of_its_own_scalar_run(name):
    """One implementation, two representations: reset for 3 robots on arrays, the controller
    commands each robot as a scalar controller of its own does, step by step."""
    rng = random.Random(7)
    scalars = [make_controller(name, ROBOT, SETTINGS) for _ in range(3)]
    vector = make_controller(name, ROBOT, SETTINGS)
    vector.reset(3)
    for k in range(40):
        rows = []
        for _ in range(3):
            pose = (
                1.0 + rng.uniform(-0.1, 0.1),
                rng.uniform(-0.1, 0.1),
                math.pi / 2 + rng.uniform(-0.3, 0.3),
            )
            rows.append(
                (*pose, rng.uniform(0.0, 0.002), rng.uniform(-0.002, 0.002), 0.05, rng.uniform(-0.1, 0.1))
            )
        ref = RefPoint(1.0, 0.05 * k, math.pi / 2, 0.05, 0.05, 0.001, -0.002)
        dt = 0.016 if k else 0.0
        want = [
            c.step(Measurement(k * 0.016, dt, row[:3], row[3], row[4], ref, row[5:]))
            for c, row in zip(scalars, rows, strict=True)
        ]
        col = [np.array(c) for c in zip(*rows, strict=True)]
        got = vector.step(Measurement(k * 0.016, dt, tuple(col[:3]), col[3], col[4], ref, tuple(col[5:])))
        for i, cmd in enumerate(want):
            assert (got.u_r_V[i], got.u_l_V[i]) == pytest.approx((cmd.u_r_V, cmd.u_l_V), rel=1e-9, abs=1e-9)
            for key, value in cmd.extras.items():
                assert np.broadcast_to(got.extras[key], (3,))[i] == pytest.approx(
                    value, rel=1e-9, abs=1e-12
                ), key


def test_batch_with_one_nominal_robot_reproduces_simulate_on_the_whole_circle():
    result = batch.run_batch("proposed", ROBOT, CIRCLE, settings=SETTINGS)
    want = simulate(make_controller("proposed", ROBOT, SETTINGS), ROBOT, CIRCLE).metrics
    assert result.samples == want.n
    assert result.index_x[0] == pytest.approx(want.index_x, rel=0.01)
    assert result.index_y[0] == pytest.approx(want.index_y, rel=0.01)
    assert result.max_error_m[0] == pytest.approx(want.max_position_error_m, rel=0.01)


@pytest.mark.parametrize("name", ["proposed-ec", "mlp", "pi", "computed-torque"])
def test_batch_reproduces_simulate_for_every_controller(name):
    result = batch.run_batch(name, ROBOT, CIRCLE, settings=SETTINGS, duration_s=20.0)
    want = simulate(make_controller(name, ROBOT, SETTINGS), ROBOT, CIRCLE, duration_s=20.0).metrics
    assert result.index_x[0] == pytest.approx(want.index_x, rel=0.01)
    assert result.index_y[0] == pytest.approx(want.index_y, rel=0.01)


@pytest.mark.parametrize("name", ["proposed", "computed-torque"])
def test_batch_robots_each_follow_their_own_mass_inertia_disturbance_payload_and_start(name):
    variants = [  # mass, inertia, disturbance amplitude, added payload at 2 s, initial pose
        (6.0, 3.0, 0.0, 0.0, (1.05, -0.05, 1.4)),
        (15.0, 9.0, 1.0, 2.0, (0.9, 0.1, 1.9)),
        (9.0, 5.0, 0.1, 1.5, (1.1, 0.0, math.pi / 2)),
    ]
    fleet = batch.Fleet(
        np.array([v[0] for v in variants]),
        np.array([v[1] for v in variants]),
        np.array([v[2] for v in variants]),
        np.array([v[4] for v in variants]),
        ((2.0, np.array([v[3] for v in variants])),),
    )
    result = batch.run_batch(name, ROBOT, CIRCLE, fleet, settings=SETTINGS, duration_s=6.0)
    indices = []
    for mass, inertia, amplitude, added, pose in variants:
        robot = replace(ROBOT, mass_kg=mass, inertia_kgm2=inertia)
        plant = AnalyticPlant(
            robot, InitialPose(*pose), Disturbance(amplitude, 2.0), (PayloadEvent(2.0, added),)
        )
        scenario = replace(CIRCLE, robot_initial_pose=InitialPose(*pose))
        sim = simulate(make_controller(name, robot, SETTINGS), robot, scenario, plant=plant, duration_s=6.0)
        indices.append((sim.metrics.index_x, sim.metrics.index_y))
    assert np.column_stack([result.index_x, result.index_y]) == pytest.approx(np.array(indices), rel=0.01)
    assert len({round(i, 6) for i, _ in indices}) == 3  # the variants do differ
