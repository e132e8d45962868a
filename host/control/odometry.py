"""Dead reckoning from the wheel encoders, exactly as in Section 6 of the paper.

Over each sampling interval the wheel angle increments ΔφR, ΔφL give
    Δs = (r/2)(ΔφR + ΔφL),  Δθ = (r/(2R))(ΔφR − ΔφL),  θ̄ = θ(k−1) + Δθ/2,
    x(k) = x(k−1) + Δs cos θ̄,  y(k) = y(k−1) + Δs sin θ̄,  θ(k) = θ(k−1) + Δθ.

Written once for one robot (floats) or N robots (arrays of shape (N,), ops ARRAY).
"""

from __future__ import annotations

import math

from model.elementwise import SCALAR, Ops

Pose = tuple[float, float, float]  # (x_m, y_m, theta_rad)


def wheel_increment_rad(delta_counts, encoder_cpr: int, gear_ratio: float):
    """Wheel angle turned over delta_counts of an encoder with encoder_cpr counts per motor-shaft
    revolution (before the gear)."""
    return delta_counts * 2.0 * math.pi / (encoder_cpr * gear_ratio)


def displacement(dphi_r_rad, dphi_l_rad, wheel_radius_m: float, half_axle_m: float):
    """(Δs_m, Δθ_rad) of the axle midpoint for wheel increments (right, left)."""
    ds = 0.5 * wheel_radius_m * (dphi_r_rad + dphi_l_rad)
    dth = 0.5 * wheel_radius_m / half_axle_m * (dphi_r_rad - dphi_l_rad)
    return ds, dth


def advance(pose, ds_m, dtheta_rad, ops: Ops = SCALAR):
    """The pose after moving Δs along the midpoint heading θ̄ = θ + Δθ/2 and turning Δθ."""
    x, y, th = pose
    mid = th + 0.5 * dtheta_rad
    return (x + ds_m * ops.cos(mid), y + ds_m * ops.sin(mid), th + dtheta_rad)
