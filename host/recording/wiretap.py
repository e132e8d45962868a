"""The bytes on the serial line, as the host's link reads and writes them.

RobotLink.wrap_port puts another object with the same four members (read, write, in_waiting,
close) in the port's place: TappedPort for a recording (it notes each chunk with the wall clock
and passes it on), or the replay's port of recorded chunks.
"""

from __future__ import annotations

import time
from typing import NamedTuple, Protocol

from protocol.link import RobotLink


class Port(Protocol):
    """What RobotLink uses of a pyserial port."""

    @property
    def in_waiting(self) -> int: ...

    def read(self, size: int = 1) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def close(self) -> None: ...


class Chunk(NamedTuple):
    """One read or write of the port (a tuple: two are made every period, and a frozen
    dataclass takes three times as long to make)."""

    wall_ns: int  # time.time_ns() when it was read or written
    to_mcu: bool
    data: bytes


class TappedPort:
    """A port that keeps every non-empty chunk read or written, in order, until taken."""

    def __init__(self, port: Port) -> None:
        self._port = port
        self._chunks: list[Chunk] = []

    @property
    def in_waiting(self) -> int:
        return self._port.in_waiting

    def read(self, size: int = 1) -> bytes:
        data = self._port.read(size)
        if data:
            self._chunks.append(Chunk(time.time_ns(), False, bytes(data)))
        return data

    def write(self, data: bytes) -> int | None:
        written = self._port.write(data)
        self._chunks.append(Chunk(time.time_ns(), True, bytes(data)))
        return written

    def close(self) -> None:
        self._port.close()

    def take(self) -> list[Chunk]:
        """The chunks since the last take, oldest first."""
        chunks, self._chunks = self._chunks, []
        return chunks


def tap(link: RobotLink) -> TappedPort:
    """From now on, every byte the link reads or writes is kept in the returned TappedPort (the
    0x00 that RobotLink writes when it opens the port comes before, and is not)."""
    return link.wrap_port(TappedPort)
