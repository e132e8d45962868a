"""Reference trajectories: the reference robot (24) of each scenario reference kind, as a pure
function of time.

reference_at(ref, t) gives qr(t) = (xr, yr, θr), vr(t), ωr(t) and their time derivatives vr', ωr',
which the controller's vc' (Remark 3) needs. θr is continuous (not wrapped) except at the
vertices of a polygon, where it jumps by the turn angle, as in the paper's square (Fig. 6).
"""

from __future__ import annotations

import bisect
import math
from functools import cache
from typing import NamedTuple

from model.scenario import CircleReference, FigureEightReference, LineReference, PolygonReference, Reference


class RefPoint(NamedTuple):
    """The reference robot at one instant: pose, velocities and accelerations, SI units."""

    x_m: float
    y_m: float
    theta_rad: float
    v_m_s: float
    omega_rad_s: float
    dv_m_s2: float = 0.0
    domega_rad_s2: float = 0.0  # ωr', rad/s²


def reference_at(ref: Reference, t_s: float) -> RefPoint:
    """The reference robot of ref at time t_s (t_s = 0 is the start pose)."""
    if isinstance(ref, CircleReference):
        return _circle(ref, t_s)
    if isinstance(ref, PolygonReference):
        return _polygon(ref, t_s)
    if isinstance(ref, LineReference):
        s = ref.speed_m_s * t_s
        c, sn = math.cos(ref.heading_rad), math.sin(ref.heading_rad)
        return RefPoint(ref.start_m[0] + s * c, ref.start_m[1] + s * sn, ref.heading_rad, ref.speed_m_s, 0.0)
    if isinstance(ref, FigureEightReference):
        return _figure_eight(ref, t_s)
    raise TypeError(f"not a reference: {ref!r}")


def _circle(ref: CircleReference, t_s: float) -> RefPoint:
    phi = ref.start_angle_rad + ref.omega_rad_s * t_s
    cx, cy = ref.center_m
    return RefPoint(
        cx + ref.radius_m * math.cos(phi),
        cy + ref.radius_m * math.sin(phi),
        phi + ref.sign * math.pi / 2.0,
        ref.speed_m_s,
        ref.omega_rad_s,
    )


@cache
def _polygon_table(ref: PolygonReference) -> tuple[list[float], list[float], float]:
    """Arc length at the start of each edge, the continuous heading of each edge and the heading
    gained over one lap (2π for a counter-clockwise simple polygon)."""
    starts, headings = [], []
    s, heading = 0.0, None
    for (x0, y0), (x1, y1) in ref.edges():
        raw = math.atan2(y1 - y0, x1 - x0)
        heading = raw if heading is None else heading + math.remainder(raw - heading, 2.0 * math.pi)
        starts.append(s)
        headings.append(heading)
        s += math.hypot(x1 - x0, y1 - y0)
    lap_turn = 0.0
    if ref.closed:
        lap_turn = headings[-1] + math.remainder(headings[0] - headings[-1], 2.0 * math.pi) - headings[0]
    return starts, headings, lap_turn


def _polygon(ref: PolygonReference, t_s: float) -> RefPoint:
    starts, headings, lap_turn = _polygon_table(ref)
    edges = ref.edges()
    length = ref.length_m
    s = ref.speed_m_s * max(t_s, 0.0)
    laps = 0
    speed = ref.speed_m_s
    if ref.closed:
        laps, s = divmod(s, length)
    elif s >= length:  # an open path: the reference stops at its last vertex
        (x, y) = edges[-1][1]
        return RefPoint(x, y, headings[-1], 0.0, 0.0)
    i = bisect.bisect_right(starts, s) - 1
    (x0, y0), (x1, y1) = edges[i]
    f = (s - starts[i]) / math.hypot(x1 - x0, y1 - y0)
    return RefPoint(x0 + f * (x1 - x0), y0 + f * (y1 - y0), headings[i] + laps * lap_turn, speed, 0.0)


def _figure_eight(ref: FigureEightReference, t_s: float) -> RefPoint:
    a, w = ref.half_width_m, ref.rate_rad_s
    s1, c1 = math.sin(w * t_s), math.cos(w * t_s)
    s2, c2 = math.sin(2.0 * w * t_s), math.cos(2.0 * w * t_s)
    # derivatives of x = a sin Ωt and y = (a/2) sin 2Ωt, first to third order
    dx, ddx, dddx = a * w * c1, -a * w * w * s1, -a * w**3 * c1
    dy, ddy, dddy = a * w * c2, -2.0 * a * w * w * s2, -4.0 * a * w**3 * c2
    speed2 = dx * dx + dy * dy
    speed = math.sqrt(speed2)
    cross = dx * ddy - dy * ddx
    dot = dx * ddx + dy * ddy
    omega = cross / speed2
    domega = (dx * dddy - dy * dddx) / speed2 - 2.0 * cross * dot / (speed2 * speed2)
    # θr = atan2(ẏ, ẋ) on the continuous branch: over a loop it runs π/4 → −5π/4 (first lobe,
    # clockwise) → π/4 (second lobe, counter-clockwise), so only the far side of the first lobe,
    # where the heading passes −π while ẋ < 0, leaves the principal branch.
    theta = math.atan2(dy, dx)
    if dx < 0.0 and theta > 0.0:
        theta -= 2.0 * math.pi
    cx, cy = ref.center_m
    return RefPoint(cx + a * s1, cy + 0.5 * a * s2, theta, speed, omega, dot / speed, domega)
