"""`python -m host replay RUN.mcap --to-device PORT`: the recorded host -> MCU bytes, sent to a
device at the recorded times (each chunk at its recorded offset from the first), and what the
device sends back compared with what the recorded MCU sent: a regression test of a firmware
against a real run.

The device's frames are compared one by one, in order, field by field, with the recorded ones,
but for INFO's boot_id (the device's, not its behaviour) and SAMPLE's encoder counts (the robot's
motion, which commands replayed a few milliseconds off, or a real robot on another day, do not
repeat to the count: their largest difference is shown). Exit codes: 0 identical, 1 a
difference (the first is shown), 2 bad input or a port that cannot be opened.
"""

from __future__ import annotations

import collections
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import protocol as p
from host.recording.channels import WIRE_TO_HOST, WIRE_TO_MCU
from host.recording.mcap_reader import RecordingError, read_recording
from host.recording.payloads import NS_PER_S
from protocol.link import LinkError, RobotLink, count_delta

EXIT_OK, EXIT_DIFFERENT, EXIT_USAGE = 0, 1, 2
SETTLE_S = 0.5  # after the last chunk, the device's last answers are awaited this long

Frame = tuple[int, p.Message]


NOT_COMPARED = {p.Info: ("boot_id",), p.Sample: ("count_r", "count_l")}


def comparable(frame: Frame) -> tuple[str, int, dict[str, int]]:
    """A frame as compared: its type name, its seq and its fields but those NOT_COMPARED."""
    seq, msg = frame
    skip = NOT_COMPARED.get(type(msg), ())
    fields = {k: v for k, v in vars(msg).items() if k not in skip}
    return p.LAYOUTS[type(msg)].name, seq, fields


def largest_count_difference(expected: Sequence[Frame], got: Sequence[Frame]) -> int:
    """The largest difference of an encoder count between SAMPLEs at the same place, in counts."""
    pairs = [(a, b) for (_, a), (_, b) in zip(expected, got, strict=False)]
    diffs = [
        abs(count_delta(getattr(a, k), getattr(b, k)))
        for a, b in pairs
        if isinstance(a, p.Sample) and isinstance(b, p.Sample)
        for k in ("count_r", "count_l")
    ]
    return max(diffs, default=0)


def counts(frames: Sequence[Frame]) -> str:
    by_type = collections.Counter(p.LAYOUTS[type(m)].name for _, m in frames)
    return ", ".join(f"{n:,} {name}" for name, n in by_type.most_common())


def to_device(mcap: Path, port: str, baud: int) -> int:
    try:
        recording = read_recording(mcap, {WIRE_TO_HOST, WIRE_TO_MCU})
    except RecordingError as exc:
        return _usage(exc)
    recording.warn_if_cut("replay")
    sends = recording.chunks(WIRE_TO_MCU)
    if not sends:
        return _usage(f"{mcap}: the recording has no host -> MCU bytes")
    expected = p.Decoder("host").feed(b"".join(data for _, data in recording.chunks(WIRE_TO_HOST)))
    sent = p.Decoder("mcu").feed(b"".join(data for _, data in sends))
    try:
        with RobotLink(port, baud) as link:
            got = _send_at_recorded_times(link, sends)
    except LinkError as exc:
        return _usage(exc)
    span_s = (sends[-1][0] - sends[0][0]) / NS_PER_S
    print(f"sent {len(sent):,} frames ({counts(sent)}) at the recorded times over {span_s:.1f} s")
    print(f"the device sent {len(got):,} frames ({counts(got)}); the recorded MCU {len(expected):,}")
    print(f"encoder counts: largest difference {largest_count_difference(expected, got)} (not compared)")
    for k, (a, b) in enumerate(zip(expected, got, strict=False)):
        if comparable(a) != comparable(b):
            print(f"first difference at frame {k + 1:,}: recorded {_show(a)}, device {_show(b)}")
            return EXIT_DIFFERENT
    if len(expected) != len(got):
        print("identical up to the end of the shorter")
        return EXIT_DIFFERENT
    print("identical to the recording (boot_id and encoder counts aside)")
    return EXIT_OK


def _send_at_recorded_times(link: RobotLink, sends: Sequence[tuple[int, bytes]]) -> list[Frame]:
    """Every frame the device sent while the chunks went out, and SETTLE_S after."""
    got: list[Frame] = []
    start, first_ns = time.monotonic(), sends[0][0]
    for at_ns, data in sends:
        due = start + (at_ns - first_ns) / NS_PER_S
        got += link.drain(max(0.0, due - time.monotonic()))  # reads the device while it waits
        link.send_raw(data)
    return got + link.drain(SETTLE_S)


def _show(frame: Frame) -> str:
    name, seq, fields = comparable(frame)
    return f"{name} seq {seq} " + " ".join(f"{k} {v}" for k, v in fields.items())


def _usage(exc: object) -> int:
    print(f"host replay: error: {exc}", file=sys.stderr)
    return EXIT_USAGE
