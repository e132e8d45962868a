"""A run.mcap read back, for `host replay` and `host export`, with the mcap package's stream reader
(every record in file order: the order the host wrote them in).

A missing file, a file that is not MCAP or an MCAP file from something else is a RecordingError
with one line saying what it is. A recording of ours cut off before its end (a host killed with
SIGKILL: no footer, no summary, the last record unfinished) or damaged inside is read up to
there: the stream reader needs no footer, unlike the mcap package's make_reader, SeekingReader
and NonSeekingReader, which give nothing from such a file. Its `cut` then says how much it got.
"""

from __future__ import annotations

import json
import struct
import sys
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader

from host.recording.channels import CONTROLLER, RUN_FORMAT, RUN_METADATA
from host.recording.payloads import NS_PER_S, wire_data

MAGIC = b"\x89MCAP0\r\n"
RECORD_LIMIT_BYTES = 1 << 28  # no record of ours comes near; a damaged length must not fill memory
# What the mcap package's parser raises on bytes that are not what they claim to be.
PARSE_ERRORS = (McapError, struct.error, ValueError, RuntimeError, zstandard.ZstdError)


class RecordingError(Exception):
    """The file is not a complete recording of `python -m host run`; the message says why."""


@dataclass
class Recording:
    path: Path
    facts: dict[str, str]  # the run's metadata (channels.RUN_METADATA)
    attachments: dict[str, bytes]
    messages: dict[str, list[Message]] = field(default_factory=dict)  # by topic, as written
    cut: str | None = None  # the file ended early: why, and what was read of it

    def warn_if_cut(self, command: str) -> None:
        if self.cut is not None:
            print(f"host {command}: warning: {self.path}: {self.cut}", file=sys.stderr, flush=True)

    def json(self, topic: str) -> list[dict]:
        return [json.loads(m.data) for m in self.messages.get(topic, [])]

    def chunks(self, topic: str) -> list[tuple[int, bytes]]:
        """A wire channel's chunks: (publish time in ns, when it was read or written; the bytes)."""
        return [(m.publish_time, wire_data(json.loads(m.data))) for m in self.messages.get(topic, [])]


def read_recording(path: Path, topics: Collection[str]) -> Recording:
    """The recording at path, keeping the messages of these topics only."""
    try:
        with path.open("rb") as f:
            if f.read(len(MAGIC)) != MAGIC:
                raise RecordingError(f"{path}: not an MCAP file")
            f.seek(0)
            return _read(path, f, set(topics))
    except OSError as exc:
        raise RecordingError(f"{path}: {exc.strerror or exc}") from None


def _read(path: Path, f, topics: set[str]) -> Recording:
    channels: dict[int, str] = {}
    messages: dict[str, list[Message]] = {t: [] for t in topics}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    ended, damage = False, None
    try:
        for record in StreamReader(f, record_size_limit=RECORD_LIMIT_BYTES).records:
            if isinstance(record, Message):
                topic = channels.get(record.channel_id)
                if topic in messages:
                    messages[topic].append(record)
            elif isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Metadata):
                metadata[record.name] = record.metadata
            elif isinstance(record, Attachment):
                attachments[record.name] = record.data
            elif isinstance(record, Footer):
                ended = True
    except EndOfFile:
        pass
    except PARSE_ERRORS as exc:
        if RUN_METADATA not in metadata:
            raise RecordingError(f"{path}: not a readable MCAP file ({exc})") from None
        damage = exc  # ours, so damaged or cut inside a record: what came before it stands
    facts = metadata.get(RUN_METADATA)
    if facts is None or facts.get("format") != RUN_FORMAT:
        raise RecordingError(
            f"{path}: an MCAP file, but not a recording of `python -m host run` (no {RUN_METADATA} metadata)"
        )
    recording = Recording(path, facts, attachments, messages)
    if damage is not None:
        recording.cut = f"damaged or cut off inside a record ({damage}); {_read_up_to_there(messages)}"
    elif not ended:
        recording.cut = f"cut off before its end (was the host killed?); {_read_up_to_there(messages)}"
    return recording


def _read_up_to_there(messages: dict[str, list[Message]]) -> str:
    """How much of a cut-off file was read."""
    rows = messages.get(CONTROLLER)
    if rows is None:
        return "read up to there"
    if not rows:
        return "read up to there: no samples"
    return f"read up to there: {len(rows):,} samples, to t = {rows[-1].log_time / NS_PER_S:.3f} s"
