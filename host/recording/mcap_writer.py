"""run.mcap, written with the mcap package (foxglove-sdk's writer sets the publish time to the log
time; here the publish time is the wall clock).

Messages go into zstd chunks, and a chunk is closed and flushed to the file once it holds
FLUSH_EVERY_S of wall time or of run time, whichever comes first: a host killed at any moment
leaves a file whose closed chunks hold all but the last FLUSH_EVERY_S or so. A stream reader
reads them without the summary (the mcap package's StreamReader; not its make_reader).

The writer keeps one chunk index per chunk for the summary, about 1 KB each, which would grow an
hour's run by 7-9 MB; here each goes to an unnamed temporary file as its chunk closes, and comes
back when the summary is written (the file is the same byte for byte). Messages are added by
FastMessages, which writes the same bytes as the Writer's add_message in a few calls.
"""

from __future__ import annotations

import itertools
import struct
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import ChunkIndex, MessageIndex
from mcap.writer import CompressionType, Writer

from host.recording.channels import ChannelSpec

FLUSH_EVERY_S = 0.5
_FLUSH_NS = round(FLUSH_EVERY_S * 1e9)
LIBRARY = "neuro-robot host"
_RECORD_HEAD = struct.Struct("<BQ")
# An MCAP Message record up to its data: opcode, length, channel id, sequence, log and publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - _RECORD_HEAD.size  # the length counts these and the data
# A Message Index record up to its entries: opcode, length, channel id, the entries' bytes.
_INDEX_HEAD = struct.Struct("<BQHI")
_INDEX_FIELDS = _INDEX_HEAD.size - _RECORD_HEAD.size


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
        raise RuntimeError(f"mcap's Writer has no list {name}: host/recording/mcap_writer.py needs updating")
    spilled = SpilledChunkIndexes()
    setattr(writer, name, spilled)
    return spilled


class _FastMessageIndex(MessageIndex):
    """A chunk's index of one channel's messages that writes itself in two struct.packs instead
    of two calls per message (the bytes are MessageIndex.write's)."""

    def write(self, stream: RecordBuilder) -> None:
        entries = len(self.records) * 16  # (log time, offset): two uint64 each
        stream.write(
            _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, _INDEX_FIELDS + entries, self.channel_id, entries)
        )
        stream.write(struct.pack(f"<{2 * len(self.records)}Q", *itertools.chain.from_iterable(self.records)))


class FastMessages:
    """Writer.add_message of mcap 1.6 (chunked, as McapSink's writer is) in one struct.pack: the
    library makes about 25 Python calls per message (a Message object, a write and a seek per
    field), and two more per message when the chunk's indexes are written (_FastMessageIndex), a
    large part of a recorded period's cost at 8 messages a period. It updates the same
    private state of the writer in the same way, so the file is the same byte for byte
    (tests/test_mcap_record.py holds it so); that state is checked to exist, so a newer mcap that
    changes it fails here instead of writing a wrong file."""

    def __init__(self, writer: Writer) -> None:
        self._stats = getattr(writer, "_Writer__statistics", None)
        self._chunk = getattr(writer, "_Writer__chunk_builder", None)
        self._maybe_finalize_chunk = getattr(writer, "_Writer__maybe_finalize_chunk", None)
        needed = (
            (
                self._stats,
                ("message_count", "message_start_time", "message_end_time", "channel_message_counts"),
            ),
            (self._chunk, ("num_messages", "message_start_time", "message_end_time", "message_indices")),
            (getattr(self._chunk, "record_writer", None), ("_buffer",)),
        )
        if self._maybe_finalize_chunk is None or not all(
            hasattr(owner, name) for owner, names in needed for name in names
        ):
            raise RuntimeError(
                "mcap's Writer is not the one host/recording/mcap_writer.py knows: FastMessages needs updating"
            )

    def add(self, channel_id: int, log_ns: int, data: bytes, publish_ns: int, sequence: int) -> None:
        stats, chunk = self._stats, self._chunk
        stats.message_start_time = min(log_ns, stats.message_start_time) if stats.message_count else log_ns
        stats.message_end_time = max(log_ns, stats.message_end_time)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        chunk.message_start_time = min(chunk.message_start_time, log_ns) if chunk.num_messages else log_ns
        chunk.message_end_time = max(chunk.message_end_time, log_ns)
        buffer = chunk.record_writer._buffer  # a new one for every chunk
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = _FastMessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_ns, buffer.tell()))
        chunk.num_messages += 1
        head = (Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_ns, publish_ns)
        buffer.write(_MESSAGE_HEAD.pack(*head))
        buffer.write(data)
        self._maybe_finalize_chunk()


class McapSink:
    def __init__(self, path: Path, channels: Sequence[ChannelSpec]) -> None:
        self.path = path
        self._file = path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._chunk_indexes = spill_chunk_indexes(self._writer)
        self._add_message = FastMessages(self._writer).add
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
        self._add_message(self._ids[topic], log_ns, data, publish_ns, seq)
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
