"""The kinematic level of the controller: tracking error (25), the kinematic controller (26) of
Kanayama et al., and its time derivative (Remark 3). Pure functions, SI units, written once for
one robot (Python floats, ops SCALAR) or N robots (arrays of shape (N,), ops ARRAY)."""

from __future__ import annotations

from dataclasses import dataclass

from model.elementwise import SCALAR, Ops
from model.trajectory import RefPoint


@dataclass(frozen=True)
class KinematicGains:
    """k1 [1/s], k2 [1/m²], k3 [1/m] of (26); the paper's Section 5 values by default."""

    k1: float = 4.0
    k2: float = 10.0
    k3: float = 6.0


PAPER_KINEMATIC = KinematicGains()  # the paper's k1, k2, k3, the default of every controller


def tracking_error(pose, ref: RefPoint, ops: Ops = SCALAR):
    """(e1_m, e2_m, e3_rad) of (25): the reference's offset in the robot frame. e3 = θr − θ is
    wrapped to within π of 0; the controller uses only its sine and cosine."""
    x, y, th = pose
    c, s = ops.cos(th), ops.sin(th)
    dx, dy = ref.x_m - x, ref.y_m - y
    return (c * dx + s * dy, -s * dx + c * dy, ops.wrap(ref.theta_rad - th))


def kinematic_control(e, ref: RefPoint, gains: KinematicGains, ops: Ops = SCALAR):
    """(vc_m_s, ωc_rad_s) of (26): vc = vr cos e3 + k1 e1, ωc = ωr + k2 vr e2 + k3 vr sin e3."""
    e1, e2, e3 = e
    vr, wr = ref.v_m_s, ref.omega_rad_s
    return (vr * ops.cos(e3) + gains.k1 * e1, wr + gains.k2 * vr * e2 + gains.k3 * vr * ops.sin(e3))


def kinematic_rate(e, vc, ref: RefPoint, gains: KinematicGains, ops: Ops = SCALAR):
    """(vc', ωc') of (26), with the error rates of Remark 3 (d = 0) evaluated at v = vc, ω = ωc:
    e1' = ωc e2 − vc + vr cos e3,  e2' = −ωc e1 + vr sin e3,  e3' = ωr − ωc."""
    e1, e2, e3 = e
    v, w = vc
    vr, wr, dvr, dwr = ref.v_m_s, ref.omega_rad_s, ref.dv_m_s2, ref.domega_rad_s2
    c, s = ops.cos(e3), ops.sin(e3)
    de1 = w * e2 - v + vr * c
    de2 = -w * e1 + vr * s
    de3 = wr - w
    dv = dvr * c - vr * s * de3 + gains.k1 * de1
    dw = dwr + gains.k2 * (dvr * e2 + vr * de2) + gains.k3 * (dvr * s + vr * c * de3)
    return (dv, dw)
