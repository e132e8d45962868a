"""The interface every simulated robot implements, and the timeline helpers its plants share.

The emulated MCU drives a plant with the motor terminal voltages its PWM produces and reads the
motor-shaft angles back as encoder counts; nothing else of the plant is visible to the firmware.
A plant owns only its physical time; the emulator owns virtual time and calls step() with it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from typing import Protocol, runtime_checkable

from model.elementwise import SCALAR, Ops
from model.scenario import Load, PayloadEvent, Push, load_totals, push_totals


@runtime_checkable
class Plant(Protocol):
    """A simulated differential-drive robot with two DC-motor drives (right, left)."""

    @property
    def t_s(self) -> float:
        """Plant time in seconds, 0 at construction."""
        ...

    def step(self, dt_s: float, u_r_V: float, u_l_V: float) -> None:
        """Advance by dt_s with the motor terminal voltages (right, left) held constant.

        The voltages are the zero-order hold of the PWM output, within ±supply_V; scenario events
        (payload changes, pushes, wheel loads) that fall inside the interval take effect at their
        own times.
        """
        ...

    def motor_angles_rad(self) -> tuple[float, float]:
        """Cumulative motor-shaft angles (right, left) since t = 0: wheel angle × N, the encoder
        side of the gear; they rise while the wheel turns forward."""
        ...

    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, theta_rad) of the robot's reference point; theta is not wrapped."""
        ...

    def velocity(self) -> tuple[float, float]:
        """(v_m_s, omega_rad_s): for logs and tests only, a real robot has no such sensor."""
        ...


class Timeline:
    """A scenario's timed events as a plant meets them: payload changes (instants), pushes and
    wheel loads (spans). A plant integrates piece by piece, so that nothing changes inside a piece."""

    def __init__(
        self,
        payload: Iterable[PayloadEvent] = (),
        pushes: Iterable[Push] = (),
        edges: Iterable[float] = (),
        loads: Iterable[Load] = (),
    ) -> None:
        """edges: further times at which the plant changes (floor patches, obstacles)."""
        self.payload = sorted(payload, key=lambda e: e.t_s)
        for event in self.payload:
            if not math.isfinite(event.t_s) or event.t_s < 0.0:
                raise ValueError(f"payload event time must be >= 0 s, got {event.t_s!r}")
        self.pushes = tuple(pushes)
        self.loads = tuple(loads)
        push_edges = (e for q in self.pushes for e in (q.t_s, q.t_s + q.duration_s))
        load_edges = (e for q in self.loads for e in (q.t_s, q.until_s) if e < math.inf)
        self.edges = sorted({*edges, *push_edges, *load_edges})
        self._next = 0

    def piece_end(self, t_s: float, t_end_s: float) -> float:
        """Where the piece from t_s towards t_end_s ends: the next payload event, push or load edge."""
        stop = t_end_s
        if self._next < len(self.payload) and self.payload[self._next].t_s < stop:
            stop = self.payload[self._next].t_s
        for edge in self.edges:
            if t_s < edge < stop:
                return edge
        return stop

    def pieces(self, t_s: float, t_end_s: float) -> Iterator[tuple[float, float]]:
        """(start, stop) of the pieces from t_s to t_end_s. The caller integrates each and then
        takes the payload due at its stop, before asking for the next."""
        while True:
            stop = self.piece_end(t_s, t_end_s)
            yield t_s, stop
            if stop >= t_end_s:
                return
            t_s = stop

    def take_payload(self, t_s: float) -> float:
        """Mass added by the events due at t_s that were not taken yet, kg."""
        added = 0.0
        while self._next < len(self.payload) and self.payload[self._next].t_s <= t_s:
            added += self.payload[self._next].added_mass_kg
            self._next += 1
        return added

    def push(self, t_s: float) -> tuple[float, float]:
        """(force_N, torque_Nm) of the pushes acting at t_s."""
        return push_totals(self.pushes, t_s) if self.pushes else (0.0, 0.0)

    def load(self, t_s: float) -> tuple[float, float]:
        """(right_Nm, left_Nm) of the wheel loads acting at t_s."""
        return load_totals(self.loads, t_s) if self.loads else (0.0, 0.0)


def check_step(dt_s: float, u_r_V: float, u_l_V: float, supply_V: float) -> None:
    """Raise ValueError unless dt_s >= 0 and both voltages are within the supply."""
    if not (math.isfinite(dt_s) and dt_s >= 0.0):
        raise ValueError(f"dt_s must be a non-negative number, got {dt_s!r}")
    limit = supply_V * (1.0 + 1e-9)
    if not (-limit <= u_r_V <= limit and -limit <= u_l_V <= limit):
        raise ValueError(f"motor voltages must be within ±{supply_V} V, got ({u_r_V!r}, {u_l_V!r})")


def substeps(span_s: float, max_substep_s: float) -> int:
    """How many equal substeps of at most max_substep_s cover span_s. The tolerance absorbs
    the rounding of t_end − t, which grows with plant time: without it a 1 ms step late in a
    run would take three 0.33 ms substeps instead of two of 0.5 ms."""
    return max(1, math.ceil(span_s / max_substep_s - 1e-6))


def encoder_counts(motor_angle_rad, encoder_cpr: int, ops: Ops = SCALAR):
    """What the MCU reports of a motor shaft at this angle, as the firmware counts it (x1, whole
    counts, encoder_cpr per revolution), 16-bit wrapped as in SAMPLE; one robot or N (ops ARRAY).
    For simulations without the firmware; the emulated MCU counts its own encoder edges."""
    return ops.floor(motor_angle_rad * (encoder_cpr / (2.0 * math.pi))) & 0xFFFF
