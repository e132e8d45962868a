"""Tyre and caster floor forces, and the chassis' response at the contacts, for the implicit substep.

Normal loads: W = m·9.81 on three points, the caster, whose wheel touches the floor at
L_c = pivot − trail ahead of the axle, carries W·x_g/L_c, each wheel half of the rest.

Tyre (right wheel at body y = −R, left at +R, both along body x). Slips, m/s:
    s_long = r·ω_wheel − (ground speed of the contact point along the wheel)
    s_lat  = −(sideways ground speed of the contact point)
    F0 = (C_long·s_long, C_lat·s_lat),   F = F0 · μN·tanh(|F0|/μN)/|F0|
stiff and linear for small slip, |F| → μ·N (friction circle) for large. μ is the scenario's
floor.mu, or a [[floor.patch]]'s under the contact. [tyre] off: C = rigid_N_s_per_m, no limit.

Caster: pivot at x = +pivot (ahead of the axle), wheel trailing it by e at angle β to the body
axis, massless, swivel damping c_s. The floor's sideways force on its wheel and the swivel
balance each other, e·F = −c_s·β', which with a tyre C_c on the wheel gives
    F = −c_eff·w (saturating at μ·N_c, tanh),  c_eff = C_c·c_s/(c_s + C_c·e²),  β' = −e·F/c_s
where w is the sideways speed of the chassis point under the caster wheel: the wheel turns into
its direction of travel with a time constant ≈ e/speed (0.6 s at 0.05 m/s) and pushes sideways
meanwhile. Rolling resistance −c_rr·N_c·tanh(u/1 mm/s) acts along the caster wheel.

The contact forces are always five: right long, right lat, left long, left lat, caster lat (without
the caster its equation is F = 0). Each has a direction e_k = (ex, ey, z = r × e about the centre
of gravity) and w_k = (ex/m, ey/m, z/I); the mobility over a substep h is h·(e_j·w_k) and the
velocity after the explicit loads alone pred_j = vel_j + h·(e_j·(gx/m, gy/m, gt/I)), each sum
taken in that order; terms that are exactly 1·x or 0·x are written x or left out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from .config import EffectiveParams

GRAVITY_M_S2 = 9.81
# Speed below which the caster's rolling resistance fades out linearly-smoothly (tanh), m/s.
ROLLING_SMOOTHING_M_S = 1e-3

Row = Sequence[float]  # a row of the contact system, or of the mobility


def normal_loads(mass_kg: float, com_x_m: float, caster_contact_x_m: float) -> tuple[float, float]:
    """(caster, each wheel) floor loads in N, the centre of gravity com_x_m and the caster's
    contact caster_contact_x_m ahead of the axle."""
    weight = mass_kg * GRAVITY_M_S2
    caster = weight * max(0.0, com_x_m / caster_contact_x_m)
    return caster, 0.5 * (weight - caster)


def caster_damping(p: EffectiveParams) -> float:
    """c_eff, N·s/m: the swivelling caster's sideways force per unit sideways speed."""
    cs, c_lat, e = p.caster_swivel, p.caster_c_lat, p.caster_trail_m
    return c_lat * cs / (cs + c_lat * e * e)


# --- the tyre ---------------------------------------------------------------------------------------


