"""Many simulated robots at once, for robustness sweeps: the host's controllers and the
analytic plant (23), each run on numpy arrays of shape (N,) over N robots.

Nothing here restates a law. Per robot it does what experiments.simulate.simulate() does with
the analytic plant, with the very same functions, stepped on arrays: the plant's RK4
(sim_mcu.plant_analytic.rk4, 1 ms substeps) with the scenario's disturbance and payload events,
the encoder counts (sim_mcu.plant.encoder_counts, 16-bit wrapped, count_delta across the wrap),
odometry (host.control.odometry), the controller every period (the registry's controller, reset
for N robots), and its demand saturated and quantized to a duty (host.control.actuator), held for
the period. Each robot has its own mass, inertia, disturbance amplitude, payload and initial pose;
the controllers are given the nominal RobotParams (except computed torque, which knows each
robot's own m and I, as it is the ideal reference). The indices are the paper's, on the true pose
at each sample.

Differences from simulate(), all below the measured 1 % on the indices: a payload event is applied
at the first 1 ms substep boundary at or after its time (exact for the scenarios' whole-ms
times); pushes, floor patches and obstacles are not modelled (refused).

Speed: a robot-step is one 1 ms RK4 substep of one robot (16 per control period); measured by
`python -m experiments.batch`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from host.control.actuator import duty_voltage, to_duty
from host.control.gains import Settings, load_settings
from host.control.interface import Measurement
from host.control.odometry import advance, displacement, wheel_increment_rad
from host.control.registry import CONTROLLERS, make_controller
from model.elementwise import ARRAY
from model.robot import RobotParams
from model.scenario import Scenario
from model.trajectory import reference_at
from protocol.link import count_delta
from sim_mcu.plant import encoder_counts, substeps
from sim_mcu.plant_analytic import motor_angles_rad, rk4

SUBSTEP_S = 1e-3


@dataclass(frozen=True)
class Fleet:
    """The robots of a batch; every array has shape (N,) (initial_pose (N, 3))."""

    mass_kg: np.ndarray
    inertia_kgm2: np.ndarray
    disturbance_amplitude: np.ndarray  # of τ̄d, N and N·m (the scenario's frequency)
    initial_pose: np.ndarray  # x_m, y_m, theta_rad
    payload: tuple[tuple[float, np.ndarray], ...] = ()  # (t_s, added mass per robot, kg)

    @classmethod
    def nominal(cls, robot: RobotParams, scenario: Scenario, n: int = 1) -> Fleet:
        """n copies of the robot as the scenario starts it."""
        one = np.ones(n)
        return cls(
            robot.mass_kg * one,
            robot.inertia_kgm2 * one,
            scenario.disturbance.amplitude * one,
            np.tile(scenario.robot_initial_pose.as_tuple(), (n, 1)),
            tuple((e.t_s, e.added_mass_kg * one) for e in scenario.payload),
        )

    @property
    def size(self) -> int:
        return len(self.mass_kg)


@dataclass
class BatchResult:
    index_x: np.ndarray  # I(xr − x), m, on the true pose
    index_y: np.ndarray  # I(yr − y), m
    max_error_m: np.ndarray  # largest ‖(xr − x, yr − y)‖ over the samples
    samples: int
    robot_steps: int  # N × 1 ms substeps
    elapsed_s: float
    final: dict[str, np.ndarray] = field(default_factory=dict)  # the controller's state at the end

    @property
    def robot_steps_per_s(self) -> float:
        return self.robot_steps / self.elapsed_s


# --- the loop ------------------------------------------------------------------------------------


def _final(name: str, ctrl, last) -> dict[str, np.ndarray]:
    """The controller's state at the end, per robot."""
    if name in ("proposed", "proposed-ec"):
        return {k: last.extras[k] for k in ("U1", "U2", "U3")}
    if name == "mlp":
        return {k: last.extras[k] for k in ("W_norm", "V_norm")}
    if name == "pi":
        return {"int_r": ctrl.integral[0], "int_l": ctrl.integral[1]}
    return {}


