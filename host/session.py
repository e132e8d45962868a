"""What the host does with one SAMPLE, wherever it came from: counts → wheel increments →
odometry → reference → controller → saturated, quantized duties, plus the log row and the
tracking metrics. The serial loop (host/run.py) and the in-process simulation
(experiments/simulate.py) both drive this one class, so they run the very same code.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from host.control.actuator import duty_voltage, to_duty
from host.control.interface import Command, Controller, Measurement
from host.control.odometry import Pose, advance, displacement, wheel_increment_rad
from model.robot import RobotParams
from model.scenario import Reference
from model.trajectory import RefPoint, reference_at
from protocol.link import count_delta

# v and w are the encoders' mean velocity over the interval that just ended (0 at the first sample).
CORE_FIELDS = ("t", "x", "y", "theta", "xr", "yr", "thetar", "e1", "e2", "e3", "vc", "wc", "v", "w")
ACTUATOR_FIELDS = ("u_r_demand", "u_l_demand", "u_r", "u_l", "duty_r", "duty_l", "saturated")


def session_fields(controller: Controller) -> tuple[str, ...]:
    """The keys of Step.row for this controller, in the log's column order."""
    return (*CORE_FIELDS, *controller.log_fields, *ACTUATOR_FIELDS)


class Metrics:
    """The paper's index I(·) = sqrt((1/N) Σ ‖·‖²) of xr − x and yr − y, the largest position
    error and the control effort (RMS motor voltage), accumulated sample by sample."""

    def __init__(self) -> None:
        self.n = 0
        self._sx = self._sy = self._su = 0.0
        self.max_position_error_m = 0.0

    def add(self, ref: RefPoint, pose: Pose, u_r_V: float, u_l_V: float) -> None:
        ex, ey = ref.x_m - pose[0], ref.y_m - pose[1]
        self.n += 1
        self._sx += ex * ex
        self._sy += ey * ey
        self._su += 0.5 * (u_r_V * u_r_V + u_l_V * u_l_V)
        self.max_position_error_m = max(self.max_position_error_m, math.hypot(ex, ey))

    def _rms(self, total: float) -> float:
        return math.sqrt(total / self.n) if self.n else math.nan

    @property
    def index_x(self) -> float:
        """I(xr − x), m."""
        return self._rms(self._sx)

    @property
    def index_y(self) -> float:
        """I(yr − y), m."""
        return self._rms(self._sy)

    @property
    def effort_V(self) -> float:
        """RMS motor voltage over both motors and all samples."""
        return self._rms(self._su)

    def as_dict(self) -> dict[str, float]:
        return {
            "samples": self.n,
            "I_x": self.index_x,
            "I_y": self.index_y,
            "max_position_error_m": self.max_position_error_m,
            "effort_rms_V": self.effort_V,
        }


class ControllerFault(ValueError):
    """The controller commanded a voltage that is not a finite number: the run must stop."""


class Step(NamedTuple):
    duty_r: int
    duty_l: int
    u_r_V: float  # the mean voltage the duty gives
    u_l_V: float
    ref: RefPoint
    command: Command
    row: dict[str, float]  # CORE_FIELDS + the controller's log_fields + ACTUATOR_FIELDS


class ControlSession:
    def __init__(
        self,
        controller: Controller,
        robot: RobotParams,
        reference: Reference,
        initial_pose: Pose,
        encoder_cpr: int,
        pwm_max: int,
    ) -> None:
        """initial_pose: where the robot starts, which odometry integrates from; encoder_cpr and
        pwm_max as the MCU reports them in INFO."""
        self.controller = controller
        self.robot = robot
        self.reference = reference
        self.pose: Pose = initial_pose
        self.encoder_cpr = encoder_cpr
        self.pwm_max = pwm_max
        self.t_s = 0.0
        self.metrics = Metrics()
        self.fields = session_fields(controller)
        self._counts: tuple[int, int] | None = None
        self._started = False
        controller.reset()

    def rebase(self) -> None:
        """The counts restart (an MCU reboot): the next sample is a new baseline, and whatever
        the wheels turned in between is lost."""
        self._counts = None

    def step(
        self, count_r: int, count_l: int, elapsed_s: float, velocity: tuple[float, float] | None = None
    ) -> Step:
        """One sample: the counts (wrapping 16-bit, as in SAMPLE) and the time since the previous
        sample (ignored for the first, which is t = 0)."""
        if self._started:
            self.t_s += elapsed_s
        self._started = True
        ds = dth = dt = 0.0
        if self._counts is not None:
            r = self.robot
            dphi_r = wheel_increment_rad(
                count_delta(self._counts[0], count_r), self.encoder_cpr, r.gear_ratio
            )
            dphi_l = wheel_increment_rad(
                count_delta(self._counts[1], count_l), self.encoder_cpr, r.gear_ratio
            )
            ds, dth = displacement(dphi_r, dphi_l, r.wheel_radius_m, r.half_axle_m)
            self.pose = advance(self.pose, ds, dth)
            dt = elapsed_s
        self._counts = (count_r, count_l)

        ref = reference_at(self.reference, self.t_s)
        try:  # whatever a (plug-in) controller does wrong stops the run as a NaN does, named
            cmd = self.controller.step(Measurement(self.t_s, dt, self.pose, ds, dth, ref, velocity))
            finite = math.isfinite(cmd.u_r_V) and math.isfinite(cmd.u_l_V)
        except Exception as exc:  # noqa: BLE001 - shown in one line, the motors then stopped
            text = str(exc).strip().splitlines()
            raise self._fault(f"raised {type(exc).__name__}{': ' + text[0] if text else ''}") from exc
        if not finite:
            raise self._fault(f"commanded u_r {cmd.u_r_V!r} V, u_l {cmd.u_l_V!r} V")
        supply = self.robot.supply_V
        duty_r = to_duty(cmd.u_r_V, supply, self.pwm_max)
        duty_l = to_duty(cmd.u_l_V, supply, self.pwm_max)
        u_r = duty_voltage(duty_r, supply, self.pwm_max)
        u_l = duty_voltage(duty_l, supply, self.pwm_max)
        self.metrics.add(ref, self.pose, u_r, u_l)

        x, y, th = self.pose
        v, w = (ds / dt, dth / dt) if dt > 0.0 else (0.0, 0.0)
        (e1, e2, e3), (vc, wc) = cmd.e, cmd.vc
        # keys: CORE_FIELDS, the controller's log_fields, ACTUATOR_FIELDS (a test holds them equal)
        row = {"t": self.t_s, "x": x, "y": y, "theta": th, "xr": ref.x_m, "yr": ref.y_m,
               "thetar": ref.theta_rad, "e1": e1, "e2": e2, "e3": e3, "vc": vc, "wc": wc, "v": v, "w": w,
               **cmd.extras,
               "u_r_demand": cmd.u_r_V, "u_l_demand": cmd.u_l_V, "u_r": u_r, "u_l": u_l,
               "duty_r": duty_r, "duty_l": duty_l,
               "saturated": int(max(abs(cmd.u_r_V), abs(cmd.u_l_V)) > supply)}  # fmt: skip
        return Step(duty_r, duty_l, u_r, u_l, ref, cmd, row)

    def _fault(self, what: str) -> ControllerFault:
        """The fault of this sample's step, named by its sample and run time (built off the
        16 ms path: only when a step went wrong)."""
        return ControllerFault(
            f"controller {self.controller.name!r} {what} at sample {self.metrics.n} (t = {self.t_s:.3f} s)"
        )