def tyre_force(
    slip_long_m_s: float, slip_lat_m_s: float, c_long: float, c_lat: float, limit_N: float
) -> tuple[float, float, float, float, float, float]:
    """Contact force of one wheel and its Jacobian: (Fx, Fy, dFx/dsx, dFx/dsy, dFy/dsx, dFy/dsy).

    F = F0·μN·tanh(|F0|/μN)/|F0| with F0 = (c_long·sx, c_lat·sy): linear (stiff) for small slip,
    |F| → μN (limit_N) for large, along F0 (friction circle). Slips in m/s, forces in N.
    """
    ux, uy = c_long * slip_long_m_s, c_lat * slip_lat_m_s
    if limit_N <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    k = math.hypot(ux, uy)
    z = k / limit_N
    if z < 1e-4:
        # series: φ = tanh(z)/z ≈ 1 − z²/3, φ'(k)/k ≈ −2/(3 μN²)
        phi = 1.0 - z * z / 3.0
        g = -2.0 / (3.0 * limit_N * limit_N)
    else:
        th = math.tanh(z)
        phi = th / z
        g = (1.0 - th * th - phi) / (k * k)  # φ'(k)/k, φ'(k) = (sech²z − φ)/k
    gx, gy = g * ux, g * uy
    return (
        phi * ux,
        phi * uy,
        (phi + gx * ux) * c_long,
        gx * uy * c_lat,
        gy * ux * c_long,
        (phi + gy * uy) * c_lat,
    )


def tyre_linearisation(
    slip_long_m_s: float, slip_lat_m_s: float, p: EffectiveParams, limit_N: float
) -> tuple[float, float, float, float, float, float]:
    """The tyre force linearised about the slips, F ≈ b + J·slip: (b_long, b_lat, J_ll, J_lt, J_tl, J_tt).

    Without [tyre] the rigid contact: b = 0, J = diag(c_long, c_lat).
    """
    if not p.tyre_slips:
        return (0.0, 0.0, p.c_long, 0.0, 0.0, p.c_lat)
    s_long, s_lat = slip_long_m_s, slip_lat_m_s
    fx, fy, jxx, jxy, jyx, jyy = tyre_force(s_long, s_lat, p.c_long, p.c_lat, limit_N)
    return (fx - jxx * s_long - jxy * s_lat, fy - jyx * s_long - jyy * s_lat, jxx, jxy, jyx, jyy)


def tyre_rows(
    lin: tuple[float, float, float, float, float, float],
    ma: tuple[float, ...],
    mb: tuple[float, ...],
    q: float,
    pred_a: float,
    pred_b: float,
) -> tuple[list[float], list[float]]:
    """One wheel's two tyre equations as rows [coefficients of the 5 forces..., right-hand side]:
    F = b + J·(slip after the substep), slip = (q − ma·F − pred_a, −mb·F − pred_b), with ma, mb
    the longitudinal and lateral mobility rows (ma including the drive's own compliance). The
    caller adds the 1 of F itself on the diagonal."""
    b_l, b_t, jll, jlt, jtl, jtt = lin
    m0, m1, m2, m3, m4 = ma
    n0, n1, n2, n3, n4 = mb
    row_a = [
        jll * m0 + jlt * n0,
        jll * m1 + jlt * n1,
        jll * m2 + jlt * n2,
        jll * m3 + jlt * n3,
        jll * m4 + jlt * n4,
    ]
    row_b = [
        jtl * m0 + jtt * n0,
        jtl * m1 + jtt * n1,
        jtl * m2 + jtt * n2,
        jtl * m3 + jtt * n3,
        jtl * m4 + jtt * n4,
    ]
    row_a.append(b_l + jll * (q - pred_a) - jlt * pred_b)
    row_b.append(b_t + jtl * (q - pred_a) - jtt * pred_b)
    return row_a, row_b


# --- the chassis at the contacts ----------------------------------------------------------------------


class Mobility(NamedTuple):
    """The chassis' response at the wheel contacts over a substep h, the same while the mass is."""

    # h·(e_j · e_k/(m, m, I)): velocity change along wheel contact direction j per unit force along
    # k, rows and columns right long, right lat, left long, left lat (e = (ex, ey, z = r × e))
    hw: tuple[tuple[float, float, float, float], ...]
    hw_no_caster: tuple[Row, ...]  # hw with a caster column of zeros
    # z/I of the directions right long, right lat (= left lat), left long
    z_over_i: tuple[float, float, float]


