"""The batch engine's conditions (experiments.batch.Conditions) do what they say: a command
delay as the scalar simulation's, lost SAMPLEs that leave the controller alone and let the
watchdog stop the motors, friction and a dead zone that hold a wheel still, controllers sharing
a pass exactly as alone, and a per-robot reference speed as the scaled scenario."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from experiments.batch import Conditions, Fleet, run_batch
from experiments.simulate import simulate
from host.control.gains import load_settings
from host.control.registry import make_controller
from model.robot import load_robot
from model.scenario import Disturbance, load_scenario

ROBOT = load_robot()
CIRCLE = load_scenario("circle")
CALM = replace(CIRCLE, disturbance=Disturbance())  # no τ̄d pushing a standing robot
SETTINGS = load_settings()


def test_half_a_period_of_command_delay_matches_the_scalar_simulation():
    got = run_batch("proposed", ROBOT, CIRCLE, duration_s=20.0, conditions=Conditions(command_delay_s=0.008))
    want = simulate(
        make_controller("proposed", ROBOT, SETTINGS), ROBOT, CIRCLE, duration_s=20.0, command_delay_s=0.008
    )
    assert (got.index_x[0], got.index_y[0]) == pytest.approx(
        (want.metrics.index_x, want.metrics.index_y), rel=1e-9
    )
    nominal = run_batch("proposed", ROBOT, CIRCLE, duration_s=20.0)
    assert got.index_x[0] != nominal.index_x[0]  # the delay did act


@pytest.mark.parametrize("name", ["proposed", "mlp"])
def test_a_robot_whose_samples_are_all_lost_keeps_its_controller_state_and_is_stopped_by_the_watchdog(name):
    fleet = Fleet.nominal(ROBOT, CALM, 2)
    res = run_batch(
        name, ROBOT, CALM, fleet, duration_s=5.0, conditions=Conditions(sample_loss=np.array([0.0, 1.0]))
    )
    assert res.weights_norm[1] == 0.0  # Û(0) = 0 and W(0) = 0: nothing was learnt from no sample
    assert res.weights_norm[0] > 0.0
    assert np.abs(res.velocity_end[:, 1]).max() < 1e-9  # the watchdog zeroed the drive long ago
    assert np.abs(res.velocity_end[0, 0]) > 0.01  # the other robot drives on


def test_friction_or_a_dead_zone_beyond_the_supply_holds_the_robot_still():
    fleet = Fleet.nominal(ROBOT, CALM, 3)
    stall_Nm = ROBOT.torque_gain * ROBOT.supply_V  # the torque the supply gives a standing wheel
    cond = Conditions(
        coulomb_Nm=np.array([0.0, 1.01 * stall_Nm, 0.0]), dead_zone_V=np.array([0.0, 0.0, 24.0])
    )
    res = run_batch("proposed", ROBOT, CALM, fleet, duration_s=3.0, conditions=cond)
    assert np.all(res.velocity_end[:, 1:] == 0.0)  # never moved, not a back-and-forth creep
    assert abs(res.velocity_end[0, 0]) > 0.01


def test_a_coulomb_torque_below_the_stall_leaves_a_wheel_standing_when_the_drive_is_less():
    """Friction opposes the motion of a turning wheel and at most cancels the drive of a standing
    one: with a friction of half the stall torque the robot tracks, and it does not reverse."""
    fleet = Fleet.nominal(ROBOT, CIRCLE, 2)
    cond = Conditions(coulomb_Nm=np.array([0.0, 0.5 * ROBOT.torque_gain * ROBOT.supply_V]))
    res = run_batch("proposed", ROBOT, CIRCLE, fleet, duration_s=20.0, conditions=cond)
    assert not res.diverged.any()
    assert res.velocity_end[0, 1] > 0.0  # still running forward


def test_controllers_sharing_a_pass_get_exactly_what_each_gets_alone():
    fleet = Fleet.nominal(ROBOT, CIRCLE, 2)
    together = run_batch(["proposed", "pi"], ROBOT, CIRCLE, fleet, duration_s=5.0)
    alone = [run_batch(name, ROBOT, CIRCLE, duration_s=5.0) for name in ("proposed", "pi")]
    assert list(together.index_x) == [a.index_x[0] for a in alone]
    assert list(together.index_y) == [a.index_y[0] for a in alone]


def test_a_per_robot_reference_speed_runs_as_the_scaled_circle():
    fleet = Fleet.nominal(ROBOT, CIRCLE, 2)
    both = run_batch(
        "proposed",
        ROBOT,
        CIRCLE,
        fleet,
        duration_s=5.0,
        conditions=Conditions(reference_speed_scale=np.array([1.0, 2.0])),
    )
    faster = replace(CIRCLE, reference=replace(CIRCLE.reference, speed_m_s=2.0 * CIRCLE.reference.speed_m_s))
    want = run_batch("proposed", ROBOT, faster, duration_s=5.0)
    assert both.index_x[1] == want.index_x[0] and both.index_y[1] == want.index_y[0]
    assert both.index_x[0] != both.index_x[1]
