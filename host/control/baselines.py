"""Two practical baselines on the kinematic controller (26), against which the paper's controller
is compared:

"pi": what a robot without a model would run. Per wheel, a PI loop on the wheel speed that the
encoders measured over the interval that just ended, plus back-EMF feedforward:
    ξc = X vc = [(vc + R ωc)/r, (vc − R ωc)/r]                    wheel speeds wanted, rad/s
    ξ̄(k) = X [Δs, Δθ](k)/T                                        wheel speeds measured, rad/s
    ε(k) = ξc(k−1) − ξ̄(k)                                         the error of that interval
    u(k) = N Kb ξc(k) + Kp ε(k) + Ki Σ_{j<k} ε(j) T                volts per motor
No velocity sensor and no robot parameter but N Kb (the motor's speed constant, on its data
sheet). ε pairs the measurement with the command that was in force while it was taken, as the
proposed controller's ec does (host/control/neuron.py). The sum stops growing while the wheel's demand
is beyond the supply (conditional integration, against windup).

"computed-torque": the ideal reference, computed torque with exactly known parameters and a
measured velocity (simulations only):
    τ = M̄ (vc' + Kd ec) + (N² KT Kb/Ra) B̄ X v,   ec = vc − v,   u = (Ra/(N KT)) B̄⁻¹ τ
with the true m, I and d of the robot it is given (a payload added later is not known to it).
Sampled every T with v held, the back-EMF cancellation and M̄ Kd ec give the velocity error the
pole 1 − τ Kd (1 − e^(−T/τ)) per period, τ the channel's open-loop time constant (2.8 ms for v,
66 ms for ω on the paper's robot), so Kd is set per channel.

Each law is written once for N robots at a time (arrays of shape (N,)); the Controller classes
here run it with N = 1, experiments.batch with many.
"""

from __future__ import annotations

from dataclasses import dataclass

from host.control.actuator import back_emf_torque, voltages_for
from host.control.interface import Command, GainsController, Measurement
from host.control.kinematic import (
    PAPER_KINEMATIC,
    KinematicGains,
    kinematic_control,
    kinematic_rate,
    tracking_error,
)
from model.elementwise import ops_for
from model.robot import RobotParams


@dataclass(frozen=True)
class PiGains:
    """Per-wheel PI speed loop, volts per rad/s of wheel speed (config/controller.toml [pi])."""

    # The wheel's DC gain is 1/(N Kb) = 0.124 rad/s per V; with the speed measured over the last
    # interval and the command held for the next, kp/(N Kb) near 1 rings in v. Chosen on the
    # paper's circle over kp ∈ {0, 2, 4, 8}, ki ∈ {0, 40, 100} by the RMS velocity error at the
    # samples: (2, 100) gave 4.2e-5 m/s and 1.9e-4 rad/s (feedforward alone: 4.4e-5, 9.8e-4;
    # kp = 8 triples the v error); ki = 200 helped on the circle but not on the square.
    kp: float = 2.0  # loop gain 0.25
    ki: float = 100.0  # integral time kp/ki = 20 ms, a third of ω's 66 ms time constant


@dataclass(frozen=True)
class ComputedTorqueGains:
    """Kd = diag(kd_v, kd_w) in 1/s (config/controller.toml [computed_torque])."""

    # Poles 1 − τ Kd (1 − e^(−T/τ)): 0.16 for v (τ = 2.8 ms), 0.15 for ω (τ = 66 ms), the paper's
    # robot at 16 ms; the v pole moves with the mass (0.44 at 6 kg, −0.4 at 15 kg). On the
    # circle (300, 60) gave RMS velocity errors 4.3e-5 m/s, 2.5e-4 rad/s; (100, 20) 1.4e-4, 7.6e-4;
    # (350, 100) 4.0e-5, 1.5e-4 but with an ω pole of −0.42 (−0.6 for a large inertia).
    kd: tuple[float, float] = (300.0, 60.0)


# --- the laws, for arrays of N robots ------------------------------------------------------------


def wheel_speeds(robot: RobotParams, v, w):
    """ξ = X [v, ω]: (right, left) wheel speeds, rad/s."""
    r, big_r = robot.wheel_radius_m, robot.half_axle_m
    return ((v + big_r * w) / r, (v - big_r * w) / r)