def wheel_mobility(h: float, big_r: float, xg: float, inv_m: float, inv_i: float) -> Mobility:
    """The chassis' mobility at the wheel contacts for substep h (R = half axle, x_g = centre of gravity)."""
    rows = ((1.0, 0.0, big_r), (0.0, 1.0, -xg), (1.0, 0.0, -big_r), (0.0, 1.0, -xg))
    weighted = [(ex * inv_m, ey * inv_m, z * inv_i) for ex, ey, z in rows]
    hw = tuple(tuple(h * (ej[0] * wk[0] + ej[1] * wk[1] + ej[2] * wk[2]) for wk in weighted) for ej in rows)
    return Mobility(
        hw=hw,
        hw_no_caster=tuple((*row, 0.0) for row in hw),
        z_over_i=(weighted[0][2], weighted[1][2], weighted[2][2]),
    )


def wheel_contacts(
    h: float, ux: float, uy: float, om: float, accel: tuple[float, float, float], big_r: float, xg: float
) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
    """(vel, pred): the chassis' velocity along the wheel contact directions right long (1, 0, R),
    right lat (0, 1, −x_g), left long (1, 0, −R), left lat (0, 1, −x_g) now, and after h under the
    explicit loads alone, accel = (gx/m, gy/m, gt/I); (ux, uy, om) the chassis' motion in body axes."""
    gw0, gw1, gw2 = accel
    vel_rl, vel_rt, vel_ll = ux + om * big_r, uy - om * xg, ux - om * big_r
    vel_lt = vel_rt
    pred = (
        vel_rl + h * (gw0 + big_r * gw2),
        vel_rt + h * (gw1 - xg * gw2),
        vel_ll + h * (gw0 - big_r * gw2),
        vel_lt + h * (gw1 - xg * gw2),
    )
    return (vel_rl, vel_rt, vel_ll, vel_lt), pred


def ground_speed_after(pred_m_s: float, hw_row: Row, force: list[float]) -> float:
    """A contact point's velocity along its direction after the substep under the forces, m/s."""
    return pred_m_s + sum(hw_row[k] * force[k] for k in range(5))


def clip_to_friction(force: list[float], limits_N: tuple[float, float], caster_limit_N: float) -> None:
    """Clip, in place, each wheel's force to its friction circle and the caster's to its limit:
    the linearisation may overshoot them within a substep."""
    for i in (0, 1):
        f_l, f_t = force[2 * i], force[2 * i + 1]
        mag = math.hypot(f_l, f_t)
        if mag > limits_N[i]:
            force[2 * i], force[2 * i + 1] = f_l * limits_N[i] / mag, f_t * limits_N[i] / mag
    if abs(force[4]) > caster_limit_N:
        force[4] = math.copysign(caster_limit_N, force[4])


def contact_rows(
    tyres: tuple[tuple[float, ...], tuple[float, ...]],
    hw: tuple[Row, ...],
    pred: tuple[float, float, float, float],
    coef: list[tuple[float, float, float, float]],
    massless: list[bool],
    caster_row: Row,
) -> list[Row]:
    """The linear system of the five forces, rows [coefficients..., right-hand side]: the wheels'
    tyre equations with each drive's compliance (coef: DriveTrains.speed_coefficients), F_long = 0
    for a massless free wheel, and the caster's row."""
    hw0, hw1, hw2, hw3 = hw
    p_r, p_l = coef[0][0], coef[1][0]
    ra, rb = tyre_rows(
        tyres[0], (hw0[0] + p_r, hw0[1], hw0[2], hw0[3], hw0[4]), hw1, coef[0][1], pred[0], pred[1]
    )
    la, lb = tyre_rows(
        tyres[1], (hw2[0], hw2[1], hw2[2] + p_l, hw2[3], hw2[4]), hw3, coef[1][1], pred[2], pred[3]
    )
    ra[0] += 1.0
    rb[1] += 1.0
    la[2] += 1.0
    lb[3] += 1.0
    if massless[0]:
        ra = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    if massless[1]:
        la = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    return [ra, rb, la, lb, caster_row]


