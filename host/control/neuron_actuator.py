"""The paper's controller extended to learn the actuator too (`proposed-actuator`): kinematic level
(26), an approximation network learned online from ec, encoder counts only, and no motor constant
trusted beyond its sign. The derivation is in docs/proposed_actuator.md; in short:

    u  = (Ra/(N KT))⁰ B̄⁻¹ [ Ye(vc', vc) Ŵ ] + n(Ψ)                                    (31e)
    Ye = [[vc', 0, 0, D⁰v vc, 0], [0, ωc', −ωc', 0, D⁰ω ωc]],   Ŵ = [Û1, Û2, Û3, ĉv, ĉω]
    Ψ' = −a K Ψ + K Λ ec,   Λ = diag(1, R)  (ec in rim speeds, m/s)                    (32e)
    n  = kv_V tanh(δ Ψ), added to the voltages as [nv + nω, nv − nω]                   (neuron)
    Û' = Γ Yᵀ ec − κ Γ ‖ec‖ Û                                                        (41), the paper's
    ĉj' = Proj[c_min, c_max]( γc vcj ecj / sj² )                                       (41e)

⁰ marks the datasheet's (believed) values; D⁰ = diag(D⁰v, D⁰ω) is their back-EMF damping
(N² KT Kb/Ra) B̄ X. Dividing the plant (23) by the true input gain over the believed one,
g = (N KT/Ra)/(N KT/Ra)⁰ > 0, keeps it linear in unknown parameters with the regressor Ye: the
weights that make the model exact are Û* = [m, I, m d²]/g and ĉ* = (N Kb)/(N Kb)⁰ per channel,
whatever Ra and KT are (so ĉ* = 1/s when the datasheet's KT and Kb are s times the true ones,
and 1 when only Ra is wrong). ĉ is dimensionless and its rate γc (1/s at the reference speeds
s = (sv, sω)) is the same for every gear ratio: the learning speed of ĉ is γc·s·(vc/sv)², with
no N in it.

Discrete form, once per sampling interval T, as the paper's controller (host/control/neuron.py):
ec(k) = vc(k−1) − [Δs, Δθ](k)/T, the interval's mean velocity error for the command that was in
force during it; the filter exact for ec held over the interval; (41) and (41e) one Euler step
with the regressor of that interval, ĉ then clipped to its range (the projection). vc' is
Remark 3's (evaluated at v = vc) with vc_rate "model", or the measured change of vc over the
interval, (vc(k) − vc(k−1))/T, with vc_rate "measured".

Written once for one robot (floats) or N robots (arrays of shape (N,)).
"""

from __future__ import annotations

from dataclasses import dataclass

from host.control.actuator import back_emf_torque, voltages_for
from host.control.interface import Command, GainsController, Measurement
from host.control.kinematic import kinematic_control, kinematic_rate, tracking_error
from host.control.neuron import filter_step, interval_velocity_error, learning_law_41
from model.elementwise import ops_for
from model.robot import RobotParams

VC_RATES = ("model", "measured")


@dataclass(frozen=True)
class ActuatorNeuronGains:
    """The gains of `proposed-actuator` (config/controller.toml [proposed_actuator], where each
    one's reason is given); one set for every robot and every gear ratio."""

    gamma: tuple[float, float, float] = (100.0, 100.0, 100.0)  # Γ of (41) for Û, the paper's
    kappa: float = 0.01  # κ of (41), the paper's
    gamma_emf: float = 1.0  # γc of (41e), 1/s at the reference speeds
    speed_scale: tuple[float, float] = (0.05, 0.05)  # (sv m/s, sω rad/s) of (41e)
    emf_range: tuple[float, float] = (0.25, 4.0)  # [c_min, c_max], the projection of (41e)
    kv_V: float = 6.0  # the neuron's largest output, V per channel
    delta: float = 20.0  # δ, s/m: the neuron's input gain on Ψ (rim speed)
    a: float = 3.0  # filter (32e), the paper's
    k: float = 20.0  # K = diag(k, k), filter (32e), the paper's
    vc_rate: str = "model"  # vc' of Remark 3 ("model") or measured over the interval


