"""PymunkPlant: the Plant interface over the space, the tyres and the drive trains, in implicit substeps.

The scenario's disturbance τ̄d(t) of (23) is a force −τ̄d1 along the axis at the centre of mass and
a torque −τ̄d2. Payload events add a point mass at P at their times, as in the analytic plant;
the mass, the centre of mass, the moment about it and the normal loads follow, the velocities stay.

Integration. step(dt) splits dt at payload events and into n equal substeps of at most
max_substep_s (0.5 ms); time is t_end = t + dt per call, so t_s is the float sum of the dts. Per
substep: the contact forces (two wheels × along/sideways, and the caster) are found implicitly
together with the wheel speeds, from a linear system that holds the tyre curve linearised at the
current slip, the drive trains' implicit-Euler equations and the chassis' velocity response
(its mobility 1/m, 1/I at each contact): the stiff parts (tyres up to 1e7 N·s/m, the drive's
2.8 ms back-EMF time constant, a 2e-4 kg·m² wheel alone in the dead band) are then unconditionally
stable. Stuck/sliding drives and closed/open gears are guessed from the last substep and revised
until consistent (about 1.04 solves per substep). The forces go to pymunk, which steps the chassis
(semi-implicit Euler; its velocity update is the one the solve predicted) and resolves wall contacts.
No random numbers are drawn; for equal inputs the results are equal floats (pymunk is
deterministic for identical call sequences; tested).

Pose and velocity are those of the analytic plant: pose() is C as config/robot.toml places it
(com_offset_m ahead of P, 0 for the paper), not the [mass] centre of mass; velocity() is P's
speed along the axis and ω. Encoder truncation and quantisation are the emulated MCU's encoder
model's job: motor_angles_rad() is the exact motor-shaft angle.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NamedTuple

from model.robot import RobotParams
from model.scenario import Box, Disturbance, FloorPatch, InitialPose, PayloadEvent, Push, Scenario

from ..plant import Timeline, check_step, substeps
from .config import MAX_SUBSTEP_LIMIT_S, PymunkConfig, effective_params, load_pymunk_config
from .contact import (
    NO_CASTER_ROW,
    Mobility,
    caster_contact,
    caster_damping,
    caster_equation,
    caster_rolling,
    clip_to_friction,
    contact_rows,
    ground_speed_after,
    normal_loads,
    tyre_linearisation,
    wheel_contacts,
    wheel_mobility,
)
from .drive import DriveTrains, Stiffness, drive_torque, stiffness
from .linear import solve5
from .space import (
    build_robot_space,
    chassis_in_wall,
    chassis_motion,
    chassis_position,
    load_and_step,
    mu_under,
    set_chassis_mass,
    sync_obstacles,
)

# How many times one substep may revise its guess of which drives stick or which gears are open.
MAX_MODE_PASSES = 6
# How many pieces of different spans _integrate keeps for reuse within a quiet stretch.
MAX_PIECES_KEPT = 16


class _Piece(NamedTuple):
    """What stays the same over the substeps of one piece of a step (step() splits at every
    event, so pushes, patches, obstacles and the payload change only between pieces)."""

    mobility: Mobility
    stiffness: Stiffness
    push_f: float  # the scenario's pushes: force along the axis, N, and torque, N·m
    push_t: float
    patches: tuple[FloorPatch, ...]  # the floor patches there now
    # μN, N, off the patches: of the wheels (right, left; math.inf without [tyre]) and of the
    # caster (math.inf when it carries no load)
    limits: tuple[tuple[float, float], float]


class PymunkPlant:
    """A pymunk chassis on two motor-driven tyred wheels and a caster; implements sim_mcu.plant.Plant."""

    def __init__(
        self,
        robot: RobotParams,
        config: PymunkConfig | None = None,
        initial_pose: InitialPose | tuple[float, float, float] = (0.0, 0.0, 0.0),
        disturbance: Disturbance | None = None,
        payload: Iterable[PayloadEvent] = (),
        floor_mu: float | None = None,
        pushes: Iterable[Push] = (),
        patches: Iterable[FloorPatch] = (),
        obstacles: Iterable[Box] = (),
        *,
        max_substep_s: float | None = None,
    ) -> None:
        self.robot = robot
        self.config = cfg = config if config is not None else load_pymunk_config()
        self.params = p = effective_params(robot, cfg)
        # constants of the substep
        self._wheel_r, self._big_r = robot.wheel_radius_m, robot.half_axle_m
        self._caster_c_eff = caster_damping(p)
        self.floor_mu = cfg.floor.default_mu if floor_mu is None else float(floor_mu)
        if not (math.isfinite(self.floor_mu) and self.floor_mu >= 0.0):
            raise ValueError(f"floor_mu must be a non-negative number, got {floor_mu!r}")
        self._patches = tuple(patch for patch in (*cfg.floor.patches, *patches) if patch.enabled)
        obstacles = tuple(obstacles)
        self.max_substep_s = cfg.max_substep_s if max_substep_s is None else max_substep_s
        if not (math.isfinite(self.max_substep_s) and 0.0 < self.max_substep_s <= MAX_SUBSTEP_LIMIT_S):
            raise ValueError(
                f"max_substep_s must be in (0, {MAX_SUBSTEP_LIMIT_S}] s, got {self.max_substep_s!r}"
            )

        # Patches and boxes come and go at piece boundaries, as payload events do.
        windows = [*self._patches, *obstacles, *(cfg.walls.boxes if cfg.walls.enabled else ())]
        edges = [t for w in windows for t in (w.from_s, w.until_s) if 0.0 < t < math.inf]
        self._timeline = Timeline(payload, pushes, edges)
        # every time at which step() must split or something changes; the times between are quiet
        pushes_edges = [e for q in self._timeline.pushes for e in (q.t_s, q.t_s + q.duration_s)]
        self._changes = sorted({*edges, *pushes_edges, *(ev.t_s for ev in self._timeline.payload)})
        mass = robot.mass_kg
        for event in self._timeline.payload:
            mass += event.added_mass_kg
            if mass <= 0.0:
                raise ValueError(f"payload events make the mass {mass!r} kg; it must stay positive")
        dist = disturbance or Disturbance()
        self._dist_amp, self._dist_freq = dist.amplitude, dist.frequency_rad_s

        # The reported pose is that of the host's C (config/robot.toml's d ahead of P), as in the
        # analytic plant; the chassis body's origin is P.
        pose = initial_pose.as_tuple() if isinstance(initial_pose, InitialPose) else tuple(initial_pose)
        x, y, theta = (float(c) for c in pose)
        d = robot.com_offset_m
        self._payload_kg = 0.0
        m, moment, com_x = self._mass_properties()
        self.handles = build_robot_space(
            cfg, m, moment, com_x, (x - d * math.cos(theta), y - d * math.sin(theta), theta), obstacles
        )
        self._body = self.handles.chassis
        self._space = self.handles.space
        if chassis_in_wall(self.handles):
            raise ValueError(
                f"the robot's initial pose ({x!r}, {y!r}, {theta!r}) puts its chassis into a wall "
                "of config/pymunk.toml"
            )
        self._set_mass(m, moment, com_x)

        self._drives = DriveTrains(p, robot.wheel_radius_m)
        self._beta = cfg.caster.initial_angle_rad  # caster wheel angle to the body x axis
        self._t = 0.0
        self._apply_due_events()
        self._next_change = self._change_after(self._t)
        # caches of step(): the drive torques of the last voltages, the last piece's constants
        self._voltages: tuple[float, float] | None = None
        self._drive = (0.0, 0.0)
        # (n, h, piece) by span over a quiet stretch: the emulator's chunks come in a few spans
        # (1 ms, and those its UART's bytes cut), often alternating, and a piece costs a
        # mobility, stiffnesses and a limit each; for max_substep_s as it was when filled
        self._pieces: dict[float, tuple[int, float, _Piece]] = {}
        self._pieces_substep_s = self.max_substep_s

    @classmethod
    def from_scenario(
        cls,
        robot: RobotParams,
        scenario: Scenario,
        config: PymunkConfig | str | Path | None = None,
        **options: Any,
    ) -> PymunkPlant:
        """A plant starting as the scenario says; its floor.mu is the floor friction."""
        if config is not None and not isinstance(config, PymunkConfig):
            config = load_pymunk_config(config)
        mu = scenario.floor.mu if scenario.floor is not None else None
        return cls(
            robot,
            config,
            scenario.robot_initial_pose,
            scenario.disturbance,
            scenario.payload,
            mu,
            scenario.pushes,
            scenario.floor.patches if scenario.floor is not None else (),
            scenario.obstacles,
            **options,
        )

    # --- Plant interface -------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Plant time in seconds, 0 at construction."""
        return self._t

    @property
    def mass_kg(self) -> float:
        """The robot's mass now, payload included."""
        return self._mass

    def step(self, dt_s: float, u_r_V: float, u_l_V: float) -> None:
        """Advance by dt_s with the motor voltages (right, left) held; splits at payload events
        and at the starts and ends of pushes."""
        check_step(dt_s, u_r_V, u_l_V, self.robot.supply_V)
        if (u_r_V, u_l_V) != self._voltages:  # the emulator holds them for many steps
            self._voltages = (u_r_V, u_l_V)
            p, robot = self.params, self.robot
            self._drive = (drive_torque(u_r_V, p, robot), drive_torque(u_l_V, p, robot))
        t_end = self._t + dt_s
        if t_end < self._next_change:
            # nothing starts, ends or happens within (t, t_end]: one piece, like the last
            self._integrate(self._t, t_end)
            self._t = t_end
            return
        for start, stop in self._timeline.pieces(self._t, t_end):
            self._pieces.clear()  # pushes, patches or the mass may change at its ends
            self._integrate(start, stop)
            self._t = stop
            self._apply_due_events()
            sync_obstacles(self.handles, self._t)
        self._pieces.clear()
        self._next_change = self._change_after(self._t)

    def motor_angles_rad(self) -> tuple[float, float]:
        """Cumulative motor-shaft angles (right, left), the encoder side of the gear and its backlash."""
        n, phi_m = self.robot.gear_ratio, self._drives.phi_m
        return (n * phi_m[0], n * phi_m[1])

    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, theta_rad) of C as config/robot.toml places it (d ahead of P); theta unwrapped."""
        body = self._body
        x, y = body.position
        th = body.angle
        d = self.robot.com_offset_m
        return (x + d * math.cos(th), y + d * math.sin(th), th)

    def velocity(self) -> tuple[float, float]:
        """(v_m_s, omega_rad_s): the axle midpoint's speed along the robot axis and the turn rate."""
        _, _, ux, _, om = chassis_motion(self.handles)  # ux is P's as well: P lies on the axis
        return (ux, om)

    # --- extra read-outs for tests and logs --------------------------------------------------------

    def wheel_angles_rad(self) -> tuple[float, float]:
        """Cumulative wheel angles (right, left): the far side of the gear from the encoder."""
        th_w = self._drives.th_w
        return (th_w[0], th_w[1])

    def gear_gap_rad(self) -> tuple[float, float]:
        """Motor angle / N − wheel angle (right, left): within ±backlash/2, + when driving forward."""
        phi_m, th_w = self._drives.phi_m, self._drives.th_w
        return (phi_m[0] - th_w[0], phi_m[1] - th_w[1])

    def slip_m_s(self) -> tuple[float, float]:
        """Rim speed − ground speed of the contact point along the wheel (right, left), m/s."""
        _, _, ux, _, om = chassis_motion(self.handles)
        big_r, r, w = self._big_r, self._wheel_r, self._drives.w
        return (r * w[0] - (ux + om * big_r), r * w[1] - (ux - om * big_r))

    @property
    def caster_angle_rad(self) -> float:
        """Caster wheel angle to the robot axis (0 = trailing straight behind its pivot)."""
        return self._beta

    # --- time: pieces and events ---------------------------------------------------------------

    def _integrate(self, start: float, stop: float) -> None:
        """Integrate one piece, from start to stop, in equal substeps."""
        span = stop - start
        if span <= 0.0:
            return
        if self._pieces_substep_s != self.max_substep_s:
            self._pieces.clear()
            self._pieces_substep_s = self.max_substep_s
        known = self._pieces.get(span)
        if known is None:
            if len(self._pieces) >= MAX_PIECES_KEPT:
                self._pieces.clear()
            n = substeps(span, self.max_substep_s)
            h = span / n
            known = self._pieces[span] = (n, h, self._piece(h, start + 0.5 * h))
        n, h, piece = known
        drive = self._drive
        for i in range(n):
            self._substep(h, start + (i + 0.5) * h, drive, piece)

    def _change_after(self, t_s: float) -> float:
        """The first time after t_s at which a push, patch, obstacle or payload starts or ends (inf: none)."""
        i = bisect.bisect_right(self._changes, t_s)
        return self._changes[i] if i < len(self._changes) else math.inf

    def _apply_due_events(self) -> None:
        added = self._timeline.take_payload(self._t)
        if added:
            self._payload_kg += added
            m, moment, xg = self._mass_properties()
            if moment <= 0.0:
                raise ValueError("payload events make the moment of inertia non-positive")
            self._set_mass(m, moment, xg)

    def _mass_properties(self) -> tuple[float, float, float]:
        """(mass, moment about the centre of gravity, centre of gravity x) with the payload at P."""
        m0, x0, i0 = self.robot.mass_kg, self.params.com_x_m, self.robot.inertia_kgm2
        m = m0 + self._payload_kg
        xg = m0 * x0 / m
        moment = i0 + m0 * (x0 - xg) ** 2 + self._payload_kg * xg**2
        return m, moment, xg

    def _set_mass(self, mass: float, moment: float, com_x: float) -> None:
        set_chassis_mass(self._body, mass, moment, com_x)
        self._mass, self._moment, self._xg = mass, moment, com_x
        self._inv_m, self._inv_i = 1.0 / mass, 1.0 / moment
        self._last_mobility: tuple[float, Mobility, Stiffness] | None = None
        p = self.params
        self._load_caster, self._load_wheel = normal_loads(mass, com_x, p.caster_pivot_m - p.caster_trail_m)
        self._caster_loaded = p.caster and self._load_caster > 0.0

    def _piece(self, h: float, t_mid: float) -> _Piece:
        """The constants of a piece with substep h; t_mid: the middle of its first substep."""
        # step(0.001) gives one substep length for long stretches (t + dt − t rounds alike)
        last = self._last_mobility
        if last is None or last[0] != h:
            mobility = wheel_mobility(h, self._big_r, self._xg, self._inv_m, self._inv_i)
            last = self._last_mobility = (h, mobility, stiffness(h, self.params, self.robot))
        # step() splits at the pushes' edges, so t_mid is inside or out for the whole piece
        push_f, push_t = self._timeline.push(t_mid)
        wheel = self.floor_mu * self._load_wheel if self.params.tyre_slips else math.inf
        return _Piece(
            last[1],
            last[2],
            push_f,
            push_t,
            tuple(patch for patch in self._patches if patch.active(self._t)),
            ((wheel, wheel), self.floor_mu * self._load_caster if self._caster_loaded else math.inf),
        )

    # --- the substep -----------------------------------------------------------------------------

    def _substep(self, h: float, t_mid: float, drive: tuple[float, float], piece: _Piece) -> None:
        """One implicit step of the wheels, tyres and caster, then one pymunk step of length h."""
        xg, inv_m, inv_i = self._xg, self._inv_m, self._inv_i
        c, s, ux, uy, om = chassis_motion(self.handles)
        caster = caster_contact(self._beta, self.params, ux, uy, om, xg) if self._caster_loaded else None
        loads = self._explicit_loads(t_mid, piece, caster)
        accel = (loads[0] * inv_m, loads[1] * inv_m, loads[2] * inv_i)
        vel, pred = wheel_contacts(h, ux, uy, om, accel, self._big_r, xg)
        limits, limit_c = self._limits_on_patches(piece, c, s, caster) if piece.patches else piece.limits
        if caster is None:
            direction, hw, row_c = None, piece.mobility.hw_no_caster, NO_CASTER_ROW
        else:
            direction, hw, row_c = caster_equation(
                h, caster, accel, piece.mobility, self._big_r, xg, inv_m, inv_i, self._caster_c_eff, limit_c
            )
        force, w_new = self._solve_contacts(h, drive, piece.stiffness, vel, pred, hw, limits, row_c, limit_c)
        self._apply_forces(h, c, s, force, loads, direction)
        self._drives.advance(h, w_new, drive, piece.stiffness)

    def _explicit_loads(
        self, t_mid: float, piece: _Piece, caster: tuple[float, ...] | None
    ) -> tuple[float, float, float]:
        """The loads known before the solve, (gx_N, gy_N) in body axes and gt_Nm about the centre
        of gravity: the scenario's τ̄d of (23) (a force against the robot axis and a torque against
        ω), its pushes (the same over the piece) and the caster's rolling resistance."""
        dist = self._dist_amp * math.sin(self._dist_freq * t_mid) if self._dist_amp else 0.0
        gx, gy, gt = -dist + piece.push_f, 0.0, -dist + piece.push_t
        if caster is None:
            return gx, gy, gt
        fx, fy, torque = caster_rolling(caster, self.params, self._load_caster, self._xg)
        return gx + fx, gy + fy, gt + torque

    def _limits_on_patches(
        self, piece: _Piece, c: float, s: float, caster: tuple[float, ...] | None
    ) -> tuple[tuple[float, float], float]:
        """piece.limits with μ from the floor under each contact; c, s: the heading's cosine and sine."""
        patches = piece.patches
        px, py = chassis_position(self.handles)
        wheels, caster_limit = piece.limits
        if self.params.tyre_slips:
            big_r, load = self._big_r, self._load_wheel
            wheels = (
                mu_under(px + s * big_r, py - c * big_r, self.floor_mu, patches) * load,
                mu_under(px - s * big_r, py + c * big_r, self.floor_mu, patches) * load,
            )
        if caster is not None:
            pcx, pcy = caster[2], caster[3]
            mu_c = mu_under(px + c * pcx - s * pcy, py + s * pcx + c * pcy, self.floor_mu, patches)
            caster_limit = mu_c * self._load_caster
        return wheels, caster_limit

    def _solve_contacts(
        self,
        h: float,
        drive: tuple[float, float],
        k: Stiffness,
        vel: tuple[float, float, float, float],
        pred: tuple[float, float, float, float],
        hw: tuple[tuple[float, ...], ...],
        limits: tuple[float, float],
        row_c: tuple[float, ...],
        limit_c: float,
    ) -> tuple[list[float], list[float]]:
        """The five contact forces and the wheel speeds after the substep, with the drives' modes
        guessed from the last substep and revised until they hold (at most MAX_MODE_PASSES)."""
        drives, r, p = self._drives, self._wheel_r, self.params
        rim = (r * drives.w[0], r * drives.w[1])
        for _ in range(MAX_MODE_PASSES):
            # a massless free wheel has no longitudinal slip, F_long = 0, and rolls with the
            # ground; free_r, free_l keep this pass's flags, which respond revises for the next
            free_r, free_l = massless = drives.massless
            tyres = (
                tyre_linearisation(0.0 if free_r else rim[0] - vel[0], -vel[1], p, limits[0]),
                tyre_linearisation(0.0 if free_l else rim[1] - vel[2], -vel[3], p, limits[1]),
            )
            coef = drives.speed_coefficients(h, drive, k)
            force = solve5(contact_rows(tyres, hw, pred, coef, massless, row_c))
            clip_to_friction(force, limits, limit_c)
            w_new, consistent = drives.respond(h, drive, coef, force)
            if free_r:
                w_new[0] = ground_speed_after(pred[0], hw[0], force) / r
            if free_l:
                w_new[1] = ground_speed_after(pred[2], hw[2], force) / r
            if consistent:
                break
        return force, w_new

    def _apply_forces(
        self,
        h: float,
        c: float,
        s: float,
        force: list[float],
        loads: tuple[float, float, float],
        caster_direction: tuple[float, float, float] | None,
    ) -> None:
        """Move what the forces act on by h: the caster wheel swivels, and pymunk steps the chassis
        under the contact forces and the explicit loads (c, s: the heading's cosine and sine)."""
        big_r, xg = self._big_r, self._xg
        f0, f1, f2, f3, f4 = force
        gx, gy, gt = loads
        fx_b = f0 + f2 + gx
        fy_b = f1 + f3 + gy
        torque = gt + (big_r * f0 - xg * f1 - big_r * f2 - xg * f3)
        if caster_direction is not None:
            ex4, ey4, z4 = caster_direction
            fx_b += ex4 * f4
            fy_b += ey4 * f4
            torque += z4 * f4
            # swivel: c_s·β' balances the trail's moment of the sideways force
            p = self.params
            self._beta += h * (-p.caster_trail_m * f4 / p.caster_swivel)
        load_and_step(self.handles, c, s, fx_b, fy_b, torque, h)
