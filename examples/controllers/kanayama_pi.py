"""A textbook controller as a plug-in: Kanayama's Lyapunov tracking law for the velocities, a
wheel-speed PI from the encoder increments for the volts.

    python -m host run --port PORT --controller examples/controllers/kanayama_pi.py:make_controller

Kinematic level (Kanayama, Kimura, Miyazaki, Noguchi, ICRA 1990), from the tracking error
e = (e1_m, e2_m, e3_rad) of the reference in the robot's frame:
    vc = vr cos e3 + Kx e1
    ωc = ωr + vr (Ky e2 + Kθ sin e3)
V = (e1² + e2²)/2 + (1 − cos e3)/Ky decreases along it for any positive gains. Linearised on a
reference moving at vr, e2 and e3 obey s² + vr Kθ s + vr² Ky = 0; the gains below follow the
paper's rule Kθ = 2 √Ky (critical damping).

Dynamic level, per wheel: the wheel speeds wanted, ξc = [(vc + R ωc)/r, (vc − R ωc)/r] (rad/s),
turned into volts by the motor's back-EMF constant and a PI on the speed the encoders measured
over the interval that just ended, compared with the command that was in force during it:
    u = N Kb ξc + Kp ε + Ki Σ ε T,   ε = ξc(k−1) − ξ(k)
The sum is frozen while the demand is beyond the supply (conditional integration).

Written with numpy functions only, so the same code steps one robot (floats) or N robots
(arrays of shape (N,)) in the batch engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.control.interface import Command, Measurement


@dataclass(frozen=True)
class KanayamaPiGains:
    # At the circle's vr = 0.05 m/s, Ky = 25 1/m² gives e2, e3 the natural frequency vr √Ky =
    # 0.25 rad/s: the initial offset is worked off in about 4/0.25 = 16 s, an eighth of a lap of
    # the 1 m circle, with the heading correction vr Kθ = 0.5 rad/s per rad far below the wheels'
    # bandwidth. Kθ = 2 √Ky = 10 1/m: critically damped. Kx = 0.5 1/s: e1 is acted on by vc
    # directly, so its time constant (2 s) is set a little faster than e2's.
    kx_1_s: float = 0.5
    ky_1_m2: float = 25.0
    ktheta_1_m: float = 10.0
    # The speed is measured over one period and the command held for the next: a proportional
    # loop gain Kp/(N Kb) near 1 would ring, so a quarter; the integral time Kp/Ki is four periods,
    # slow against the sampling and fast against the reference.
    loop_gain: float = 0.25
    integral_periods: float = 4.0


class KanayamaPi:
    """host/control/interface.py's Controller; encoders only."""

    name = "kanayama-pi"
    needs_velocity = False
    log_fields = ("eps_r", "eps_l", "int_r", "int_l")

    def __init__(self, robot, period_s: float, gains: KanayamaPiGains = KanayamaPiGains()) -> None:
        self.robot = robot
        self.gains = gains
        self.nkb = robot.gear_ratio * robot.kb_V_s_per_rad  # V per rad/s of wheel speed
        self.kp = gains.loop_gain * self.nkb
        self.ki = self.kp / (gains.integral_periods * period_s)
        self.reset()

    def reset(self, robots: int | None = None) -> None:
        zero = 0.0 if robots is None else np.zeros(robots)
        self.integral = [zero, zero]  # Σ ε T per wheel, rad
        self.xi_prev = None  # the wheel speeds commanded at the previous sample, rad/s

    def _wheels(self, v, w):
        r, big_r = self.robot.wheel_radius_m, self.robot.half_axle_m
        return ((v + big_r * w) / r, (v - big_r * w) / r)

    def step(self, m: Measurement) -> Command:
        g, ref = self.gains, m.ref
        x, y, th = m.pose
        dx, dy = ref.x_m - x, ref.y_m - y
        e3 = np.arctan2(np.sin(ref.theta_rad - th), np.cos(ref.theta_rad - th))
        e = (np.cos(th) * dx + np.sin(th) * dy, -np.sin(th) * dx + np.cos(th) * dy, e3)
        vc = ref.v_m_s * np.cos(e3) + g.kx_1_s * e[0]
        wc = ref.omega_rad_s + ref.v_m_s * (g.ky_1_m2 * e[1] + g.ktheta_1_m * np.sin(e3))
        xi_c = self._wheels(vc, wc)
        eps = (0.0, 0.0)
        if self.xi_prev is not None and np.all(np.asarray(m.dt_s) > 0.0):
            xi = self._wheels(m.ds_m / m.dt_s, m.dtheta_rad / m.dt_s)
            eps = (self.xi_prev[0] - xi[0], self.xi_prev[1] - xi[1])
        u = [self.nkb * xi_c[i] + self.kp * eps[i] + self.ki * self.integral[i] for i in range(2)]
        for i in range(2):
            grow = (np.abs(u[i]) < self.robot.supply_V) | (u[i] * eps[i] < 0.0)
            self.integral[i] = self.integral[i] + grow * eps[i] * m.dt_s
        self.xi_prev = xi_c
        extras = dict(zip(self.log_fields, (*eps, *self.integral), strict=True))
        return Command(u[0], u[1], e, (vc, wc), extras)


def make_controller(robot, settings) -> KanayamaPi:
    """The plug-in's factory: robot as the host believes it, settings for the loop's period."""
    return KanayamaPi(robot, settings.loop.period_s)
