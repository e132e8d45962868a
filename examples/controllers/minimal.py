"""The least a controller needs, written against host/control/interface.py's contract alone:

    python -m host run --port PORT --controller examples/controllers/minimal.py:make_controller

Velocities: the reference's own, corrected in proportion to the tracking error; volts: the
wheel speeds those velocities need times the motor's back-EMF constant (what keeps a free wheel
at that speed), nothing else. One robot at a time (batch = False): the batch engine runs a copy
per robot.
"""

from __future__ import annotations

import math

from host.control.interface import Command, Measurement

# The reference's offset in the robot's frame, e = (along, across, heading), decays as
# e1' = −K_ALONG e1 and, linearised at speed vr, s² + K_HEADING s + K_ACROSS vr = 0 for (e2, e3):
# critically damped at the circle's vr = 0.05 m/s with K_HEADING = 1 rad/s per rad.
K_ALONG = 1.0  # 1/s
K_HEADING = 1.0  # 1/s
K_ACROSS = K_HEADING**2 / (4 * 0.05)  # rad/s per m


class Minimal:
    name = "minimal"
    log_fields: tuple[str, ...] = ()
    needs_velocity = False
    batch = False  # steps one robot on floats

    def __init__(self, robot) -> None:
        self.robot = robot

    def reset(self, robots: int | None = None) -> None:
        if robots is not None:
            raise ValueError("one robot at a time")

    def step(self, m: Measurement) -> Command:
        x, y, th = m.pose
        dx, dy = m.ref.x_m - x, m.ref.y_m - y
        e1 = math.cos(th) * dx + math.sin(th) * dy
        e2 = -math.sin(th) * dx + math.cos(th) * dy
        e3 = math.atan2(math.sin(m.ref.theta_rad - th), math.cos(m.ref.theta_rad - th))
        v = m.ref.v_m_s + K_ALONG * e1
        w = m.ref.omega_rad_s + K_ACROSS * e2 + K_HEADING * e3
        r = self.robot
        volts_per_wheel_rad_s = r.gear_ratio * r.kb_V_s_per_rad
        u_r = volts_per_wheel_rad_s * (v + r.half_axle_m * w) / r.wheel_radius_m
        u_l = volts_per_wheel_rad_s * (v - r.half_axle_m * w) / r.wheel_radius_m
        return Command(u_r, u_l, (e1, e2, e3), (v, w), {})


def make_controller(robot, settings) -> Minimal:
    return Minimal(robot)