def pi_voltages(robot: RobotParams, gains: PiGains, xi_c, error, integral):
    """(u_r, u_l) and the integrals' update mask: u = N Kb ξc + Kp ε + Ki Σ; the mask is True
    where the unsaturated demand is within the supply or the error would reduce it."""
    nkb = robot.gear_ratio * robot.kb_V_s_per_rad
    u = [nkb * xi_c[i] + gains.kp * error[i] + gains.ki * integral[i] for i in range(2)]
    grow = [(abs(u[i]) < robot.supply_V) | (u[i] * error[i] < 0.0) for i in range(2)]
    return u, grow


def computed_torque(robot: RobotParams, gains: ComputedTorqueGains, mass_kg, inertia_kgm2, dvc, ec, v):
    """(force_N, torque_Nm) = M̄ (vc' + Kd ec) + back-EMF of v, with M̄ from mass and inertia."""
    emf_f, emf_t = back_emf_torque(robot, *v)
    reduced = inertia_kgm2 - mass_kg * robot.com_offset_m**2
    return (
        mass_kg * (dvc[0] + gains.kd[0] * ec[0]) + emf_f,
        reduced * (dvc[1] + gains.kd[1] * ec[1]) + emf_t,
    )


# --- the controllers -----------------------------------------------------------------------------


class PIController(GainsController):
    """Implements host.control.interface.Controller; uses the encoders only."""

    name = "pi"
    needs_velocity = False
    log_fields = ("xi_r", "xi_l", "err_r", "err_l", "int_r", "int_l")
    default_gains = PiGains

    def reset(self, robots: int | None = None) -> None:
        ops = self.ops = ops_for(robots)
        self.integral = [ops.full(robots, 0.0), ops.full(robots, 0.0)]  # Σ ε T per wheel, rad
        self._xi_prev = None

    def step(self, m: Measurement) -> Command:
        ops = self.ops
        e = tracking_error(m.pose, m.ref, ops)
        vc = kinematic_control(e, m.ref, self.kinematic, ops)
        xi_c = wheel_speeds(self.robot, *vc)
        error = (0.0, 0.0)
        if self._xi_prev is not None and ops.positive(m.dt_s):
            xi = wheel_speeds(self.robot, m.ds_m / m.dt_s, m.dtheta_rad / m.dt_s)
            error = (self._xi_prev[0] - xi[0], self._xi_prev[1] - xi[1])
        u, grow = pi_voltages(self.robot, self.gains, xi_c, error, self.integral)
        self.integral = [ops.where(grow[i], s + error[i] * m.dt_s, s) for i, s in enumerate(self.integral)]
        self._xi_prev = xi_c
        values = (*xi_c, *error, *self.integral)
        return Command(u[0], u[1], e, vc, dict(zip(self.log_fields, values, strict=True)))


class ComputedTorqueController(GainsController):
    """Implements host.control.interface.Controller; needs Measurement.velocity and knows the
    robot: robot's m and I, or per robot the arrays mass_kg and inertia_kgm2 when given."""

    name = "computed-torque"
    needs_velocity = True
    log_fields = ("ec1", "ec2")
    default_gains = ComputedTorqueGains

    def __init__(
        self,
        robot: RobotParams,
        kinematic: KinematicGains = PAPER_KINEMATIC,
        gains: ComputedTorqueGains | None = None,
        mass_kg=None,
        inertia_kgm2=None,
    ) -> None:
        self.mass_kg = robot.mass_kg if mass_kg is None else mass_kg
        self.inertia_kgm2 = robot.inertia_kgm2 if inertia_kgm2 is None else inertia_kgm2
        super().__init__(robot, kinematic, gains)

    def reset(self, robots: int | None = None) -> None:
        self.ops = ops_for(robots)

    def step(self, m: Measurement) -> Command:
        if m.velocity is None:
            raise ValueError(
                "the computed-torque controller needs the measured velocity (Measurement.velocity), "
                "which only simulations provide"
            )
        ops = self.ops
        e = tracking_error(m.pose, m.ref, ops)
        vc = kinematic_control(e, m.ref, self.kinematic, ops)
        dvc = kinematic_rate(e, vc, m.ref, self.kinematic, ops)
        ec = (vc[0] - m.velocity[0], vc[1] - m.velocity[1])
        r = self.robot
        force, torque = computed_torque(r, self.gains, self.mass_kg, self.inertia_kgm2, dvc, ec, m.velocity)
        u_r, u_l = voltages_for(r, force, torque)
        return Command(u_r, u_l, e, vc, {"ec1": ec[0], "ec2": ec[1]})
