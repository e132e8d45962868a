"""Two controllers that are wrong on purpose, for the atlas's judgement (tests/test_metrics.py):
each tracks with a simple kinematic law (examples/controllers/minimal.py's gains), then

- bang_bang: drives each wheel at ±supply by the sign of its speed error, a relay loop that
  limit-cycles;
- heading_bias: believes its heading 0.05 rad off the odometry's, as a misaligned gyro would;
- full_ahead: ignores it all and drives both motors at the supply voltage.

Named as plug-ins: tests/controllers/misbehaving.py:bang_bang, ...:heading_bias, ...:full_ahead.
"""

from __future__ import annotations

import math

from host.control.interface import Command, Measurement

K_ALONG, K_HEADING = 1.0, 1.0  # 1/s
K_ACROSS = K_HEADING**2 / (4 * 0.05)  # rad/s per m
HEADING_BIAS_RAD = 0.05


class _Tracker:
    log_fields: tuple[str, ...] = ()
    needs_velocity = False
    batch = False
    bias_rad = 0.0

    def __init__(self, robot) -> None:
        self.robot = robot

    def reset(self, robots: int | None = None) -> None:
        if robots is not None:
            raise ValueError("one robot at a time")

    def velocities(self, m: Measurement) -> tuple[tuple[float, float, float], float, float]:
        x, y, th = m.pose
        th += self.bias_rad
        dx, dy = m.ref.x_m - x, m.ref.y_m - y
        e1 = math.cos(th) * dx + math.sin(th) * dy
        e2 = -math.sin(th) * dx + math.cos(th) * dy
        e3 = math.remainder(m.ref.theta_rad - th, 2.0 * math.pi)
        return (e1, e2, e3), m.ref.v_m_s + K_ALONG * e1, m.ref.omega_rad_s + K_ACROSS * e2 + K_HEADING * e3

    def rims(self, v: float, w: float) -> tuple[float, float]:
        big_r = self.robot.half_axle_m
        return v + big_r * w, v - big_r * w


class BangBang(_Tracker):
    name = "bang-bang"

    def step(self, m: Measurement) -> Command:
        e, v, w = self.velocities(m)
        want = self.rims(v, w)
        seen = self.rims(m.ds_m / m.dt_s, m.dtheta_rad / m.dt_s) if m.dt_s > 0.0 else (0.0, 0.0)
        u = [math.copysign(self.robot.supply_V, a - b) for a, b in zip(want, seen, strict=True)]
        return Command(u[0], u[1], e, (v, w), {})


class HeadingBias(_Tracker):
    name = "heading-bias"
    bias_rad = HEADING_BIAS_RAD

    def step(self, m: Measurement) -> Command:
        e, v, w = self.velocities(m)
        r = self.robot
        per_rim = r.gear_ratio * r.kb_V_s_per_rad / r.wheel_radius_m  # volts per m/s of rim speed
        u_r, u_l = (per_rim * s for s in self.rims(v, w))
        return Command(u_r, u_l, e, (v, w), {})


def bang_bang(robot, settings):
    return BangBang(robot)


def heading_bias(robot, settings):
    return HeadingBias(robot)


class FullAhead(_Tracker):
    """Both motors at the supply voltage whatever happens: the robot drives off and diverges."""

    name = "full-ahead"

    def step(self, m: Measurement) -> Command:
        e, v, w = self.velocities(m)
        return Command(self.robot.supply_V, self.robot.supply_V, e, (v, w), {})


def full_ahead(robot, settings):
    return FullAhead(robot)
