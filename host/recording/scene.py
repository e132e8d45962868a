"""The 2-D scene of a run as foxglove.SceneUpdate: the reference path, the robot's trail and its
body. The body and a reference marker sit in the frames "robot" and "reference", which /tf moves;
the trail comes in pieces, one entity per TRAIL_EVERY_S of run time, each kept for good, so that
no message grows with the run."""

from __future__ import annotations

from collections.abc import Sequence

from foxglove import messages as fm

from host.recording.channels import REFERENCE_FRAME, ROBOT_FRAME, WORLD
from host.recording.payloads import timestamp
from model.scenario import Reference
from model.trajectory import reference_at

TRAIL_EVERY_S = 0.5  # run time covered by one piece of the trail
STATIC_EVERY_S = 5.0  # the path and the body are sent again this often, for a live view joining late
PATH_STEP_S = 0.25  # the reference path is drawn through the reference at these times
BODY_HEIGHT_M = 0.05

_GREY = fm.Color(r=0.6, g=0.6, b=0.6, a=1.0)
_BLUE = fm.Color(r=0.2, g=0.5, b=1.0, a=1.0)
_ORANGE = fm.Color(r=1.0, g=0.55, b=0.1, a=1.0)

XY = tuple[float, float]


def reference_path(reference: Reference, duration_s: float, step_s: float = PATH_STEP_S) -> list[XY]:
    """The reference's (x, y) in m from t = 0 to duration_s, every step_s."""
    steps = max(1, round(duration_s / step_s))
    points = (reference_at(reference, duration_s * k / steps) for k in range(steps + 1))
    return [(r.x_m, r.y_m) for r in points]


def _line(points: Sequence[XY], color: fm.Color, thickness_m: float) -> fm.LinePrimitive:
    return fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineStrip,
        thickness=thickness_m,
        points=[fm.Point3(x=x, y=y, z=0.0) for x, y in points],
        color=color,
    )


def _arrow(length_m: float, color: fm.Color) -> fm.ArrowPrimitive:
    """Along the frame's x axis: the heading."""
    return fm.ArrowPrimitive(
        shaft_length=0.7 * length_m,
        shaft_diameter=0.08 * length_m,
        head_length=0.3 * length_m,
        head_diameter=0.2 * length_m,
        color=color,
    )


def static_scene(t_ns: int, path: Sequence[XY], half_axle_m: float) -> bytes:
    """The reference path in "world", the robot's body in "robot" (a box as wide as the axle with
    an arrow ahead), an arrow in "reference"."""
    stamp = timestamp(t_ns)
    width = 2.0 * half_axle_m
    body = fm.CubePrimitive(
        size=fm.Vector3(x=width, y=width, z=BODY_HEIGHT_M), color=fm.Color(r=0.2, g=0.5, b=1.0, a=0.5)
    )
    return fm.SceneUpdate(
        entities=[
            fm.SceneEntity(
                timestamp=stamp, frame_id=WORLD, id="reference_path", lines=[_line(path, _GREY, 0.005)]
            ),
            fm.SceneEntity(
                timestamp=stamp,
                frame_id=ROBOT_FRAME,
                id="robot_body",
                frame_locked=True,
                cubes=[body],
                arrows=[_arrow(1.5 * width, _BLUE)],
            ),
            fm.SceneEntity(
                timestamp=stamp,
                frame_id=REFERENCE_FRAME,
                id="reference_marker",
                frame_locked=True,
                arrows=[_arrow(width, _ORANGE)],
            ),
        ]
    ).encode()


def trail_piece(t_ns: int, index: int, points: Sequence[XY]) -> bytes:
    """Piece index of the robot's trail, through points (x, y) in m."""
    entity = fm.SceneEntity(
        timestamp=timestamp(t_ns), frame_id=WORLD, id=f"trail/{index}", lines=[_line(points, _BLUE, 0.004)]
    )
    return fm.SceneUpdate(entities=[entity]).encode()
