"""PymunkPlant: the Plant interface over the space, the tyres and the drive trains, in implicit substeps.

The scenario's disturbance τ̄d(t) of (23) is a force −τ̄d1 along the axis at the centre of mass and
a torque −τ̄d2. Payload events add a point mass at P at their times, as in the analytic plant;
the mass, the centre of mass, the moment about it and the normal loads follow, the velocities stay.
A wheel load (the scenario's [[load]]) is a torque on the wheel, on its side of the backlash,
so that it reaches the chassis through the tyre and the motor through the gear.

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

Where it runs: the substep is C (sim_mcu/plants/csrc/pymunk.c, which holds its equations, built as
build/plant_pymunk.so) and calls chipmunk directly. This class builds the space, computes and
checks the constants, and meets the scenario's events between the pieces of a step; a step that
meets none runs in C from start to end, from the emulator's chunk loop without Python in between.
A substep costs about 0.5 µs, chipmunk's step included (docs/performance.md). The C evaluates its
expressions in a fixed order with no fused multiply-adds, so the trajectories are pinned floats
(tests/test_plant_pymunk_pinned.py).
No random numbers are drawn; for equal inputs the results are equal floats (pymunk is
deterministic for identical call sequences; tested).

Pose and velocity are those of the analytic plant: pose() is C as config/robot.toml places it
(com_offset_m ahead of P, 0 for the paper), not the [mass] centre of mass; velocity() is P's
speed along the axis and ω. Encoder truncation and quantisation are the emulated MCU's encoder
model's job: motor_angles_rad() is the exact motor-shaft angle.
"""

from __future__ import annotations

import bisect
import ctypes
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from model.robot import RobotParams
from model.scenario import Box, Disturbance, FloorPatch, InitialPose, Load, PayloadEvent, Push, Scenario
from sim_mcu.plants.clib import doubles
from sim_mcu.plants.interface import Timeline, check_step, substeps
from sim_mcu.plants.pymunk.config import (
    MAX_SUBSTEP_LIMIT_S,
    EffectiveParams,
    PymunkConfig,
    effective_params,
    load_pymunk_config,
)
from sim_mcu.plants.pymunk.native import STEP_IN_PIECES, PlantState, library, wire_chipmunk
from sim_mcu.plants.pymunk.space import (
    build_robot_space,
    chassis_in_wall,
    chassis_motion,
    set_chassis_mass,
    sync_obstacles,
)

GRAVITY_M_S2 = 9.81


def normal_loads(mass_kg: float, com_x_m: float, caster_contact_x_m: float) -> tuple[float, float]:
    """(caster, each wheel) floor loads in N, the centre of gravity com_x_m and the caster's
    contact caster_contact_x_m ahead of the axle: the caster carries W·x_g/L_c."""
    weight = mass_kg * GRAVITY_M_S2
    caster = weight * max(0.0, com_x_m / caster_contact_x_m)
    return caster, 0.5 * (weight - caster)


def caster_damping(p: EffectiveParams) -> float:
    """c_eff, N·s/m: the swivelling caster's sideways force per unit sideways speed."""
    cs, c_lat, e = p.caster_swivel, p.caster_c_lat, p.caster_trail_m
    return c_lat * cs / (cs + c_lat * e * e)


