"""The paper's controller: kinematic controller (26) plus the neuron-based adaptive dynamic
controller, control law (31), filter (32)/(35) and learning law (41).

    u  = (Ra/(N KT)) B̄⁻¹ [ Y(vc', vc) Û + (N² KT Kb/Ra) B̄ X vc + Kv tanh(D Ψ) ]        (31)
    Ψ' = −a K Ψ + K (input),  K = diag(k, k)                                             (32)
    Û' = Γ Yᵀ ec − κ Γ ‖ec‖ Û                                                              (41)
    Y(vc') = [[vc', 0, 0], [0, ωc', −ωc']],  U = [m, I, m d²]                              (15)

Discrete form, once per sampling interval T (the MCU's period):
- Filter, exact for an input held over the interval (the paper's Remark 4, (35)):
  Ψ ← Ψ e^(−akT) + (1/a)(1 − e^(−akT)) · input. The input is vc for filter "vc" (the paper's
  choice, no velocity needed) or ec for filter "ec".
- ec, which (41) needs and the paper does not say how to get without a velocity sensor: ours is
  the mean velocity error over the interval that just ended, for the command that was in force
  during it: ec(k) = vc(k−1) − [Δs, Δθ](k)/T. The encoder displacement over the interval is the
  exact integral of the velocity, so nothing is differentiated; the count quantization
  (3.7 µm of travel per count) adds 0.23 mm/s of noise at T = 16 ms. Pairing ec with the command
  of the same interval matters: vc(k) − v̄(k) would contain vc'·T, which correlates with Y and
  drives Û up even when the robot tracks perfectly.
- Learning law (41): one explicit Euler step per interval with Y(vc'(k−1)), the regressor of
  that same interval. With Γ = 100 and T = 16 ms, κΓT‖ec‖ stays far below 1, so it is stable.
"""

from __future__ import annotations

from dataclasses import dataclass

from host.control.actuator import back_emf_torque, voltages_for
from host.control.interface import Command, Measurement
from host.control.kinematic import KinematicGains, kinematic_control, kinematic_rate, tracking_error
from model.elementwise import ops_for
from model.robot import RobotParams

FILTER_INPUTS = ("vc", "ec")


def interval_velocity_error(vc_prev, m: Measurement):
    """ec(k) = vc(k−1) − [Δs, Δθ](k)/T: the mean velocity error over the interval that just
    ended, for the command in force during it (m.dt_s must be above 0)."""
    return (vc_prev[0] - m.ds_m / m.dt_s, vc_prev[1] - m.dtheta_rad / m.dt_s)


def filter_step(psi, drive, a: float, k: float, dt_s, ops):
    """Filter (32) over one interval with its input held, exact (Remark 4, (35)):
    Ψ e^(−akT) + (1/a)(1 − e^(−akT)) · drive."""
    decay = ops.exp(-a * k * dt_s)
    gain = (1.0 - decay) / a
    return [psi[i] * decay + gain * drive[i] for i in range(2)]


def learning_law_41(weights, gamma, kappa: float, dvc, ec, dt_s, ops):
    """One Euler step of (41), Û + T Γ (Yᵀ ec − κ ‖ec‖ Û), with Y(vc') of the interval ec
    belongs to."""
    dv, dw = dvc
    yt_ec = (dv * ec[0], dw * ec[1], -dw * ec[1])  # Yᵀ ec
    norm = ops.hypot(*ec)
    return [w + dt_s * gamma[i] * (yt_ec[i] - kappa * norm * w) for i, w in enumerate(weights)]


@dataclass(frozen=True)
class NeuronGains:
    """The adaptive level's gains; the paper's Section 5 values by default."""

    kv: float = 15.0  # Kv = diag(kv, kv): output gain of the two tanh neurons
    delta: float = 0.01  # D = diag(δ, δ): their input gain
    a: float = 3.0  # filter (32)
    k: float = 20.0  # K = diag(k, k), filter (32)
    gamma: tuple[float, float, float] = (100.0, 100.0, 100.0)  # Γ, learning rate of (41)
    kappa: float = 0.01  # κ, e-modification of (41)
    initial_weights: tuple[float, float, float] = (0.0, 0.0, 0.0)  # Û(0)


class NeuronController:
    """Implements host.control.interface.Controller, for one robot or for N at once."""

    log_fields = ("U1", "U2", "U3", "psi1", "psi2", "ec1", "ec2")
    needs_velocity = False

    def __init__(
        self,
        robot: RobotParams,
        kinematic: KinematicGains | None = None,
        gains: NeuronGains | None = None,
        filter_input: str = "vc",
    ) -> None:
        if filter_input not in FILTER_INPUTS:
            raise ValueError(f"filter_input must be one of {FILTER_INPUTS}, got {filter_input!r}")
        self.robot = robot
        self.kinematic = kinematic or KinematicGains()
        self.gains = gains or NeuronGains()
        self.filter_input = filter_input
        self.name = "proposed" if filter_input == "vc" else "proposed-ec"
        self.reset()

    def reset(self, robots: int | None = None) -> None:
        ops = self.ops = ops_for(robots)
        self.weights = [ops.full(robots, w) for w in self.gains.initial_weights]  # Û
        self.psi = [ops.full(robots, 0.0), ops.full(robots, 0.0)]  # Ψ
        self._vc_prev = None
        self._dvc_prev = (0.0, 0.0)

    def step(self, m: Measurement) -> Command:
        g, ops = self.gains, self.ops
        e = tracking_error(m.pose, m.ref, ops)
        vc = kinematic_control(e, m.ref, self.kinematic, ops)
        dvc = kinematic_rate(e, vc, m.ref, self.kinematic, ops)

        ec = (0.0, 0.0)
        if self._vc_prev is not None and ops.positive(m.dt_s):
            ec = interval_velocity_error(self._vc_prev, m)
            self.weights = learning_law_41(self.weights, g.gamma, g.kappa, self._dvc_prev, ec, m.dt_s, ops)
        drive = vc if self.filter_input == "vc" else ec
        self.psi = filter_step(self.psi, drive, g.a, g.k, m.dt_s, ops)

        u1, u2, u3 = self.weights
        emf_f, emf_t = back_emf_torque(self.robot, *vc)
        force = dvc[0] * u1 + emf_f + g.kv * ops.tanh(g.delta * self.psi[0])
        torque = dvc[1] * (u2 - u3) + emf_t + g.kv * ops.tanh(g.delta * self.psi[1])
        u_r, u_l = voltages_for(self.robot, force, torque)

        self._vc_prev, self._dvc_prev = vc, dvc
        extras = dict(zip(self.log_fields, (u1, u2, u3, *self.psi, *ec), strict=True))
        return Command(u_r, u_l, e, vc, extras)