# --- the caster ---------------------------------------------------------------------------------------

# The caster's equation when it carries no load: F = 0.
NO_CASTER_ROW: Row = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0)


def caster_contact(
    beta_rad: float, p: EffectiveParams, ux: float, uy: float, om: float, xg: float
) -> tuple[float, float, float, float, float, float]:
    """Where the caster wheel, at angle beta_rad to the body axis, touches the floor and how that
    point moves: (cos β, sin β, x_m, y_m, vx_m_s, vy_m_s), body axes from P; (ux, uy, om) is the
    chassis' motion in body axes. A plain tuple: it is made every substep."""
    cb, sb = math.cos(beta_rad), math.sin(beta_rad)
    e = p.caster_trail_m
    pcx, pcy = p.caster_pivot_m - e * cb, -e * sb
    return cb, sb, pcx, pcy, ux - om * pcy, uy + om * (pcx - xg)


def caster_rolling(
    caster: tuple[float, ...], p: EffectiveParams, load_N: float, xg: float
) -> tuple[float, float, float]:
    """The caster's rolling resistance along its wheel (caster: caster_contact's tuple): (fx_N,
    fy_N) in body axes and the torque about the centre of gravity, N·m."""
    cb, sb, pcx, pcy, vcx, vcy = caster
    roll = -p.caster_rolling * load_N * math.tanh((cb * vcx + sb * vcy) / ROLLING_SMOOTHING_M_S)
    return roll * cb, roll * sb, (pcx - xg) * roll * sb - pcy * roll * cb


def caster_equation(
    h: float,
    caster: tuple[float, ...],
    accel: tuple[float, float, float],
    mob: Mobility,
    big_r: float,
    xg: float,
    inv_m: float,
    inv_i: float,
    c_eff: float,
    limit_N: float,
) -> tuple[tuple[float, float, float], tuple[Row, ...], Row]:
    """The caster's sideways contact for substep h (caster: caster_contact's tuple; accel = (gx/m,
    gy/m, gt/I) of the explicit loads): (its direction (−sin β, cos β, z4) in body axes, the four
    wheel rows of the mobility with their caster column, and its equation as a row [coefficients
    of the five forces..., right-hand side]: F = −c_eff·w, tanh-saturated at limit_N and
    linearised about the sideways speed w now)."""
    cb, sb, pcx, pcy, vcx, vcy = caster
    gw0, gw1, gw2 = accel
    ex4, ey4, z4 = -sb, cb, (pcx - xg) * cb + pcy * sb
    vel_c = -sb * vcx + cb * vcy
    pred_c = vel_c + h * (ex4 * gw0 + ey4 * gw1 + z4 * gw2)  # w after the explicit loads alone
    wx4, wy4, wz4 = ex4 * inv_m, ey4 * inv_m, z4 * inv_i
    hw0, hw1, hw2, hw3 = mob.hw
    col1 = h * (wy4 - xg * wz4)  # both lateral directions are (0, 1, −x_g)
    zr, zx, zl = mob.z_over_i
    row1 = h * (ey4 * inv_m + z4 * zx)
    own = (h * (wx4 + z4 * zr), row1, h * (wx4 + z4 * zl), row1, h * (ex4 * wx4 + ey4 * wy4 + z4 * wz4))
    if limit_N > 0.0:
        th_z = math.tanh(-c_eff * vel_c / limit_N)
        k_c = c_eff * (1.0 - th_z * th_z)
        b_c = limit_N * th_z + k_c * vel_c
    else:
        k_c = b_c = 0.0
    return (
        (ex4, ey4, z4),
        ((*hw0, h * (wx4 + big_r * wz4)), (*hw1, col1), (*hw2, h * (wx4 - big_r * wz4)), (*hw3, col1)),
        (k_c * own[0], k_c * own[1], k_c * own[2], k_c * own[3], k_c * own[4] + 1.0, b_c - k_c * pred_c),
    )
