"""The two drive trains: dead zone and saturation, motor, friction, gear backlash and the tooth impact.

Per wheel, in wheel units (motor angle/N; rotor inertia reflected J_R = N²·J_rotor):
    u_eff = sign(u_s)·max(0, |u_s| − u_dead),  u_s = clamp(u, ±limit_V)      dead zone, saturation
    motor torque at the wheel = (N·KT/Ra)·u_eff − (N²·KT·Kb/Ra)·ω_motor        (21), no inductance
    friction (motor side): −τ_c·sign(ω_motor) (exact stick: |torque| <= τ_c holds it at rest)
                           − b_v·ω_motor
    gear closed (teeth in contact, or no backlash): (J_R + J_w)·ω' = motor torque + friction − r·F_long
    gear open (|motor angle/N − wheel angle| < backlash/2): J_R·ω_motor' = motor torque + friction,
                                                           J_w·ω_wheel' = −r·F_long
The teeth part when the torque through them would pull, and meet in a plastic impact (the two
inertias then share one speed, momentum kept). The encoder is on the motor shaft, so after a
reversal the motor angle moves while the wheel waits for the dead band. Each equation is
implicit Euler over the substep h; the plant solves the closed-gear and free-wheel ones together
with the tyres (speed_coefficients), then respond checks the guessed modes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from model.robot import RobotParams

from .config import EffectiveParams

# Each drive's wheel speed as the solve sees it, ω = (A − r·F_long)/K: (r²/K, r·A/K, K, A);
# all 0 for a drive stuck by friction (ω = 0) and for a massless free wheel (F_long = 0).
Coefficients = tuple[float, float, float, float]
_HELD: Coefficients = (0.0, 0.0, 0.0, 0.0)


def drive_torque(u_V: float, p: EffectiveParams, robot: RobotParams) -> float:
    """Wheel torque at standstill, N·KT·u_eff/Ra, N·m, after saturation and dead zone."""
    u = max(-p.limit_V, min(p.limit_V, u_V))
    mag = abs(u) - p.dead_V
    if mag <= 0.0:
        return 0.0
    return robot.torque_gain * math.copysign(mag, u)


class Stiffness(NamedTuple):
    """The drives' implicit-Euler stiffnesses over a substep h, N·m·s/rad."""

    engaged: float  # (J_R + J_w)/h + damping: a closed gear
    wheel: float  # J_w/h: a wheel alone in the dead band
    motor: float  # J_R/h + damping: a motor alone in the dead band


def stiffness(h: float, p: EffectiveParams, robot: RobotParams) -> Stiffness:
    """The drives' stiffnesses for substep h; damping is the back-EMF's and the viscous friction's."""
    damp = robot.damping + p.viscous_Nms_per_rad
    return Stiffness(
        engaged=(p.rotor_at_wheel_kgm2 + p.wheel_kgm2) / h + damp,
        wheel=p.wheel_kgm2 / h,
        motor=p.rotor_at_wheel_kgm2 / h + damp,
    )