def emf_weights_exact(controller_robot: RobotParams, true_robot: RobotParams) -> tuple[float, float]:
    """ĉ* of (41e), the back-EMF scales that make the controller's model exact: (N Kb)/(N Kb)⁰
    on both channels."""
    true_nkb = true_robot.gear_ratio * true_robot.kb_V_s_per_rad
    ratio = true_nkb / (controller_robot.gear_ratio * controller_robot.kb_V_s_per_rad)
    return (ratio, ratio)


def learn_emf(gains: ActuatorNeuronGains, c, vc_prev, ec, dt_s, ops):
    """One step of (41e): ĉj + T γc vcj ecj / sj², clipped to emf_range."""
    lo, hi = gains.emf_range
    return [
        ops.clip(c[j] + dt_s * gains.gamma_emf * vc_prev[j] * ec[j] / gains.speed_scale[j] ** 2, lo, hi)
        for j in range(2)
    ]


class ActuatorNeuronController(GainsController):
    """Implements host.control.interface.Controller, for one robot or for N at once; uses the
    encoders only."""

    name = "proposed-actuator"
    needs_velocity = False
    log_fields = ("U1", "U2", "U3", "c_v", "c_w", "psi1", "psi2", "ec1", "ec2")
    default_gains = ActuatorNeuronGains

    def reset(self, robots: int | None = None) -> None:
        if self.gains.vc_rate not in VC_RATES:
            raise ValueError(f"vc_rate must be one of {VC_RATES}, got {self.gains.vc_rate!r}")
        ops = self.ops = ops_for(robots)
        self.weights = [ops.full(robots, 0.0) for _ in range(3)]  # Û, the paper's Û(0) = 0
        self.emf = [ops.full(robots, 1.0), ops.full(robots, 1.0)]  # ĉ(0) = 1: the datasheet
        self.psi = [ops.full(robots, 0.0), ops.full(robots, 0.0)]  # Ψ, rim speeds
        self._vc_prev = None
        self._dvc_prev = (0.0, 0.0)

    def step(self, m: Measurement) -> Command:
        g, ops, robot = self.gains, self.ops, self.robot
        e = tracking_error(m.pose, m.ref, ops)
        vc = kinematic_control(e, m.ref, self.kinematic, ops)
        measured = self._vc_prev is not None and ops.positive(m.dt_s)
        if g.vc_rate == "measured":
            dvc = tuple((vc[j] - self._vc_prev[j]) / m.dt_s for j in range(2)) if measured else (0.0, 0.0)
        else:
            dvc = kinematic_rate(e, vc, m.ref, self.kinematic, ops)

        ec = (0.0, 0.0)
        if measured:
            ec = interval_velocity_error(self._vc_prev, m)
            self.weights = learning_law_41(self.weights, g.gamma, g.kappa, self._dvc_prev, ec, m.dt_s, ops)
            self.emf = learn_emf(g, self.emf, self._vc_prev, ec, m.dt_s, ops)
        rim = (ec[0], robot.half_axle_m * ec[1])
        self.psi = filter_step(self.psi, rim, g.a, g.k, m.dt_s, ops)

        u1, u2, u3 = self.weights
        emf_f, emf_t = back_emf_torque(robot, *vc)
        force = dvc[0] * u1 + self.emf[0] * emf_f
        torque = dvc[1] * (u2 - u3) + self.emf[1] * emf_t
        u_r, u_l = voltages_for(robot, force, torque)
        n_v = g.kv_V * ops.tanh(g.delta * self.psi[0])
        n_w = g.kv_V * ops.tanh(g.delta * self.psi[1])

        self._vc_prev, self._dvc_prev = vc, dvc
        values = (u1, u2, u3, *self.emf, *self.psi, *ec)
        return Command(
            u_r + n_v + n_w, u_l + n_v - n_w, e, vc, dict(zip(self.log_fields, values, strict=True))
        )
