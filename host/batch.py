"""Many simulated robots at once: the analytic plant (23) and the host's control loop, vectorised
with numpy over N robots (arrays of shape (N,)), for robustness sweeps.

Per robot it does what host.simulate.simulate() does with the analytic plant: RK4 with 1 ms
substeps (sim_mcu/plant_analytic.py's equations), the scenario's disturbance and payload events,
x1 encoder counts of the motor shafts (encoder_ppr counts per motor turn, gear N), odometry from
the count increments (host/odometry.py), the controller every period (16 ms), and its demand
saturated at ±supply and quantized to a duty of ±pwm_max, held for the period. Each robot has its
own mass, inertia, disturbance amplitude, payload and initial pose; the controllers are given the
nominal RobotParams (except computed torque, which knows each robot's own m and I, as it is
the ideal reference). The indices are the paper's, on the true pose at each sample.

Differences from simulate(), all below the measured 1 % on the indices: a payload event is applied
at the first 1 ms substep boundary at or after its time (exact for the scenarios' whole-ms
times); pushes, floor patches and obstacles are not modelled (refused).

The control laws: the MLP, PI and computed-torque laws are the very functions of host/mlp.py and
host/baselines.py (written for arrays); the kinematic controller (26) and the proposed controller
(host/neuron.py, scalar code) are restated here for arrays, and tests/test_baselines.py checks
that each agrees with the scalar code step by step.

Speed: a robot-step is one 1 ms RK4 substep of one robot (16 per control period); measured by
`python -m host.batch`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from sim_mcu.plant import substeps

from .actuator import back_emf_torque, voltages_for
from .baselines import computed_torque, pi_voltages, wheel_speeds
from .controllers import CONTROLLERS
from .gains import Settings, load_settings
from .kinematic import KinematicGains
from .mlp import generalised_torque, hidden_layer, initial_weights, network_input, tune
from .neuron import NeuronGains
from .params import RobotParams, Scenario
from .trajectory import RefPoint, reference_at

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


@dataclass(frozen=True)
class Sample:
    """What a batch controller sees at one sample: as host.controller.Measurement, per robot."""

    dt_s: float
    x: np.ndarray  # odometry pose
    y: np.ndarray
    th: np.ndarray
    ds: np.ndarray  # encoder displacement over the interval
    dth: np.ndarray
    ref: RefPoint
    v: np.ndarray  # true velocity
    w: np.ndarray


# --- the kinematic level (26) for arrays (host/kinematic.py restated) ----------------------------


def tracking_error(x, y, th, ref: RefPoint):
    """(e1, e2, e3) of (25); e3 wrapped to [−π, π)."""
    c, s = np.cos(th), np.sin(th)
    dx, dy = ref.x_m - x, ref.y_m - y
    return (c * dx + s * dy, -s * dx + c * dy, np.mod(ref.theta_rad - th + math.pi, 2.0 * math.pi) - math.pi)


def kinematic_control(e, ref: RefPoint, g: KinematicGains):
    """(vc, ωc) of (26)."""
    vr = ref.v_m_s
    return (vr * np.cos(e[2]) + g.k1 * e[0], ref.omega_rad_s + g.k2 * vr * e[1] + g.k3 * vr * np.sin(e[2]))


def kinematic_rate(e, vc, ref: RefPoint, g: KinematicGains):
    """(vc', ωc') as host.kinematic.kinematic_rate (Remark 3, d = 0, at v = vc)."""
    vr, dvr = ref.v_m_s, ref.dv_m_s2
    c, s = np.cos(e[2]), np.sin(e[2])
    de1 = vc[1] * e[1] - vc[0] + vr * c
    de2 = -vc[1] * e[0] + vr * s
    de3 = ref.omega_rad_s - vc[1]
    dv = dvr * c - vr * s * de3 + g.k1 * de1
    dw = ref.domega_rad_s3 + g.k2 * (dvr * e[1] + vr * de2) + g.k3 * (dvr * s + vr * c * de3)
    return (dv, dw)


# --- batch controllers: reset(n) and step(Sample) -> (u_r, u_l) demands --------------------------


class BatchProposed:
    """host.neuron.NeuronController for arrays (same discrete form; see its docstring)."""

    def __init__(self, robot: RobotParams, kin: KinematicGains, gains: NeuronGains, filter_input: str):
        self.robot, self.kin, self.gains, self.filter_input = robot, kin, gains, filter_input

    def reset(self, n: int) -> None:
        self.weights = np.tile(np.asarray(self.gains.initial_weights, float)[:, None], (1, n))
        self.psi = np.zeros((2, n))
        self.vc_prev = None
        self.dvc_prev = (np.zeros(n), np.zeros(n))

    def step(self, m: Sample):
        g = self.gains
        e = tracking_error(m.x, m.y, m.th, m.ref)
        vc = kinematic_control(e, m.ref, self.kin)
        dvc = kinematic_rate(e, vc, m.ref, self.kin)
        ec = (0.0 * vc[0], 0.0 * vc[1])
        if self.vc_prev is not None and m.dt_s > 0.0:
            ec = (self.vc_prev[0] - m.ds / m.dt_s, self.vc_prev[1] - m.dth / m.dt_s)
            dv, dw = self.dvc_prev
            yt_ec = np.stack([dv * ec[0], dw * ec[1], -dw * ec[1]])
            norm = np.hypot(*ec)
            gamma = np.asarray(g.gamma)[:, None]
            self.weights = self.weights + m.dt_s * gamma * (yt_ec - g.kappa * norm * self.weights)
        drive = vc if self.filter_input == "vc" else ec
        decay = math.exp(-g.a * g.k * m.dt_s)
        self.psi = self.psi * decay + (1.0 - decay) / g.a * np.stack(drive)
        u1, u2, u3 = self.weights
        emf_f, emf_t = back_emf_torque(self.robot, *vc)
        force = dvc[0] * u1 + emf_f + g.kv * np.tanh(g.delta * self.psi[0])
        torque = dvc[1] * (u2 - u3) + emf_t + g.kv * np.tanh(g.delta * self.psi[1])
        self.vc_prev, self.dvc_prev = vc, dvc
        return voltages_for(self.robot, force, torque)

    def final(self) -> dict[str, np.ndarray]:
        return {"U1": self.weights[0], "U2": self.weights[1], "U3": self.weights[2]}


class BatchMLP:
    """host.mlp.MLPController for arrays (the same functions)."""

    def __init__(self, robot: RobotParams, kin: KinematicGains, gains):
        self.robot, self.kin, self.gains = robot, kin, gains

    def reset(self, n: int) -> None:
        self.W, self.V = initial_weights(self.gains, n)

    def step(self, m: Sample):
        e = tracking_error(m.x, m.y, m.th, m.ref)
        vc = kinematic_control(e, m.ref, self.kin)
        dvc = kinematic_rate(e, vc, m.ref, self.kin)
        ec = np.stack([vc[0] - m.v, vc[1] - m.w], axis=-1)
        x = network_input(self.gains, vc, dvc, (m.v, m.w))
        z, sig, dsig = hidden_layer(self.V, x)
        f_hat = np.einsum("nij,ni->nj", self.W, sig)
        force, torque = generalised_torque(self.robot, self.gains, f_hat, vc, ec)
        if m.dt_s > 0.0:
            self.W, self.V = tune(self.W, self.V, x, z, sig, dsig, ec, m.dt_s, self.gains)
        return voltages_for(self.robot, force, torque)

    def final(self) -> dict[str, np.ndarray]:
        return {"W_norm": np.linalg.norm(self.W, axis=(1, 2)), "V_norm": np.linalg.norm(self.V, axis=(1, 2))}


class BatchPI:
    """host.baselines.PIController for arrays (the same law)."""

    def __init__(self, robot: RobotParams, kin: KinematicGains, gains):
        self.robot, self.kin, self.gains = robot, kin, gains

    def reset(self, n: int) -> None:
        self.integral = [np.zeros(n), np.zeros(n)]
        self.xi_prev = None

    def step(self, m: Sample):
        e = tracking_error(m.x, m.y, m.th, m.ref)
        vc = kinematic_control(e, m.ref, self.kin)
        xi_c = wheel_speeds(self.robot, *vc)
        error = (0.0 * vc[0], 0.0 * vc[0])
        if self.xi_prev is not None and m.dt_s > 0.0:
            xi = wheel_speeds(self.robot, m.ds / m.dt_s, m.dth / m.dt_s)
            error = (self.xi_prev[0] - xi[0], self.xi_prev[1] - xi[1])
        u, grow = pi_voltages(self.robot, self.gains, xi_c, error, self.integral)
        self.integral = [np.where(grow[i], s + error[i] * m.dt_s, s) for i, s in enumerate(self.integral)]
        self.xi_prev = xi_c
        return u[0], u[1]

    def final(self) -> dict[str, np.ndarray]:
        return {"int_r": self.integral[0], "int_l": self.integral[1]}


class BatchComputedTorque:
    """host.baselines.ComputedTorqueController for arrays, each robot with its own m and I."""

    def __init__(self, robot: RobotParams, kin: KinematicGains, gains, fleet: Fleet):
        self.robot, self.kin, self.gains, self.fleet = robot, kin, gains, fleet

    def reset(self, n: int) -> None:
        pass

    def step(self, m: Sample):
        e = tracking_error(m.x, m.y, m.th, m.ref)
        vc = kinematic_control(e, m.ref, self.kin)
        dvc = kinematic_rate(e, vc, m.ref, self.kin)
        ec = (vc[0] - m.v, vc[1] - m.w)
        f = self.fleet
        force, torque = computed_torque(
            self.robot, self.gains, f.mass_kg, f.inertia_kgm2, dvc, ec, (m.v, m.w)
        )
        return voltages_for(self.robot, force, torque)

    def final(self) -> dict[str, np.ndarray]:
        return {}


def make_batch_controller(name: str, robot: RobotParams, settings: Settings, fleet: Fleet):
    kin = settings.kinematic
    if name in ("proposed", "proposed-ec"):
        return BatchProposed(robot, kin, settings.proposed, "vc" if name == "proposed" else "ec")
    if name == "mlp":
        return BatchMLP(robot, kin, settings.mlp)
    if name == "pi":
        return BatchPI(robot, kin, settings.pi)
    if name == "computed-torque":
        return BatchComputedTorque(robot, kin, settings.computed_torque, fleet)
    raise ValueError(f"unknown controller {name!r}; known controllers: {', '.join(CONTROLLERS)}")


# --- the loop ------------------------------------------------------------------------------------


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
    """Run the named controller (host.controllers.CONTROLLERS) on every robot of the fleet
    (default: the nominal robot) over the scenario; the reference is the scenario's."""
    if scenario.pushes or scenario.obstacles:
        raise ValueError(
            f"scenario {scenario.name!r} has pushes or obstacles, which the batch does not model"
        )
    fleet = fleet or Fleet.nominal(robot, scenario)
    settings = settings or load_settings()
    ctrl = make_batch_controller(controller, robot, settings, fleet)
    n = fleet.size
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
    counts_per_m = robot.encoder_ppr * robot.gear_ratio / (2.0 * math.pi * r)  # counts per m of wheel travel
    m_per_count = 1.0 / counts_per_m
    supply = robot.supply_V

    pose0 = np.asarray(fleet.initial_pose, float)
    x, y, th = (pose0[:, i].copy() for i in range(3))
    th0 = th.copy()
    s = np.zeros(n)
    v = np.zeros(n)
    w = np.zeros(n)
    mass = np.asarray(fleet.mass_kg, float).copy()
    inertia = np.asarray(fleet.inertia_kgm2, float)
    amp = np.asarray(fleet.disturbance_amplitude, float)
    events = sorted(fleet.payload, key=lambda ev: ev[0])
    ox, oy, oth = x.copy(), y.copy(), th.copy()

    def counts(s, th):
        turn = big_r * (th - th0)
        return np.floor((s + turn) * counts_per_m), np.floor((s - turn) * counts_per_m)

    def coefficients(mass):
        j = inertia - mass * d * d
        return damp_v / mass, damp_w / j, amp / mass, amp / j, mass, j

    coef = coefficients(mass)
    c_r, c_l = counts(s, th)
    sx = np.zeros(n)
    sy = np.zeros(n)
    emax = np.zeros(n)
    t = 0.0  # summed period by period, as host.session and the plant do
    start = time.perf_counter()
    for k in range(steps + 1):
        ds = dth = np.zeros(n)
        dt = 0.0
        if k > 0:
            n_r, n_l = counts(s, th)
            dr, dl = (n_r - c_r) * m_per_count, (n_l - c_l) * m_per_count  # wheel travel, m
            c_r, c_l = n_r, n_l
            ds, dth = 0.5 * (dr + dl), 0.5 * (dr - dl) / big_r
            mid = oth + 0.5 * dth
            ox, oy, oth = ox + ds * np.cos(mid), oy + ds * np.sin(mid), oth + dth
            dt = period_s
            t += period_s
        ref = reference_at(scenario.reference, t)
        u_r, u_l = ctrl.step(Sample(dt, ox, oy, oth, ds, dth, ref, v, w))
        scale = supply / pwm_max
        u_r = np.clip(np.round(np.asarray(u_r) / scale), -pwm_max, pwm_max) * scale
        u_l = np.clip(np.round(np.asarray(u_l) / scale), -pwm_max, pwm_max) * scale
        ex, ey = ref.x_m - x, ref.y_m - y
        sx += ex * ex
        sy += ey * ey
        np.maximum(emax, np.hypot(ex, ey), out=emax)
        if k == steps:
            break
        for i in range(nsub):
            t_sub = t + i * h
            while events and events[0][0] <= t_sub + 1e-9:
                mass = mass + events.pop(0)[1]
                coef = coefficients(mass)
            kv, kw, dv, dw, m_now, j_now = coef
            av = force_per_V * (u_r + u_l) / m_now
            aw = torque_per_V * (u_r - u_l) / j_now
            x, y, th, s, v, w = _rk4(x, y, th, s, v, w, av, aw, kv, kw, dv, dw, d, h, wf, t_sub)
    elapsed = time.perf_counter() - start
    samples = steps + 1
    return BatchResult(
        np.sqrt(sx / samples),
        np.sqrt(sy / samples),
        emax,
        samples,
        n * steps * nsub,
        elapsed,
        ctrl.final(),
    )


