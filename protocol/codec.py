"""Protocol v1 codec: frame encoder and streaming decoder (SPEC.md §2).

Pure byte handling, no I/O: the host and the emulator feed the decoder whatever chunks their
link delivers.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass
from typing import Literal

from cobs import cobs

from .messages import BY_CODE, LAYOUTS, Message, field_names

MAX_PAYLOAD = 32
MIN_PAYLOAD = 4
# A payload of at most 32 bytes COBS-encodes to at most 33 bytes.
MAX_ENCODED = MAX_PAYLOAD + 1

Receiver = Literal["mcu", "host"]


def frame_length(cls: type[Message]) -> int:
    """The wire bytes of every frame of this type, the delimiter included: its payload has a fixed
    size (code, seq, body, CRC), and COBS adds exactly one byte to a payload under 254 bytes."""
    return 2 + LAYOUTS[cls].body.size + 2 + 1 + 1


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode(msg: Message, seq: int) -> bytes:
    """All wire bytes of one frame, the trailing 0x00 delimiter included.

    Raises ValueError naming the field when a value does not fit its wire type.
    """
    layout = LAYOUTS.get(type(msg))
    if layout is None:
        raise ValueError(f"not a protocol message: {msg!r}")
    if not 0 <= seq <= 0xFF:
        raise ValueError(f"seq must be 0..255, got {seq}")
    values = []
    for name, lo, hi in _FIELD_RANGES[type(msg)]:
        value = getattr(msg, name)
        if not isinstance(value, int) or not lo <= value <= hi:
            raise ValueError(f"{layout.name}.{name} must be an integer {lo}..{hi}, got {value!r}")
        values.append(value)
    head = bytes((layout.code, seq)) + layout.body.pack(*values)
    return cobs.encode(head + struct.pack("<H", crc16(head))) + b"\x00"


_RANGES = {"B": (0, 0xFF), "H": (0, 0xFFFF), "h": (-0x8000, 0x7FFF)}
# Each message type's fields in wire order with their ranges, looked up once (encode is per frame).
_FIELD_RANGES = {
    cls: tuple(
        (name, *_RANGES[code]) for name, code in zip(field_names(cls), layout.body.format[1:], strict=True)
    )
    for cls, layout in LAYOUTS.items()
}


@dataclass
class DecoderStats:
    """Receive counters, named as in STATS (SPEC §3), plus the host-only lost_frames."""

    rx_frames: int = 0
    crc_errors: int = 0
    framing_errors: int = 0
    unknown_type: int = 0
    bad_length: int = 0
    lost_frames: int = 0

    @property
    def errors(self) -> int:
        return self.crc_errors + self.framing_errors + self.unknown_type + self.bad_length


@dataclass(frozen=True)
class Rejected:
    """A frame that passed the CRC but that the receiver refuses; the MCU answers it with NACK."""

    type_code: int
    seq: int
    reason: int  # NACK reason: 1 bad length, 3 unknown type


class Decoder:
    """Byte-stream decoder for one receiver.

    ``feed(chunk)`` returns the valid frames completed by the chunk as ``(seq, message)``;
    every dropped frame is counted once in ``stats`` under the first check it fails
    (COBS, payload length, CRC, type, body length). ``rejected`` lists the frames dropped at
    the type or body-length check since the last ``feed``, for a receiver that NACKs them.
    """

    def __init__(self, receiver: Receiver | None = "host") -> None:
        if receiver not in ("mcu", "host", None):
            raise ValueError(f"receiver must be 'mcu', 'host' or None, got {receiver!r}")
        self._accept_to_mcu = {"mcu": True, "host": False, None: None}[receiver]
        self._buf = bytearray()
        self._overflow = False
        self._last_seq: int | None = None
        self.stats = DecoderStats()
        self.rejected: list[Rejected] = []

    @property
    def partial_bytes(self) -> int:
        """Bytes of the frame in progress held so far (none just after a delimiter)."""
        return len(self._buf)

    def feed(self, chunk: bytes) -> list[tuple[int, Message]]:
        self.rejected = []
        out = []
        # Frame by frame, not byte by byte: bytes.find runs in C, and a frame is only looked at
        # once its delimiter has come.
        start = 0
        while (end := chunk.find(0, start)) >= 0:
            self._hold(chunk[start:end])
            if self._buf:
                frame = self._finish(bytes(self._buf), self._overflow)
                if frame is not None:
                    out.append(frame)
            self._buf.clear()
            self._overflow = False
            start = end + 1
        self._hold(chunk[start:])
        return out

    def _hold(self, piece: bytes) -> None:
        """Keep the bytes of the frame in progress, up to one more than a frame can have; any
        beyond make it an overflow."""
        room = MAX_ENCODED + 1 - len(self._buf)
        if len(piece) > room:
            self._overflow = True
            piece = piece[:room]
        self._buf += piece

    def _finish(self, encoded: bytes, overflow: bool) -> tuple[int, Message] | None:
        try:
            payload = cobs.decode(encoded)
        except cobs.DecodeError:
            self.stats.framing_errors += 1
            return None
        if overflow or not MIN_PAYLOAD <= len(payload) <= MAX_PAYLOAD:
            self.stats.framing_errors += 1
            return None
        head, (crc,) = payload[:-2], struct.unpack("<H", payload[-2:])
        if crc16(head) != crc:
            self.stats.crc_errors += 1
            return None
        code, seq, body = head[0], head[1], head[2:]
        cls = BY_CODE.get(code)
        if cls is None or self._accept_to_mcu not in (None, LAYOUTS[cls].to_mcu):
            self.stats.unknown_type += 1
            self.rejected.append(Rejected(code, seq, 3))
            return None
        layout = LAYOUTS[cls]
        if len(body) != layout.body.size:
            self.stats.bad_length += 1
            self.rejected.append(Rejected(code, seq, 1))
            return None
        self.stats.rx_frames += 1
        if self._last_seq is not None:
            self.stats.lost_frames += (seq - self._last_seq - 1) % 256
        self._last_seq = seq
        return seq, cls(*layout.body.unpack(body))
