"""proposed-actuator (host/control/neuron_actuator.py): it learns the back-EMF scale the
derivation names (docs/proposed_actuator.md), keeps the paper's result at the nominal point,
keeps its weights bounded, and beats the paper's controller on a wrong motor model on the full
stack."""

from __future__ import annotations

import json
import math
import random
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from experiments.atlas.full_stack import point_files
from experiments.full_stack import host_on_emulator
from experiments.simulate import simulate
from host.control.gains import DEFAULT_SETTINGS, load_settings
from host.control.interface import Measurement
from host.control.kinematic import kinematic_control, kinematic_rate, tracking_error
from host.control.neuron_actuator import (
    ActuatorNeuronController,
    ActuatorNeuronGains,
    emf_weights_exact,
    learn_emf,
)
from host.control.registry import make_controller
from model.config_file import ConfigError
from model.elementwise import ARRAY, SCALAR
from model.robot import load_robot
from model.scenario import load_scenario
from model.trajectory import RefPoint

ROBOT = load_robot()
SETTINGS = load_settings()
CIRCLE = load_scenario("circle")


def believed(s: float):
    """The robot as a datasheet s times off in KT and Kb believes it (the atlas's motor_model_error)."""
    return replace(ROBOT, kt_Nm_per_A=ROBOT.kt_Nm_per_A * s, kb_V_s_per_rad=ROBOT.kb_V_s_per_rad * s)


def test_the_exact_back_emf_scale_is_the_speed_constants_ratio_whatever_ra_is():
    assert emf_weights_exact(believed(0.7), ROBOT) == pytest.approx((1 / 0.7, 1 / 0.7))
    assert emf_weights_exact(replace(ROBOT, ra_ohm=30.0, kt_Nm_per_A=0.1), ROBOT) == (1.0, 1.0)


def test_one_learning_step_by_hand_and_the_projection():
    g = SETTINGS.proposed_actuator
    c = learn_emf(g, [1.0, 1.0], (0.05, 0.1), (0.01, -0.02), 0.016, SCALAR)
    assert c[0] == pytest.approx(1.0 + 0.016 * g.gamma_emf * 0.05 * 0.01 / 0.05**2)
    assert c[1] == pytest.approx(1.0 - 0.016 * g.gamma_emf * 0.1 * 0.02 / 0.05**2)
    lo, hi = g.emf_range
    assert learn_emf(g, [hi, lo], (1.0, 1.0), (10.0, -10.0), 0.016, SCALAR) == [hi, lo]


def test_the_neuron_adds_the_same_voltage_to_both_wheels_for_a_speed_error_and_opposite_for_a_turn():
    ctrl = ActuatorNeuronController(ROBOT, SETTINGS.kinematic, SETTINGS.proposed_actuator)
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.0, 0.0, 0.0)
    first = ctrl.step(Measurement(0.0, 0.0, (1.0, 0.0, math.pi / 2), 0.0, 0.0, ref))
    nkb = ROBOT.gear_ratio * ROBOT.kb_V_s_per_rad
    assert first.u_r_V == pytest.approx(nkb * 0.05 / ROBOT.wheel_radius_m)  # back-EMF only, ĉ = 1
    slow = ctrl.step(Measurement(0.016, 0.016, (1.0, 0.0, math.pi / 2), 0.0, 0.0, ref))  # stood still
    assert slow.u_r_V - first.u_r_V == pytest.approx(slow.u_l_V - first.u_l_V, rel=1e-3)
    assert slow.u_r_V > first.u_r_V and slow.extras["ec1"] == pytest.approx(0.05)
    assert slow.extras["c_v"] > 1.0  # slower than commanded: more back-EMF voltage is learned


