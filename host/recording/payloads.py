"""The payloads of the channels in host/recording/channels.py: pure functions from what the loop has to the
bytes of one message."""

from __future__ import annotations

import base64
import json
import math

from foxglove import messages as fm

import protocol as p
from host.control.odometry import Pose
from host.recording.channels import REFERENCE_FRAME, ROBOT_FRAME, WORLD

NS_PER_S = 1_000_000_000
# Made once: json.dumps builds a new encoder on every call that is given an option.
_STRICT_JSON = json.JSONEncoder(allow_nan=False)


def ns(t_s: float) -> int:
    """Seconds to integer nanoseconds, MCAP's and Foxglove's time unit."""
    return round(t_s * NS_PER_S)


def timestamp(t_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=t_ns // NS_PER_S, nsec=t_ns % NS_PER_S)


def json_bytes(message: dict[str, object]) -> bytes:
    """Strict JSON; a NaN or infinity, which strict JSON has no word for, is written as Python
    writes it (NaN, Infinity), so nothing is lost and Python's reader still takes it back."""
    try:
        return _STRICT_JSON.encode(message).encode()
    except ValueError:
        return json.dumps(message).encode()


def wire(data: bytes) -> bytes:
    """json_bytes({"data": base64 of data}), written out: base64 has nothing JSON escapes."""
    return b'{"data": "' + base64.b64encode(data) + b'"}'


def wire_data(message: dict[str, str]) -> bytes:
    """The bytes of a wire message, read back."""
    return base64.b64decode(message["data"])


def frame(seq: int, msg: p.Message) -> bytes:
    return json_bytes({"seq": seq, **vars(msg)})


def _turn(theta_rad: float) -> fm.Quaternion:
    """A turn about z by theta."""
    half = 0.5 * theta_rad
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))


def _pose(x_m: float, y_m: float, theta_rad: float) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x_m, y=y_m, z=0.0), orientation=_turn(theta_rad))


def pose_in_frame(t_ns: int, pose: Pose) -> bytes:
    return fm.PoseInFrame(timestamp=timestamp(t_ns), frame_id=WORLD, pose=_pose(*pose)).encode()


def transforms(t_ns: int, robot: Pose, reference: Pose) -> bytes:
    """world -> robot (odometry) and world -> reference."""
    stamp = timestamp(t_ns)

    def transform(child: str, pose: Pose) -> fm.FrameTransform:
        x_m, y_m, theta_rad = pose
        return fm.FrameTransform(
            timestamp=stamp,
            parent_frame_id=WORLD,
            child_frame_id=child,
            translation=fm.Vector3(x=x_m, y=y_m, z=0.0),
            rotation=_turn(theta_rad),
        )

    return fm.FrameTransforms(
        transforms=[transform(ROBOT_FRAME, robot), transform(REFERENCE_FRAME, reference)]
    ).encode()


def log(t_ns: int, level: fm.LogLevel, text: str) -> bytes:
    return fm.Log(timestamp=timestamp(t_ns), level=level, message=text, name="host").encode()
