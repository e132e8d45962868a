"""run.mcap, written with the mcap package (foxglove-sdk's writer sets the publish time to the log
time; here the publish time is the wall clock).

Messages go into zstd chunks, and a chunk is closed and flushed to the file once it holds
FLUSH_EVERY_S of wall time or of run time, whichever comes first: a host killed at any moment
leaves a file whose closed chunks, all but the last FLUSH_EVERY_S or so, any MCAP reader can read
without the summary (Foxglove too, by scanning).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from mcap.writer import CompressionType, Writer

from .channels import ChannelSpec

FLUSH_EVERY_S = 0.5
_FLUSH_NS = round(FLUSH_EVERY_S * 1e9)
LIBRARY = "neuro-robot host"


class McapSink:
    def __init__(self, path: Path, channels: Sequence[ChannelSpec]) -> None:
        self.path = path
        self._file = path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=LIBRARY)
        self._ids: dict[str, int] = {}
        schemas: dict[tuple[str, str, bytes], int] = {}
        for spec in channels:
            key = (spec.schema_name, spec.schema_encoding, spec.schema_data)
            if key not in schemas:
                schemas[key] = self._writer.register_schema(*key)
            self._ids[spec.topic] = self._writer.register_channel(
                spec.topic, spec.message_encoding, schemas[key]
            )
        self._sequence = dict.fromkeys(self._ids, 0)
        self._flushed_wall_ns: int | None = None
        self._flushed_log_ns = 0

    def write(self, topic: str, data: bytes, log_ns: int, publish_ns: int) -> None:
        seq = self._sequence[topic] = self._sequence[topic] + 1
        self._writer.add_message(self._ids[topic], log_ns, data, publish_ns, seq)
        if self._flushed_wall_ns is None:
            self._flushed_wall_ns = publish_ns
        if publish_ns - self._flushed_wall_ns >= _FLUSH_NS or log_ns - self._flushed_log_ns >= _FLUSH_NS:
            self.flush(log_ns, publish_ns)

    def flush(self, log_ns: int, publish_ns: int) -> None:
        """Close the chunk in progress and hand everything to the file."""
        self._writer.flush()
        self._flushed_wall_ns, self._flushed_log_ns = publish_ns, log_ns

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self._writer.add_metadata(name, values)
        self._file.flush()

    def attach(self, name: str, media_type: str, data: bytes, log_ns: int, create_ns: int) -> None:
        self._writer.add_attachment(create_ns, log_ns, name, media_type, data)
        self._file.flush()

    def close(self) -> None:
        self._writer.finish()
        self._file.close()
