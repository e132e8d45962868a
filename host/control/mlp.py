"""The paper's baseline: the multilayer-perceptron controller of Fierro & Lewis (1998), on the
same kinematic controller (26) and the same actuator model as the proposed controller.

    x  = [1, vc/s1, ωc/s2, vc'/s3, ωc'/s4, v/s5, ω/s6]        network input, with a bias input
    σ̂  = [1, σ(Vᵀ x)]                                         5 sigmoid units and a bias unit
    f̂  = Wᵀ σ̂                                                 [force_N, torque_Nm]
    τ  = f̂ + (N² KT Kb/Ra) B̄ X vc + Kd ec,   ec = vc − v       v measured (simulations only)
    u  = (Ra/(N KT)) B̄⁻¹ τ                                     host.actuator.voltages_for
    W' = F σ̂ ecᵀ − F σ̂' Vᵀ x ecᵀ − κ F ‖ec‖ W                  Lewis's tuning laws with
    V' = G x (σ̂'ᵀ W ec)ᵀ − κ G ‖ec‖ V                          e-modification

σ(z) = 1/(1 + e^(−z)); σ̂' is the 6×5 Jacobian of σ̂ with respect to Vᵀx (its bias row is 0);
F = f·I and G = g·I. f̂ stands for the dynamics the back-EMF compensation leaves over, M̄ vc' + τ̄d
(Fierro & Lewis's f(x)); Kd ec is their robust/PD term Kc ec. The laws are integrated with one
explicit Euler step per sampling interval, after the output for that sample has been formed.

Weight count. V is 7×5 (6 inputs + bias, 5 units) and W is 6×2 (5 units + bias, 2 outputs):
35 + 12 = 47 weights. The paper's Table 1 says 46, which no net of this shape gives: with 5 hidden
units and 2 outputs the count is 5·n + 10 plus 5 for input biases plus 2 for output biases, i.e.
5n + 10, 5n + 12, 5n + 15 or 5n + 17 for n inputs; 46 would need n = 7.2, 6.8, 6.2 or 5.8.
The paper does not list the network's inputs, so the 46 cannot be reconstructed; ours follows
Fierro & Lewis's x = [vcᵀ, vc'ᵀ, vᵀ] with biases in both layers.

Gains (config/controller.toml [mlp]): tuned on the paper's circle with its disturbance and payload
change (analytic plant, 16 ms) over f ∈ {0, 100, 500, 2000}, g ∈ {0, 50}, kd ∈ {0, (1000, 150),
(2000, 300)}, then checked for bounded weights on 200 robots of 6-15 kg, 2.5-10 kg·m², up to ten
times the paper's disturbance and ±0.2 m, ±0.5 rad initial offsets (experiments.batch); the reasons are
in MlpGains' comments. The position indices hardly move with these gains (the initial offset and
the odometry dominate them); the velocity error does, so it chose them. The law is written once for
N robots at a time (arrays with a leading axis N); MLPController runs it with N = 1, experiments.batch with
many.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.control.actuator import back_emf_torque, voltages_for
from host.control.interface import Command, GainsController, Measurement
from host.control.kinematic import (
    kinematic_control,
    kinematic_rate,
    tracking_error,
)
from model.elementwise import ARRAY, SCALAR
from model.robot import RobotParams

INPUTS = 6  # vc, ωc, vc', ωc', v, ω


@dataclass(frozen=True)
class MlpGains:
    """Gains of the MLP controller; the defaults are config/controller.toml's [mlp]."""

    hidden: int = 5  # paper/Fierro & Lewis: 5 sigmoid units
    # F = f·I. One Euler step adds about f·‖σ̂‖²·T·ec to f̂ (‖σ̂‖² ≈ 2.3). The plant and Kd
    # answer a force with ec ≈ Δf̂/(D + kd), D the back-EMF damping 2 N² KT Kb/(Ra r²)
    # (3225 N·s/m in v, R² times that, 75 N·m·s/rad, in ω), so the ω channel limits f: its step
    # gain f·‖σ̂‖²·T/(75 + kd_w) is 0.33 at f = 2000. On the circle, f = 0, 100, 500, 2000 gave an
    # RMS ω error (ωc − ω at the samples, after 1 s) of 3.2e-4, 3.0e-4, 1.2e-4, 5.9e-5 rad/s; with
    # kd = 0, f = 2000 was worse (3.9e-4). v is held by the damping (4-5e-5 m/s in every case).
    f: float = 2000.0
    # G = g·I, ours: the hidden layer moves slower than the output layer; g = 0 (a fixed random
    # hidden layer) and g = 50 gave the same errors on the circle within 1 %.
    g: float = 50.0
    kappa: float = 0.01  # e-modification, the paper's κ for its own law
    # Kd = diag(kd_v, kd_w), N·s/m and N·m·s/rad. Sampled with the robot's own back-EMF damping
    # D = (3225, 75) over 16 ms, the closed-loop velocity poles are about −kd_v/D_v (v settles
    # within a period) and 0.785 − 0.215·kd_w/D_w (ω's time constant is 66 ms): kd = (1000, 150)
    # puts them at −0.31 and 0.36; (2000, 300) moves the v pole to −0.62 for 8 % less ω error.
    kd: tuple[float, float] = (1000.0, 150.0)
    # s1..s6: each input divided by the size it has on the paper's circle, so the sigmoids see
    # O(1) values (m/s, rad/s, m/s², rad/s²).
    input_scale: tuple[float, ...] = (0.05, 0.05, 0.05, 0.05, 0.05, 0.05)
    initial_v_range: float = 1.0  # V(0) uniform in ±this (Fierro & Lewis: random), W(0) = 0
    seed: int = 1  # of V(0), so that reset() always restarts the same network

    @property
    def weight_count(self) -> int:
        return (INPUTS + 1) * self.hidden + (self.hidden + 1) * 2