@pytest.mark.parametrize("s", [0.7, 1.3])
def test_the_back_emf_weights_converge_to_the_value_that_corrects_the_model(s):
    ctrl = make_controller("proposed-actuator", believed(s), SETTINGS)
    res = simulate(ctrl, ROBOT, CIRCLE)
    last = res.rows[-1]
    want = emf_weights_exact(believed(s), ROBOT)
    assert (last["c_v"], last["c_w"]) == pytest.approx(want, rel=0.05)
    paper = simulate(make_controller("proposed", believed(s), SETTINGS), ROBOT, CIRCLE)
    assert res.metrics.index_x < paper.metrics.index_x and res.metrics.index_y < paper.metrics.index_y


def test_at_the_nominal_point_it_stays_within_2_percent_of_the_papers_controller():
    ours = simulate(make_controller("proposed-actuator", ROBOT, SETTINGS), ROBOT, CIRCLE).metrics
    paper = simulate(make_controller("proposed", ROBOT, SETTINGS), ROBOT, CIRCLE).metrics
    assert ours.index_x == pytest.approx(paper.index_x, rel=0.02)
    assert ours.index_y == pytest.approx(paper.index_y, rel=0.02)


@pytest.mark.parametrize("s", [1.0, 1.5])
def test_the_weights_stay_bounded_over_an_hour(s):
    ctrl = make_controller("proposed-actuator", believed(s), SETTINGS)
    rows = simulate(ctrl, ROBOT, CIRCLE, duration_s=3600.0).rows
    half = len(rows) // 2

    def largest(part, key):
        return max(abs(r[key]) for r in part)

    for key in ("U1", "U2", "U3"):
        first, second = largest(rows[:half], key), largest(rows[half:], key)
        assert math.isfinite(second) and second <= 1.1 * first + 1e-3, key
    exact = emf_weights_exact(believed(s), ROBOT)
    for key, want in zip(("c_v", "c_w"), exact, strict=True):
        assert all(r[key] == pytest.approx(want, rel=0.02) for r in rows[half:]), key


@pytest.mark.parametrize("vc_rate", ["model", "measured"])
def test_n_robots_on_arrays_get_the_commands_of_their_own_scalar_runs(vc_rate):
    gains = replace(SETTINGS.proposed_actuator, vc_rate=vc_rate)
    rng = random.Random(3)
    scalars = [ActuatorNeuronController(ROBOT, SETTINGS.kinematic, gains) for _ in range(3)]
    vector = ActuatorNeuronController(ROBOT, SETTINGS.kinematic, gains)
    vector.reset(3)
    for k in range(30):
        rows = [
            (1.0 + rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), math.pi / 2, rng.uniform(0, 0.002), 0.0)
            for _ in range(3)
        ]
        ref = RefPoint(1.0, 0.05 * k, math.pi / 2, 0.05, 0.05, 0.0, 0.0)
        dt = 0.016 if k else 0.0
        want = [
            c.step(Measurement(k * dt, dt, row[:3], row[3], row[4], ref))
            for c, row in zip(scalars, rows, strict=True)
        ]
        col = [np.array(c) for c in zip(*rows, strict=True)]
        got = vector.step(Measurement(k * dt, dt, tuple(col[:3]), col[3], col[4], ref))
        for i, cmd in enumerate(want):
            assert (got.u_r_V[i], got.u_l_V[i]) == pytest.approx((cmd.u_r_V, cmd.u_l_V), rel=1e-9, abs=1e-9)
            assert float(np.broadcast_to(got.extras["c_v"], (3,))[i]) == pytest.approx(cmd.extras["c_v"])
    assert ARRAY.positive(np.asarray(vector.emf[0]))


