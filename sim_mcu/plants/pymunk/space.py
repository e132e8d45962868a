"""The pymunk space: the chassis body and outline, the walls and obstacles.

A top view, no gravity in the plane. One dynamic body, the chassis: mass m and moment I
(config/robot.toml; I taken about the centre of mass), origin at the axle midpoint P, body x along
the robot axis, centre of mass x_g ahead of P ([mass]; payload moves it). A rectangular collision
outline ([chassis]) meets static wall segments and boxes ([walls], and the scenario's
[[obstacle]]s, each there only within its from_s..until_s). The wheels and the caster are not
bodies: the plant computes their floor forces and applies them to the chassis before each step.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import pymunk

# chipmunk's C functions, which pymunk's Body properties wrap (pymunk internals, as in native.py)
from pymunk._chipmunk_cffi import lib as _cp

from model.scenario import Box
from sim_mcu.plants.pymunk.config import PymunkConfig


class RobotSpace(NamedTuple):
    """What build_robot_space returns: the space and the handles the plant steps and reads."""

    space: pymunk.Space
    chassis: pymunk.Body  # origin at the axle midpoint P, body x along the robot axis
    outline: pymunk.Poly  # the chassis collision shape
    walls: tuple[pymunk.Shape, ...]  # every static shape, in the space or not
    timed: tuple[tuple[Box, pymunk.Shape], ...]  # boxes there only for a while
    # chipmunk's cpSpace* and cpBody* of space and chassis, for the C substep: pymunk's Space.step
    # adds only the bookkeeping for callbacks and for adding or removing during a step, which
    # this space never has
    cp_space: Any
    cp_chassis: Any


def build_robot_space(
    cfg: PymunkConfig,
    mass_kg: float,
    moment_kgm2: float,
    com_x_m: float,
    pose_p: tuple[float, float, float],
    obstacles: tuple[Box, ...] = (),
) -> RobotSpace:
    """A top-view pymunk space (no gravity in the plane) with the chassis at pose_p, the walls of
    cfg and the scenario's obstacles; boxes with a time window are in the space only if they
    are there at t = 0 (sync_obstacles adds and removes them as their windows open and close).

    The chassis body's origin is the axle midpoint P (body.position is P, body.angle the heading);
    its centre of gravity is com_x_m ahead of P; mass_kg and moment_kgm2 (about the centre of
    gravity) are set on the body, the collision shape carries no mass. The wheels and the caster
    are not pymunk bodies: their forces are applied to the chassis by the plant.
    """
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = 1.0
    space.collision_slop = 5e-4  # m of allowed overlap (pymunk's default, 0.1, is for pixels)
    body = pymunk.Body(mass_kg, moment_kgm2)
    body.center_of_gravity = (com_x_m, 0.0)
    x, y, theta = pose_p
    body.angle = theta  # before the position: setting the angle rotates about the centre of gravity
    body.position = (x, y)
    ch = cfg.chassis
    half_w = 0.5 * ch.width_m
    outline = pymunk.Poly(
        body, [(ch.front_m, -half_w), (ch.front_m, half_w), (-ch.rear_m, half_w), (-ch.rear_m, -half_w)]
    )
    outline.friction = ch.wall_friction
    outline.elasticity = 0.0
    space.add(body, outline)
    walls: list[pymunk.Shape] = []
    boxes = list(obstacles)
    if cfg.walls.enabled:
        radius = 0.5 * cfg.walls.thickness_m
        walls += [pymunk.Segment(space.static_body, a, b, radius) for a, b in cfg.walls.segments]
        boxes += cfg.walls.boxes
    timed = []
    for box in boxes:
        c, s = math.cos(box.angle_rad), math.sin(box.angle_rad)
        hx, hy = 0.5 * box.size_m[0], 0.5 * box.size_m[1]
        corners = [(sx * hx, sy * hy) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        cx, cy = box.center_m
        shape = pymunk.Poly(space.static_body, [(cx + c * u - s * v, cy + s * u + c * v) for u, v in corners])
        walls.append(shape)
        if box.from_s > 0.0 or box.until_s < math.inf:
            timed.append((box, shape))
    for shape in walls:
        shape.friction = ch.wall_friction
        shape.elasticity = 0.0
    timed_shapes = {id(shape) for _, shape in timed}
    space.add(*[w for w in walls if id(w) not in timed_shapes], *[w for b, w in timed if b.active(0.0)])
    return RobotSpace(space, body, outline, tuple(walls), tuple(timed), space._space, body._body)


def chassis_in_wall(handles: RobotSpace) -> bool:
    """Whether the chassis outline overlaps any wall or obstacle in the space."""
    walls = set(handles.walls)
    return any(hit.shape in walls for hit in handles.space.shape_query(handles.outline))


def sync_obstacles(handles: RobotSpace, t_s: float) -> None:
    """Put in the space exactly the timed boxes that are there at t_s."""
    space = handles.space
    present = space.shapes  # a view
    for box, shape in handles.timed:
        if box.active(t_s) and shape not in present:
            space.add(shape)
        elif not box.active(t_s) and shape in present:
            space.remove(shape)


def set_chassis_mass(body: pymunk.Body, mass_kg: float, moment_kgm2: float, com_x_m: float) -> None:
    """Give the chassis a new mass, moment (about the centre of gravity) and centre of gravity
    com_x_m ahead of P; P's position and the velocity of the new centre of gravity stay."""
    pos = body.position
    vel = body.velocity_at_local_point((com_x_m, 0.0))
    body.mass = mass_kg
    body.moment = moment_kgm2
    body.center_of_gravity = (com_x_m, 0.0)
    body.position = pos
    body.velocity = vel


def chassis_motion(handles: RobotSpace) -> tuple[float, float, float, float, float]:
    """(cos θ, sin θ, ux_m_s, uy_m_s, omega_rad_s): the heading, the centre of gravity's velocity
    in body axes and the turn rate."""
    body = handles.cp_chassis
    th = _cp.cpBodyGetAngle(body)
    c, s = math.cos(th), math.sin(th)
    v_world = _cp.cpBodyGetVelocity(body)
    vx, vy = v_world.x, v_world.y
    return c, s, c * vx + s * vy, -s * vx + c * vy, _cp.cpBodyGetAngularVelocity(body)