def initial_weights(gains: MlpGains, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(W (n, hidden+1, 2), V (n, 7, hidden)): the same V(0) for each of the n robots."""
    rng = np.random.default_rng(gains.seed)
    v0 = rng.uniform(-gains.initial_v_range, gains.initial_v_range, (INPUTS + 1, gains.hidden))
    return np.zeros((n, gains.hidden + 1, 2)), np.repeat(v0[None], n, axis=0)


def network_input(gains: MlpGains, vc, dvc, v) -> np.ndarray:
    """x (n, 7) from (vc, ωc), (vc', ωc'), (v, ω), each a pair of arrays of shape (n,)."""
    raw = np.stack([*vc, *dvc, *v], axis=-1) / np.asarray(gains.input_scale)
    return np.concatenate([np.ones(raw.shape[:-1] + (1,)), raw], axis=-1)


def hidden_layer(V: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z = Vᵀx, σ̂ = [1, σ(z)], σ(z)(1 − σ(z))) for each robot."""
    z = np.einsum("nij,ni->nj", V, x)
    s = 1.0 / (1.0 + np.exp(-z))
    sig = np.concatenate([np.ones(z.shape[:-1] + (1,)), s], axis=-1)
    return z, sig, s * (1.0 - s)


def tune(W, V, x, z, sig, dsig, ec: np.ndarray, dt_s, gains: MlpGains):
    """One Euler step of Lewis's laws; ec is (n, 2). Returns the new (W, V)."""
    norm = np.sqrt(np.sum(ec * ec, axis=-1))[:, None, None]
    f, g = (np.reshape(k, (-1, 1, 1)) if np.ndim(k) else k for k in (gains.f, gains.g))  # per robot
    dsig_z = np.concatenate([np.zeros(z.shape[:-1] + (1,)), dsig * z], axis=-1)  # σ̂' Vᵀ x
    w_dot = f * (np.einsum("ni,nj->nij", sig - dsig_z, ec) - gains.kappa * norm * W)
    back = dsig * np.einsum("nij,nj->ni", W[:, 1:, :], ec)  # σ̂'ᵀ W ec
    v_dot = g * (np.einsum("ni,nj->nij", x, back) - gains.kappa * norm * V)
    return W + dt_s * w_dot, V + dt_s * v_dot


def generalised_torque(robot: RobotParams, gains: MlpGains, f_hat: np.ndarray, vc, ec: np.ndarray):
    """(force_N, torque_Nm) arrays: f̂ + back-EMF of vc + Kd ec."""
    emf_f, emf_t = back_emf_torque(robot, *vc)
    return (
        f_hat[:, 0] + emf_f + gains.kd[0] * ec[:, 0],
        f_hat[:, 1] + emf_t + gains.kd[1] * ec[:, 1],
    )


class MLPController(GainsController):
    """Implements host.control.interface.Controller; needs Measurement.velocity."""

    name = "mlp"
    needs_velocity = True
    log_fields = ("W_norm", "V_norm", "f1", "f2", "ec1", "ec2")
    default_gains = MlpGains

    def reset(self, robots: int | None = None) -> None:
        self._scalar = robots is None
        self.W, self.V = initial_weights(self.gains, 1 if robots is None else robots)

    def step(self, m: Measurement) -> Command:
        if m.velocity is None:
            raise ValueError(
                "the MLP controller needs the measured velocity (Measurement.velocity), which only "
                "simulations provide"
            )
        ops = SCALAR if self._scalar else ARRAY
        e = tracking_error(m.pose, m.ref, ops)
        vc = kinematic_control(e, m.ref, self.kinematic, ops)
        dvc = kinematic_rate(e, vc, m.ref, self.kinematic, ops)
        column = np.atleast_1d  # one robot's floats as arrays of shape (1,)
        vc_n, dvc_n = (column(vc[0]), column(vc[1])), (column(dvc[0]), column(dvc[1]))
        v_n = (column(m.velocity[0]), column(m.velocity[1]))
        ec = np.stack([vc_n[0] - v_n[0], vc_n[1] - v_n[1]], axis=-1)
        x = network_input(self.gains, vc_n, dvc_n, v_n)
        z, sig, dsig = hidden_layer(self.V, x)
        f_hat = np.einsum("nij,ni->nj", self.W, sig)
        force, torque = generalised_torque(self.robot, self.gains, f_hat, vc_n, ec)
        if self._scalar:
            force, torque = float(force[0]), float(torque[0])
        u_r, u_l = voltages_for(self.robot, force, torque)
        if ops.positive(m.dt_s):  # a dt per robot multiplies each robot's (hidden, 2) weights
            dt_s = m.dt_s if np.ndim(m.dt_s) == 0 else np.reshape(m.dt_s, (-1, 1, 1))
            self.W, self.V = tune(self.W, self.V, x, z, sig, dsig, ec, dt_s, self.gains)
        if self._scalar:
            values = tuple(
                float(v) for v in (np.linalg.norm(self.W), np.linalg.norm(self.V), *f_hat[0], *ec[0])
            )
        else:
            norms = (np.linalg.norm(self.W, axis=(1, 2)), np.linalg.norm(self.V, axis=(1, 2)))
            values = (*norms, f_hat[:, 0], f_hat[:, 1], ec[:, 0], ec[:, 1])
        return Command(u_r, u_l, e, vc, dict(zip(self.log_fields, values, strict=True)))