class PymunkPlant:
    """A pymunk chassis on two motor-driven tyred wheels and a caster; implements sim_mcu.plants.interface.Plant."""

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
        loads: Iterable[Load] = (),
        *,
        max_substep_s: float | None = None,
    ) -> None:
        self.robot = robot
        self.config = cfg = config if config is not None else load_pymunk_config()
        self.params = p = effective_params(robot, cfg)
        mu = cfg.floor.default_mu if floor_mu is None else float(floor_mu)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise ValueError(f"floor_mu must be a non-negative number, got {floor_mu!r}")
        self._patches = tuple(patch for patch in (*cfg.floor.patches, *patches) if patch.enabled)
        obstacles = tuple(obstacles)
        substep = cfg.max_substep_s if max_substep_s is None else max_substep_s
        if not (math.isfinite(substep) and 0.0 < substep <= MAX_SUBSTEP_LIMIT_S):
            raise ValueError(f"max_substep_s must be in (0, {MAX_SUBSTEP_LIMIT_S}] s, got {substep!r}")

        # Patches and boxes come and go at piece boundaries, as payload events do.
        windows = [*self._patches, *obstacles, *(cfg.walls.boxes if cfg.walls.enabled else ())]
        edges = [t for w in windows for t in (w.from_s, w.until_s) if 0.0 < t < math.inf]
        self._timeline = Timeline(payload, pushes, edges, loads)
        # every time at which step() must split or something changes; the times between are quiet
        self._changes = sorted({*self._timeline.edges, *(ev.t_s for ev in self._timeline.payload)})
        mass = robot.mass_kg
        for event in self._timeline.payload:
            mass += event.added_mass_kg
            if mass <= 0.0:
                raise ValueError(f"payload events make the mass {mass!r} kg; it must stay positive")
        dist = disturbance or Disturbance()
        self._lib = library()
        self._c = c = PlantState(
            wheel_radius_m=robot.wheel_radius_m,
            half_axle_m=robot.half_axle_m,
            gear_ratio=robot.gear_ratio,
            c_long=p.c_long,
            c_lat=p.c_lat,
            caster_pivot_m=p.caster_pivot_m,
            caster_trail_m=p.caster_trail_m,
            caster_swivel=p.caster_swivel,
            caster_c_eff=caster_damping(p),
            caster_rolling=p.caster_rolling,
            rotor_at_wheel_kgm2=p.rotor_at_wheel_kgm2,
            wheel_kgm2=p.wheel_kgm2,
            coulomb_Nm=p.coulomb_Nm,
            half_gap_rad=0.5 * p.backlash_rad,
            damping=robot.damping + p.viscous_Nms_per_rad,
            torque_gain=robot.torque_gain,
            limit_V=p.limit_V,
            dead_V=p.dead_V,
            dist_amp=dist.amplitude,
            dist_freq_rad_s=dist.frequency_rad_s,
            max_substep_s=substep,
            floor_mu=mu,
            beta_rad=cfg.caster.initial_angle_rad,  # the caster wheel's angle to the body x axis
            tyre_slips=p.tyre_slips,
        )
        # with no backlash the gear is rigid: engaged, and side stays 0
        c.engaged[0] = c.engaged[1] = p.backlash_rad == 0.0
        # a wheel turns freely with no inertia (gear open, no wheel inertia): F_long = 0
        c.massless[0] = c.massless[1] = p.backlash_rad != 0.0 and p.wheel_kgm2 == 0.0
        self._error: BaseException | None = None
        self._pieces_callback = STEP_IN_PIECES(self._step_in_pieces)  # kept alive with the plant
        c.step_in_pieces = ctypes.cast(self._pieces_callback, ctypes.c_void_p).value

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
        wire_chipmunk(c, self.handles.cp_space, self.handles.cp_chassis)
        if chassis_in_wall(self.handles):
            raise ValueError(
                f"the robot's initial pose ({x!r}, {y!r}, {theta!r}) puts its chassis into a wall "
                "of config/pymunk.toml"
            )
        self._set_mass(m, moment, com_x)

        self._apply_due_events()
        self._hold_until_next_change()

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
            scenario.loads,
            **options,
        )

    # --- Plant interface -------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Plant time in seconds, 0 at construction."""
        return self._c.t_s

    @property
    def mass_kg(self) -> float:
        """The robot's mass now, payload included."""
        return self._mass

    @property
    def max_substep_s(self) -> float:
        """The longest substep, s."""
        return self._c.max_substep_s

    @property
    def floor_mu(self) -> float:
        """The floor's friction coefficient off the patches."""
        return self._c.floor_mu

    def step(self, dt_s: float, u_r_V: float, u_l_V: float) -> None:
        """Advance by dt_s with the motor voltages (right, left) held; splits at payload events,
        at the starts and ends of pushes and loads and where patches and obstacles come and go."""
        check_step(dt_s, u_r_V, u_l_V, self.robot.supply_V)
        if self._lib.pp_step(self._c, dt_s, u_r_V, u_l_V):
            raise self.take_native_error()

    def native_step(self) -> tuple[int, int]:
        """(pp_machine_step, this plant's C state): the emulator's chunk loop steps the plant
        without coming back to Python, except for a step that meets an event (sim_mcu.machine)."""
        return ctypes.cast(self._lib.pp_machine_step, ctypes.c_void_p).value, ctypes.addressof(self._c)

    def take_native_error(self) -> BaseException:
        """What failed the last C step, now cleared: the exception _step_in_pieces raised, or
        the state having become inf or NaN."""
        error, self._error = self._error, None
        return error if error is not None else self._diverged()

    def _diverged(self) -> ValueError:
        return ValueError(
            f"the pymunk plant's state is not finite at t = {self._c.t_s:.6f} s (a contact solve "
            "with no solution, or a parameter far out of range)"
        )

    def motor_angles_rad(self) -> tuple[float, float]:
        """Cumulative motor-shaft angles (right, left), the encoder side of the gear and its backlash."""
        n, phi_m = self.robot.gear_ratio, self._c.phi_m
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
        th_w = self._c.th_w
        return (th_w[0], th_w[1])

    def gear_gap_rad(self) -> tuple[float, float]:
        """Motor angle / N − wheel angle (right, left): within ±backlash/2, + when driving forward."""
        phi_m, th_w = self._c.phi_m, self._c.th_w
        return (phi_m[0] - th_w[0], phi_m[1] - th_w[1])

    def slip_m_s(self) -> tuple[float, float]:
        """Rim speed − ground speed of the contact point along the wheel (right, left), m/s."""
        _, _, ux, _, om = chassis_motion(self.handles)
        big_r, r, w = self.robot.half_axle_m, self.robot.wheel_radius_m, self._c.w
        return (r * w[0] - (ux + om * big_r), r * w[1] - (ux - om * big_r))

    @property
    def caster_angle_rad(self) -> float:
        """Caster wheel angle to the robot axis (0 = trailing straight behind its pivot)."""
        return self._c.beta_rad

    # --- time: pieces and events ---------------------------------------------------------------

    def _step_in_pieces(self, dt_s: float) -> int:
        """pp_step's way out for a step that meets an event: integrate it piece by piece in C,
        taking the payload and moving the obstacles at each piece's end. 0, or 1 with the
        exception kept for take_native_error."""
        try:
            c = self._c
            for start, stop in self._timeline.pieces(c.t_s, c.t_s + dt_s):
                if stop > start:
                    # step() splits at the pushes' and loads' edges, so the middle of the first
                    # substep is inside or out for the whole piece
                    h = (stop - start) / substeps(stop - start, c.max_substep_s)
                    self._hold(start + 0.5 * h)
                    if self._lib.pp_integrate(c, start, stop):
                        raise self._diverged()
                c.t_s = stop
                self._apply_due_events()
                sync_obstacles(self.handles, stop)
            self._hold_until_next_change()
        except BaseException as exc:  # noqa: BLE001 - raised again by step() or the emulator
            self._error = exc
            return 1
        return 0

    def _hold(self, t_s: float) -> None:
        """Give the C substep what holds over the piece around t_s (nothing changes inside it):
        the pushes, the wheel loads, the floor patches there (from the piece's start) and the
        friction limits."""
        c = self._c
        c.push_f_N, c.push_t_Nm = self._timeline.push(t_s)
        c.load_Nm[0], c.load_Nm[1] = self._timeline.load(t_s)
        active = [patch for patch in self._patches if patch.active(c.t_s)]
        # PP_PATCH_DOUBLES each, kept alive here while C points into them
        self._patch_array = doubles([v for patch in active for v in (*patch.min_m, *patch.max_m, patch.mu)])
        c.patches = ctypes.cast(self._patch_array, ctypes.POINTER(ctypes.c_double))
        c.n_patches = len(active)
        c.limit_wheel_N = c.floor_mu * c.load_wheel_N if self.params.tyre_slips else math.inf
        c.limit_caster_N = c.floor_mu * c.load_caster_N if c.caster_loaded else math.inf

    def _hold_until_next_change(self) -> None:
        """What holds from now until the next change, for the steps pp_step takes alone."""
        c = self._c
        self._hold(c.t_s)
        i = bisect.bisect_right(self._changes, c.t_s)
        c.next_change_s = self._changes[i] if i < len(self._changes) else math.inf

    def _apply_due_events(self) -> None:
        added = self._timeline.take_payload(self._c.t_s)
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
        self._mass = mass
        c, p = self._c, self.params
        c.xg_m, c.inv_m, c.inv_i = com_x, 1.0 / mass, 1.0 / moment
        c.h_s = 0.0  # the mobility changed: recomputed at the next substep
        c.load_caster_N, c.load_wheel_N = normal_loads(mass, com_x, p.caster_pivot_m - p.caster_trail_m)
        if c.load_wheel_N < 0.0:
            raise ValueError(
                f"payload events put the centre of gravity {com_x:.4g} m ahead of the axle, beyond the "
                "caster's contact point: the robot would tip over onto it"
            )
        c.caster_loaded = p.caster and c.load_caster_N > 0.0