def run_batch(
    controller: str,
    robot: RobotParams,
    scenario: Scenario,
    fleet: Fleet | None = None,
    *,
    settings: Settings | None = None,
    duration_s: float | None = None,
    period_s: float = 0.016,
    pwm_max: int = 1023,
) -> BatchResult:
    """Run the named controller (host.control.registry.CONTROLLERS) on every robot of the fleet
    (default: the nominal robot) over the scenario; the reference is the scenario's."""
    if scenario.pushes or scenario.obstacles:
        raise ValueError(
            f"scenario {scenario.name!r} has pushes or obstacles, which the batch does not model"
        )
    fleet = fleet or Fleet.nominal(robot, scenario)
    settings = settings or load_settings()
    n = fleet.size
    mass = np.asarray(fleet.mass_kg, float).copy()
    inertia = np.asarray(fleet.inertia_kgm2, float)
    ctrl = make_controller(controller, robot, settings, true_mass_kg=mass.copy(), true_inertia_kgm2=inertia)
    ctrl.reset(n)
    duration_s = scenario.duration_s if duration_s is None else duration_s
    steps = round(duration_s / period_s)
    nsub = substeps(period_s, SUBSTEP_S)
    h = period_s / nsub

    r, big_r, d = robot.wheel_radius_m, robot.half_axle_m, robot.com_offset_m
    force_per_V = robot.torque_gain / r
    torque_per_V = robot.torque_gain * big_r / r
    damp_v = 2.0 * robot.damping / r**2
    damp_w = 2.0 * robot.damping * big_r**2 / r**2
    wf = scenario.disturbance.frequency_rad_s
    amp = np.asarray(fleet.disturbance_amplitude, float)
    disturbed = bool(wf) and bool(np.any(amp))
    cpr, supply = robot.encoder_cpr, robot.supply_V
    events = sorted(fleet.payload, key=lambda ev: ev[0])

    pose0 = np.asarray(fleet.initial_pose, float)
    x, y, th = (pose0[:, i].copy() for i in range(3))
    th0 = th.copy()
    zero = np.zeros(n)
    s, v, w = zero.copy(), zero.copy(), zero.copy()
    pose = (x.copy(), y.copy(), th.copy())  # odometry

    def counts():
        right, left = motor_angles_rad(robot, s, th, th0)
        return encoder_counts(right, cpr, ARRAY), encoder_counts(left, cpr, ARRAY)

    c_r, c_l = counts()
    sx, sy, emax = zero.copy(), zero.copy(), zero.copy()
    t = 0.0  # summed period by period, as host.session and the plant do
    cmd = None
    start = time.perf_counter()
    for k in range(steps + 1):
        ds = dth = zero
        dt = 0.0
        if k > 0:
            n_r, n_l = counts()
            dphi_r = wheel_increment_rad(count_delta(c_r, n_r), cpr, robot.gear_ratio)
            dphi_l = wheel_increment_rad(count_delta(c_l, n_l), cpr, robot.gear_ratio)
            c_r, c_l = n_r, n_l
            ds, dth = displacement(dphi_r, dphi_l, r, big_r)
            pose = advance(pose, ds, dth, ARRAY)
            dt = period_s
            t += period_s
        ref = reference_at(scenario.reference, t)
        cmd = ctrl.step(Measurement(t, dt, pose, ds, dth, ref, (v, w)))
        u_r = duty_voltage(to_duty(cmd.u_r_V, supply, pwm_max, ARRAY), supply, pwm_max)
        u_l = duty_voltage(to_duty(cmd.u_l_V, supply, pwm_max, ARRAY), supply, pwm_max)
        ex, ey = ref.x_m - x, ref.y_m - y
        sx += ex * ex
        sy += ey * ey
        np.maximum(emax, np.hypot(ex, ey), out=emax)
        if k == steps:
            break
        i = 0
        while i < nsub:  # the period in runs of substeps between payload events
            while events and events[0][0] <= t + i * h + 1e-9:
                mass = mass + events.pop(0)[1]
            j = i + 1
            while j < nsub and not (events and events[0][0] <= t + j * h + 1e-9):
                j += 1
            jr = inertia - mass * d * d
            coefficients = (
                force_per_V * (u_r + u_l) / mass,
                torque_per_V * (u_r - u_l) / jr,
                damp_v / mass,
                damp_w / jr,
                amp / mass,
                amp / jr,
            )
            x, y, th, s, v, w = rk4(
                (x, y, th, s, v, w), coefficients, d, wf, t + i * h, h, j - i, disturbed, ARRAY
            )
            i = j
    elapsed = time.perf_counter() - start
    samples = steps + 1
    return BatchResult(
        np.sqrt(sx / samples),
        np.sqrt(sy / samples),
        emax,
        samples,
        n * steps * nsub,
        elapsed,
        _final(controller, ctrl, cmd),
    )


def main() -> None:
    from model.robot import load_robot
    from model.scenario import load_scenario

    robot = load_robot()
    scenario = load_scenario("circle")
    print("circle, nominal robot, N = 1:")
    for name in CONTROLLERS:
        res = run_batch(name, robot, scenario)
        print(
            f"  {name:16s} I_x {res.index_x[0]:.4f}  I_y {res.index_y[0]:.4f}  max {res.max_error_m[0]:.4f} m"
        )
    print("speed (proposed, 20 s of the circle; a robot-step is one 1 ms plant substep of one robot):")
    for n in (1, 100, 10_000):
        res = run_batch("proposed", robot, scenario, Fleet.nominal(robot, scenario, n), duration_s=20.0)
        print(f"  N = {n:6d}: {res.robot_steps_per_s:.3g} robot-steps/s ({res.elapsed_s:.2f} s)")


if __name__ == "__main__":
    main()
