"""A policy as a host controller: PolicyController runs any callable from observation to action
(the environments' observation and action, experiments/gym/README.md) wherever a controller
runs, through host.session.ControlSession like the paper's law: the in-process simulation, the
full stack over the wire, the atlas.

From the Measurement of a sample it builds the very observation the environment gives
(experiments.gym.fleet.observation; the wheel increments from the encoders' Δs and Δθ), calls the
policy and returns its two voltages as the command; the host then saturates and quantizes them
as it does any controller's. A policy sees one robot's observation, shape (D,), and returns (2,);
reset for N robots (the batch engine), it sees (N, D) and returns (N, 2).

policy_factory(build) makes the `make_controller(robot, settings)` a plug-in names
(`module:make_controller`); build(robot) returns the policy for the robot the host believes.
This module's own make_controller runs TrackingLaw, a hand-written law, as the example.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from experiments.gym.envs import PERIOD_S
from experiments.gym.fleet import OBS_FIELDS, observation
from host.control.baselines import wheel_speeds
from host.control.interface import Command, Controller, Measurement
from host.control.kinematic import PAPER_KINEMATIC, kinematic_control, tracking_error
from model.elementwise import ARRAY, SCALAR
from model.robot import RobotParams
from model.trajectory import RefPoint

Policy = Callable[[np.ndarray], np.ndarray]
_COLUMN = {name: i for i, name in enumerate(OBS_FIELDS)}


class PolicyController:
    """A Controller (host/control/interface.py) whose voltages are policy(observation)."""

    log_fields: tuple[str, ...] = ()

    def __init__(
        self, policy: Policy, robot: RobotParams, *, true_velocity: bool = False, name: str = "policy"
    ):
        """true_velocity: the policy was trained with the plant's (v, ω) in its observation, so it
        needs Measurement.velocity (simulations only)."""
        self.policy = policy
        self.robot = robot
        self.name = name
        self.needs_velocity = true_velocity
        self.reset()

    def reset(self, robots: int | None = None) -> None:
        self.robots = robots

    def step(self, m: Measurement) -> Command:
        r, big_r = self.robot.wheel_radius_m, self.robot.half_axle_m
        # Δs = r (Δφr + Δφl)/2 and Δθ = r (Δφr − Δφl)/(2R), solved for the wheel increments
        dphi_r = (m.ds_m + big_r * m.dtheta_rad) / r
        dphi_l = (m.ds_m - big_r * m.dtheta_rad) / r
        velocity = m.velocity if self.needs_velocity else None
        obs = observation(m.t_s, dphi_r, dphi_l, m.pose, m.ref, velocity)
        one = self.robots is None
        action = np.asarray(self.policy(obs[0] if one else obs), float)
        want = (2,) if one else (self.robots, 2)
        if action.shape != want:
            raise ValueError(f"policy {self.name!r} returned an action of shape {action.shape}, not {want}")
        ops = SCALAR if one else ARRAY
        e = tracking_error(m.pose, m.ref, ops)
        u_r, u_l = (float(action[0]), float(action[1])) if one else (action[:, 0], action[:, 1])
        nan = math.nan if one else np.full(self.robots, math.nan)
        return Command(u_r, u_l, e, (nan, nan), {})  # a policy has no kinematic command (26)


def policy_factory(
    build: Callable[[RobotParams], Policy], *, true_velocity: bool = False, name: str = "policy"
) -> Callable[..., Controller]:
    """make_controller(robot, settings=None): a PolicyController around build(robot)."""

    def make_controller(robot: RobotParams, settings: object = None) -> Controller:
        return PolicyController(build(robot), robot, true_velocity=true_velocity, name=name)

    return make_controller


class TrackingLaw:
    """A hand-written policy on the observation alone: the kinematic controller (26) on the
    observed error e and (vr, ωr), then per wheel the back-EMF feedforward N Kb ξc plus kp_V_s
    times the wheel-speed error, the speed measured as Δφ over the 16 ms period."""

    def __init__(self, robot: RobotParams, kp_V_s: float = 2.0) -> None:
        self.robot = robot
        self.kp_V_s = kp_V_s  # volts per rad/s of wheel speed, the pi baseline's kp

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        col = {name: obs[..., i] for name, i in _COLUMN.items()}
        e = (col["e1_m"], col["e2_m"], col["e3_rad"])
        zero = np.zeros_like(col["vr_m_s"])
        ref = RefPoint(zero, zero, zero, col["vr_m_s"], col["wr_rad_s"])
        vc = kinematic_control(e, ref, PAPER_KINEMATIC, ARRAY)
        xi_c = wheel_speeds(self.robot, *vc)
        nkb = self.robot.gear_ratio * self.robot.kb_V_s_per_rad
        u = [
            nkb * xi_c[i] + self.kp_V_s * (xi_c[i] - col[k] / PERIOD_S)
            for i, k in enumerate(("dphi_r_rad", "dphi_l_rad"))
        ]
        return np.stack(u, axis=-1).astype(np.float64)


make_controller = policy_factory(TrackingLaw, name="tracking-law")
