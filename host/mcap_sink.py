"""run.mcap, written with the mcap package (foxglove-sdk's writer sets the publish time to the log
time; here the publish time is the wall clock).

Messages go into zstd chunks, and a chunk is closed and flushed to the file once it holds
FLUSH_EVERY_S of wall time or of run time, whichever comes first: a host killed at any moment
leaves a file whose closed chunks, all but the last FLUSH_EVERY_S or so, any MCAP reader can read
without the summary (Foxglove too, by scanning).

The writer keeps one chunk index per chunk for the summary, about 1 KB each, which would grow an
hour's run by 7-9 MB; here each goes to an unnamed temporary file as its chunk closes, and comes
back when the summary is written (the file is the same byte for byte).
"""

from __future__ import annotations

import struct
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer

from .channels import ChannelSpec

FLUSH_EVERY_S = 0.5
_FLUSH_NS = round(FLUSH_EVERY_S * 1e9)
LIBRARY = "neuro-robot host"
_RECORD_HEAD = struct.Struct("<BQ")


class _Serialized:
    """One record, already serialized, that writes itself into a RecordBuilder as it was."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, builder: RecordBuilder) -> None:
        builder.write(self.data)


class SpilledChunkIndexes:
    """Stands in for the Writer's list of chunk indexes: append serializes the index to a
    temporary file, iteration gives the records back in order for the summary."""

    def __init__(self) -> None:
        self._file = tempfile.TemporaryFile()  # noqa: SIM115 (closed by close(), with the sink)
        self._count = 0

    def append(self, index: ChunkIndex) -> None:
        builder = RecordBuilder()
        index.write(builder)
        self._file.write(builder.end())
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[_Serialized]:
        self._file.seek(0)
        for _ in range(self._count):
            head = self._file.read(_RECORD_HEAD.size)  # MCAP record: opcode, then its length
            yield _Serialized(head + self._file.read(_RECORD_HEAD.unpack(head)[1]))

    def close(self) -> None:
        self._file.close()


def spill_chunk_indexes(writer: Writer) -> SpilledChunkIndexes:
    """Swap the writer's in-memory chunk index list (a private attribute of mcap 1.6's Writer,
    which has no option for it) for a SpilledChunkIndexes; checked to exist, so a newer mcap
    that renames it fails here rather than keeping the memory."""
    name = "_Writer__chunk_indices"
    if not isinstance(getattr(writer, name, None), list):
        raise RuntimeError(f"mcap's Writer has no list {name}: host/mcap_sink.py needs updating")
    spilled = SpilledChunkIndexes()
    setattr(writer, name, spilled)
    return spilled


class McapSink:
    def __init__(self, path: Path, channels: Sequence[ChannelSpec]) -> None:
        self.path = path
        self._file = path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._chunk_indexes = spill_chunk_indexes(self._writer)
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
        self._chunk_indexes.close()
