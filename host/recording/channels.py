"""The channels of a run's recording (run.mcap) and of its live view: one list, for both.

Our own messages are JSON with a JSON Schema each; the pose, the reference, the transforms, the
scene and the events are Foxglove's well-known types in their protobuf encoding, with the schemas
foxglove-sdk ships, so that Foxglove's panels show them as they are.

Log time is the MCU's time (the run time of the SAMPLE being answered: tick × period, 0 at the
first SAMPLE); publish time is the wall clock.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

from foxglove import messages as fm

import protocol as p
from protocol.messages import field_names

WIRE_TO_MCU = "/wire/host_to_mcu"
WIRE_TO_HOST = "/wire/mcu_to_host"
FRAMES = "/frames/"  # + the frame type's name in SPEC §3: /frames/SAMPLE, /frames/PWM, ...
POSE = "/pose"  # the odometry pose, in frame "world"
REFERENCE = "/reference"  # the reference pose, in frame "world"
TF = "/tf"  # world -> robot and world -> reference
SCENE = "/scene"  # reference path, robot trail, robot body
CONTROLLER = "/controller"  # the log row: one message per SAMPLE, log.csv's columns
LINK = "/link"  # the loop's link statistics, every LINK_EVERY_S of run time
EVENTS = "/events"  # link events and errors

WORLD, ROBOT_FRAME, REFERENCE_FRAME = "world", "robot", "reference"

# Beside the channels: metadata records and attachments (the run's config and scenario files by
# their role, then summary.json).
RUN_METADATA = "neuro_robot.run"  # the run's facts; "format" tells a recording of ours
RUN_FORMAT = "1"
OUTCOME_METADATA = "neuro_robot.outcome"
CONFIG_FILES = ("controller.toml", "robot.toml", "trajectory.toml", "scenario.toml")
SUMMARY_ATTACHMENT = "summary.json"

# What each log column is, in SI units; the controller's own columns are described as "internal".
COLUMNS = {
    "tick": "the SAMPLE's tick (periods since CONFIG, wraps at 65536)",
    "seq": "the SAMPLE's frame seq, echoed by the PWM",
    "count_r": "right encoder count (wrapping 16-bit)",
    "count_l": "left encoder count (wrapping 16-bit)",
    "status": "the SAMPLE's status bits (1 watchdog, 2 clamped, 4 late, 8 rx error)",
    "lost": "SAMPLEs lost on the wire so far (tick gaps)",
    "t": "run time, s (tick x period, 0 at the first SAMPLE)",
    "x": "odometry x, m",
    "y": "odometry y, m",
    "theta": "odometry heading, rad",
    "xr": "reference x, m",
    "yr": "reference y, m",
    "thetar": "reference heading, rad",
    "e1": "tracking error e1 (25), m",
    "e2": "tracking error e2 (25), m",
    "e3": "tracking error e3 (25), rad",
    "vc": "kinematic command vc (26), m/s",
    "wc": "kinematic command omega_c (26), rad/s",
    "v": "encoders' mean speed over the last interval, m/s",
    "w": "encoders' mean turn rate over the last interval, rad/s",
    "U1": "adapted weight U1 (m), kg",
    "U2": "adapted weight U2 (I), kg m^2",
    "U3": "adapted weight U3 (m d^2), kg m^2",
    "psi1": "filter state Psi1 (35)",
    "psi2": "filter state Psi2 (35)",
    "ec1": "velocity error ec1, m/s",
    "ec2": "velocity error ec2, rad/s",
    "u_r_demand": "right motor voltage demanded, V",
    "u_l_demand": "left motor voltage demanded, V",
    "u_r": "right motor voltage the duty gives, V",
    "u_l": "left motor voltage the duty gives, V",
    "duty_r": "right duty sent in the PWM (steps of pwm_max)",
    "duty_l": "left duty sent in the PWM (steps of pwm_max)",
    "saturated": "1 when a demanded voltage exceeded the supply",
}

LINK_STATS = {
    "lost_samples": "SAMPLEs lost on the wire (tick gaps)",
    "skipped_samples": "SAMPLEs read late and skipped for a newer one",
    "late_flags": "SAMPLEs whose status says the previous PWM came late",
    "watchdog_flags": "SAMPLEs taken while the watchdog held the motors",
    "clamped_flags": "SAMPLEs whose status says a duty was clamped",
    "reboots": "MCU reboots detected",
    "rx_frames": "frames the host decoded",
    "rx_errors": "frames the host dropped (CRC, framing, type, length)",
    "lost_frames": "frames missing from the MCU's seq",
    "latency_ms": "the last SAMPLE read -> PWM written, ms (wall clock)",
}


@dataclass(frozen=True)
class ChannelSpec:
    topic: str
    message_encoding: str  # "json" or "protobuf"
    schema_name: str
    schema_encoding: str  # "jsonschema" or "protobuf"
    schema_data: bytes


def _json_channel(topic: str, title: str, description: str, properties: dict[str, dict]) -> ChannelSpec:
    schema = {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }
    return ChannelSpec(topic, "json", title, "jsonschema", json.dumps(schema).encode())


def _foxglove_channel(topic: str, message_type: type) -> ChannelSpec:
    schema = message_type.get_schema()
    return ChannelSpec(topic, "protobuf", schema.name, schema.encoding, schema.data)


def _wire_channel(topic: str, direction: str) -> ChannelSpec:
    data = {"type": "string", "contentEncoding": "base64", "description": "the bytes, base64"}
    return _json_channel(
        topic,
        "neuro_robot.WireBytes",
        f"one read or write of the serial port, {direction}, as the bytes went; publish time: when",
        {"data": data},
    )


def _frame_channel(cls: type) -> ChannelSpec:
    layout = p.LAYOUTS[cls]
    direction = "host -> MCU" if layout.to_mcu else "MCU -> host"
    fields = {"seq": {"type": "integer", "description": "frame seq"}}
    fields.update({name: {"type": "integer"} for name in field_names(cls)})
    return _json_channel(
        FRAMES + layout.name,
        f"neuro_robot.frame.{layout.name}",
        f"a decoded {layout.name} frame ({direction}), protocol/SPEC.md section 3",
        fields,
    )


def run_channels(columns: Sequence[str]) -> tuple[ChannelSpec, ...]:
    """Every channel of a run whose log has these columns."""
    numbers = {c: {"type": "number", "description": COLUMNS.get(c, "controller internal")} for c in columns}
    stats = {k: {"type": "number", "description": d} for k, d in LINK_STATS.items()}
    return (
        _wire_channel(WIRE_TO_MCU, "host -> MCU"),
        _wire_channel(WIRE_TO_HOST, "MCU -> host"),
        *(_frame_channel(cls) for cls in p.LAYOUTS),
        _foxglove_channel(POSE, fm.PoseInFrame),
        _foxglove_channel(REFERENCE, fm.PoseInFrame),
        _foxglove_channel(TF, fm.FrameTransforms),
        _foxglove_channel(SCENE, fm.SceneUpdate),
        _json_channel(
            CONTROLLER,
            "neuro_robot.ControllerState",
            "one SAMPLE answered: the row of log.csv (its columns in order), SI units",
            numbers,
        ),
        _json_channel(LINK, "neuro_robot.LinkStats", "the loop's link statistics so far", stats),
        _foxglove_channel(EVENTS, fm.Log),
    )