@pytest.mark.parametrize(
    ("line", "value", "message"),
    [
        ("vc_rate", '"guess"', "proposed_actuator.vc_rate"),
        ("emf_range", "[1.5, 4.0]", "proposed_actuator.emf_range"),
        ("gamma_emf", "-1.0", "proposed_actuator.gamma_emf"),
    ],
)
def test_a_bad_gain_is_reported_by_its_field(tmp_path, line, value, message):
    text = DEFAULT_SETTINGS.read_text()
    start = text.index("[proposed_actuator]")
    head, tail = text[:start], text[start:]
    lines = [f"{line} = {value}" if ln.startswith(f"{line} =") else ln for ln in tail.splitlines()]
    path = tmp_path / "controller.toml"
    path.write_text(head + "\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=message):
        load_settings(path)


def _full_stack(controller: str, folder: Path) -> tuple[dict, Path]:
    true, wrong, settings = point_files("motor_model_error", 0.7, folder)
    emu = ["--clock", "lockstep", "--plant", "pymunk", "--scenario", "circle", "--robot", str(true)]
    host = ["--trajectory", "circle", "--scenario", "circle", "--controller", controller]
    host += ["--duration", "140", "--robot", str(wrong), "--config", str(settings)]
    out = folder / controller
    return host_on_emulator(out, emu, host, controller)["tracking"], out


def test_on_the_full_stack_with_a_wrong_motor_model_it_beats_the_papers_controller(tmp_path):
    """Firmware in the emulator, host over the pty, lockstep, pymunk plant, the datasheet's KT
    and Kb 0.7 times the true ones: both indices at least 25 % below the paper's controller's,
    and run.mcap's /controller channel carries the learned weights."""
    ours, out = _full_stack("proposed-actuator", tmp_path)
    paper, _ = _full_stack("proposed", tmp_path)
    assert ours["I_x"] <= 0.75 * paper["I_x"] and ours["I_y"] <= 0.75 * paper["I_y"], (ours, paper)
    with (out / "run.mcap").open("rb") as f:
        rows = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/controller"])]
    assert {"U1", "U2", "U3", "c_v", "c_w"} <= set(rows[-1])
    # learned past 1/0.7: on the pymunk plant ĉ also makes up the voltage that the driver's dead
    # zone and the wheels' friction take (about 1.2 V of the 8 V the circle's speed needs)
    assert 1 / 0.7 < rows[-1]["c_v"] < 1.25 / 0.7


def _two_steps(gains: ActuatorNeuronGains):
    """A fresh controller stepped twice from an offset pose on a turning reference: the first step
    (dt 0) and an interval of 16 ms in which the robot moved 0.6 mm and turned 1 mrad."""
    ctrl = ActuatorNeuronController(ROBOT, SETTINGS.kinematic, gains)
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05, 0.01, -0.02)
    pose0, pose1 = (1.05, -0.02, math.pi / 2 + 0.1), (1.05, -0.0194, math.pi / 2 + 0.101)
    first = ctrl.step(Measurement(0.0, 0.0, pose0, 0.0, 0.0, ref))
    second = ctrl.step(Measurement(0.016, 0.016, pose1, 0.0006, 0.001, ref))
    return ctrl, ref, (pose0, pose1), first, second


