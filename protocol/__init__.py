"""Protocol v1 between the PC host and the robot's microcontroller (see SPEC.md)."""

from .codec import MAX_PAYLOAD, Decoder, DecoderStats, Rejected, crc16, encode
from .messages import (
    BY_CODE,
    BY_NAME,
    FLAG_STREAM,
    LAYOUTS,
    NACK_BAD_LENGTH,
    NACK_BAD_VALUE,
    NACK_UNKNOWN_TYPE,
    PROTO_VERSION,
    STATUS_CLAMPED,
    STATUS_LATE,
    STATUS_RX_ERROR,
    STATUS_WATCHDOG,
    Config,
    GetStats,
    Hello,
    Info,
    Message,
    Nack,
    Pwm,
    Sample,
    Stats,
    Stop,
)

__all__ = [
    "BY_CODE", "BY_NAME", "FLAG_STREAM", "LAYOUTS", "MAX_PAYLOAD", "NACK_BAD_LENGTH",
    "NACK_BAD_VALUE", "NACK_UNKNOWN_TYPE", "PROTO_VERSION", "STATUS_CLAMPED", "STATUS_LATE",
    "STATUS_RX_ERROR", "STATUS_WATCHDOG", "Config", "Decoder", "DecoderStats", "GetStats",
    "Hello", "Info", "Message", "Nack", "Pwm", "Rejected", "Sample", "Stats", "Stop", "crc16",
    "encode",
]