class DriveTrains:
    """Both drives' state (index 0 right, 1 left), in wheel units (motor angle / N)."""

    def __init__(self, p: EffectiveParams, wheel_radius_m: float) -> None:
        self.w = [0.0, 0.0]  # wheel speed, rad/s
        self.wm = [0.0, 0.0]  # motor speed / N
        self.th_w = [0.0, 0.0]  # wheel angle, rad
        self.phi_m = [0.0, 0.0]  # motor angle / N, rad
        # gear: +1 / −1 teeth in contact driving forward / backward, 0 open (in the dead band);
        # with no backlash the gear is rigid and side stays 0 with engaged True.
        self.engaged = [p.backlash_rad == 0.0] * 2
        # which wheels turn freely with no inertia (gear open, no wheel inertia): F_long = 0
        self.massless = [not engaged and p.wheel_kgm2 == 0.0 for engaged in self.engaged]
        self.side = [0, 0]
        self.sigma = [0, 0]  # sign of the drive's friction while engaged; 0 = stuck (Coulomb)
        self._r = wheel_radius_m
        self._jr = p.rotor_at_wheel_kgm2
        self._jw = p.wheel_kgm2
        self._je = p.rotor_at_wheel_kgm2 + p.wheel_kgm2
        self._tau_c = p.coulomb_Nm
        self._half_gap = 0.5 * p.backlash_rad

    def speed_coefficients(self, h: float, drive: tuple[float, float], k: Stiffness) -> list[Coefficients]:
        """Each drive's implicit-Euler wheel speed in the modes guessed (drive: the torques of
        drive_torque), i.e. rim slip = r·A/K − r²/K·F_long − ground speed."""
        engaged, sigma, w_now = self.engaged, self.sigma, self.w
        jw, tau_c, r = self._jw, self._tau_c, self._r
        coef = []
        for i in (0, 1):
            if engaged[i]:
                if tau_c > 0.0 and sigma[i] == 0:
                    coef.append(_HELD)  # stuck: wheel speed 0
                    continue
                k_i = k.engaged
                a_i = self._je * w_now[i] / h + drive[i] - tau_c * sigma[i]
            elif jw > 0.0:
                k_i = k.wheel
                a_i = jw * w_now[i] / h
            else:
                coef.append(_HELD)  # massless free wheel: F_long = 0
                continue
            coef.append((r * r / k_i, r * a_i / k_i, k_i, a_i))
        return coef

    def respond(
        self, h: float, drive: tuple[float, float], coef: list[Coefficients], force: list[float]
    ) -> tuple[list[float], bool]:
        """The wheel speeds after the substep under the solve's forces (coef: speed_coefficients;
        0 for a stuck drive and a massless free wheel), rad/s, and whether the guessed modes
        (stuck / sliding, gear closed / open) held; those that failed are revised for the next pass."""
        engaged, sigma, side, w_now = self.engaged, self.sigma, self.side, self.w
        jw, tau_c, r = self._jw, self._tau_c, self._r
        (_, _, k_r, a_r), (_, _, k_l, a_l) = coef
        w_new = [(a_r - r * force[0]) / k_r if k_r else 0.0, (a_l - r * force[2]) / k_l if k_l else 0.0]
        consistent = True
        for i in (0, 1):
            if not engaged[i]:
                continue
            f_l = force[2 * i]
            if tau_c > 0.0:
                if sigma[i] == 0:
                    need = self._je * w_now[i] / h + drive[i] - r * f_l  # torque friction must hold
                    if abs(need) > tau_c:
                        sigma[i] = 1 if need > 0.0 else -1
                        consistent = False
                elif w_new[i] * sigma[i] < 0.0:
                    sigma[i] = 0
                    consistent = False
            if side[i]:
                gear_torque = jw * (w_new[i] - w_now[i]) / h + r * f_l
                if gear_torque * side[i] < 0.0:  # the teeth would pull: they part
                    engaged[i] = False
                    self.massless[i] = jw == 0.0
                    side[i] = 0
                    consistent = False
        return w_new, consistent

    def advance(self, h: float, w_new: list[float], drive: tuple[float, float], k: Stiffness) -> None:
        """Take the solve's wheel speeds and move both drives on by h: a closed gear turns the
        motor with its wheel, an open one lets the motor run alone until the teeth meet."""
        tau_c = self._tau_c
        for i in (0, 1):
            w_i = w_new[i]
            self.w[i] = w_i
            self.th_w[i] += h * w_i
            if self.engaged[i]:
                self.wm[i] = w_i
                self.phi_m[i] += h * w_i
                continue
            # the motor alone in the dead band: implicit Euler, exact Coulomb stick
            a_m = self._jr * self.wm[i] / h + drive[i]
            if a_m > tau_c:
                wm = (a_m - tau_c) / k.motor
            elif a_m < -tau_c:
                wm = (a_m + tau_c) / k.motor
            else:
                wm = 0.0
            self.wm[i] = wm
            self.phi_m[i] += h * wm
            gap = self.phi_m[i] - self.th_w[i]
            if abs(gap) >= self._half_gap:
                self._teeth_meet(i, 1 if gap > 0.0 else -1)

    def _teeth_meet(self, i: int, side_i: int) -> None:
        """A plastic impact of drive i's teeth on side side_i: the two inertias then share one speed."""
        jr, jw = self._jr, self._jw
        self.th_w[i] = self.phi_m[i] - side_i * self._half_gap
        total = jr + jw
        common = (jr * self.wm[i] + jw * self.w[i]) / total if total > 0.0 else self.w[i]
        self.w[i] = self.wm[i] = common
        self.engaged[i] = True
        self.massless[i] = False
        self.side[i] = side_i
        self.sigma[i] = (common > 0.0) - (common < 0.0)