@pytest.mark.parametrize("vc_rate", ["model", "measured"])
def test_two_steps_of_the_law_by_hand(vc_rate):
    g = replace(SETTINGS.proposed_actuator, vc_rate=vc_rate, gamma_emf=2.0)
    _, ref, (pose0, pose1), first, second = _two_steps(g)
    kin, r, big_r = SETTINGS.kinematic, ROBOT.wheel_radius_m, ROBOT.half_axle_m
    e0, e1 = tracking_error(pose0, ref), tracking_error(pose1, ref)
    vc0, vc1 = kinematic_control(e0, ref, kin), kinematic_control(e1, ref, kin)
    if vc_rate == "model":
        dvc0, dvc1 = kinematic_rate(e0, vc0, ref, kin), kinematic_rate(e1, vc1, ref, kin)
    else:  # nothing measured at the first step; then the change of vc over the interval
        dvc0, dvc1 = (0.0, 0.0), ((vc1[0] - vc0[0]) / 0.016, (vc1[1] - vc0[1]) / 0.016)
    ec = (vc0[0] - 0.0006 / 0.016, vc0[1] - 0.001 / 0.016)
    u = [0.016 * g.gamma[i] * y for i, y in enumerate((dvc0[0] * ec[0], dvc0[1] * ec[1], -dvc0[1] * ec[1]))]
    c = [1.0 + 0.016 * 2.0 * vc0[j] * ec[j] / g.speed_scale[j] ** 2 for j in range(2)]
    decay = math.exp(-g.a * g.k * 0.016)
    psi = [(1.0 - decay) / g.a * x for x in (ec[0], big_r * ec[1])]
    damping = 2.0 * ROBOT.damping / r**2  # (N² KT Kb/Ra) B̄ X, the v channel; R² times it for ω
    force = dvc1[0] * u[0] + c[0] * damping * vc1[0]
    torque = dvc1[1] * (u[1] - u[2]) + c[1] * damping * big_r**2 * vc1[1]
    scale = 0.5 * r / ROBOT.torque_gain
    n_v, n_w = (g.kv_V * math.tanh(g.delta * x) for x in psi)
    assert first.extras["ec1"] == 0.0 and first.extras["ec2"] == 0.0
    assert (first.extras["c_v"], first.extras["c_w"], first.extras["U1"]) == (1.0, 1.0, 0.0)
    assert second.u_r_V == pytest.approx(scale * (force + torque / big_r) + n_v + n_w, rel=1e-12)
    assert second.u_l_V == pytest.approx(scale * (force - torque / big_r) + n_v - n_w, rel=1e-12)
    got = [second.extras[k] for k in ("U1", "U2", "U3", "c_v", "c_w", "psi1", "psi2", "ec1", "ec2")]
    assert got == pytest.approx([*u, *c, *psi, *ec], rel=1e-12, abs=1e-15)
    assert abs(n_v - n_w) > 1e-6 and abs(dvc1[0]) > 1e-6 and abs(dvc1[1]) > 1e-6  # every term at work
    if vc_rate == "model":  # "measured" has nothing to learn from at the first interval
        assert abs(u[0]) > 1e-9 and abs(u[1]) > 1e-9
    else:  # the measured change of vc is learned from at the next interval: a third step shows it
        ctrl, *_ = _two_steps(g)
        t, ds, dth = 0.032, 0.0007, 0.0008
        third = ctrl.step(Measurement(t, 0.016, (1.05, -0.0187, math.pi / 2 + 0.1018), ds, dth, ref))
        ec2 = (vc1[0] - ds / 0.016, vc1[1] - dth / 0.016)
        want = [0.016 * g.gamma[0] * dvc1[0] * ec2[0], 0.016 * g.gamma[1] * dvc1[1] * ec2[1]]
        assert [third.extras["U1"], third.extras["U2"]] == pytest.approx(want, rel=1e-9)
        assert abs(want[0]) > 1e-9 and abs(want[1]) > 1e-9


def test_a_first_step_with_an_interval_neither_learns_nor_measures_an_error():
    ctrl = ActuatorNeuronController(ROBOT, SETTINGS.kinematic, SETTINGS.proposed_actuator)
    ref = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05, 0.01, -0.02)
    cmd = ctrl.step(Measurement(0.016, 0.016, (1.05, -0.02, math.pi / 2 + 0.1), 0.0006, 0.001, ref))
    assert (cmd.extras["ec1"], cmd.extras["ec2"], cmd.extras["U1"], cmd.extras["c_v"]) == (0.0, 0.0, 0.0, 1.0)


def test_an_unknown_vc_rate_is_refused_by_name():
    with pytest.raises(ValueError, match=r"vc_rate must be one of \('model', 'measured'\), got 'guess'"):
        ActuatorNeuronController(
            ROBOT, SETTINGS.kinematic, replace(SETTINGS.proposed_actuator, vc_rate="guess")
        )