def _rk4(x, y, th, s, v, w, av, aw, kv, kw, dv, dw, d, h, wf, t):
    """One RK4 substep of sim_mcu.plant_analytic.AnalyticPlant._integrate, for arrays."""
    hh, h6 = 0.5 * h, h / 6.0
    s0, s1, s2 = math.sin(wf * t), math.sin(wf * (t + hh)), math.sin(wf * (t + h))
    a0 = av - dv * s0
    b0 = aw - dw * s0
    a1 = av - dv * s1
    b1 = aw - dw * s1
    v1 = a0 - kv * v
    w1 = b0 - kw * w
    vb, wb = v + hh * v1, w + hh * w1
    v2 = a1 - kv * vb
    w2 = b1 - kw * wb
    vc, wc = v + hh * v2, w + hh * w2
    v3 = a1 - kv * vc
    w3 = b1 - kw * wc
    vd, wd = v + h * v3, w + h * w3
    v4 = av - dv * s2 - kv * vd
    w4 = aw - dw * s2 - kw * wd
    t1, t2, t3 = th + hh * w, th + hh * wb, th + h * wc
    c1, c2, c3, c4 = np.cos(th), np.cos(t1), np.cos(t2), np.cos(t3)
    n1, n2, n3, n4 = np.sin(th), np.sin(t1), np.sin(t2), np.sin(t3)
    x_dot = v * c1 + 2.0 * (vb * c2 + vc * c3) + vd * c4
    y_dot = v * n1 + 2.0 * (vb * n2 + vc * n3) + vd * n4
    if d:
        x_dot -= d * (w * n1 + 2.0 * (wb * n2 + wc * n3) + wd * n4)
        y_dot += d * (w * c1 + 2.0 * (wb * c2 + wc * c3) + wd * c4)
    return (
        x + h6 * x_dot,
        y + h6 * y_dot,
        th + h6 * (w + 2.0 * (wb + wc) + wd),
        s + h6 * (v + 2.0 * (vb + vc) + vd),
        v + h6 * (v1 + 2.0 * (v2 + v3) + v4),
        w + h6 * (w1 + 2.0 * (w2 + w3) + w4),
    )


def main() -> None:
    from .params import load_robot, load_scenario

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
