"""Protocol v1 message types: one frozen dataclass per frame type, with its wire layout.

The table in ``protocol/SPEC.md`` §3 is restated here once, as ``LAYOUTS``; nothing else in
the Python code knows a type code or a body format.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, fields

PROTO_VERSION = 1

# Status bits of SAMPLE.status (SPEC §3).
STATUS_WATCHDOG = 0x01
STATUS_CLAMPED = 0x02
STATUS_LATE = 0x04
STATUS_RX_ERROR = 0x08
# Bits 4..5: why the MCU last booted, for the whole boot (0 after a power-on reset).
STATUS_RESET_SHIFT = 4
STATUS_RESET_MASK = 0x30
RESET_CAUSES = {0: "power-on", 1: "brown-out", 2: "watchdog timer", 3: "MCLR"}
# Bit 6: an encoder counted more pulses in one 500 us tick than its motor can turn (noise on
# channel A), in a tick whose pulses this SAMPLE's counts are the first to hold.
STATUS_IMPLAUSIBLE = 0x40


def reset_cause(status: int) -> str:
    """The reset cause a SAMPLE's status reports (SPEC §3)."""
    return RESET_CAUSES[(status & STATUS_RESET_MASK) >> STATUS_RESET_SHIFT]


# CONFIG.flags bits.
FLAG_STREAM = 0x01

# CONFIG.period_ms's range (SPEC §3): 5 ms is the shortest period the reference firmware
# serves with margin (firmware/README.md, the shortest period).
PERIOD_MS_MIN = 5
PERIOD_MS_MAX = 100

# The settings in force after boot (SPEC §4), which CONFIG's fields default to.
DEFAULT_PERIOD_MS = 16
DEFAULT_WATCHDOG_PERIODS = 6
DEFAULT_FLAGS = 0

# NACK reasons, and their names as SPEC §3 gives them.
NACK_BAD_LENGTH = 1
NACK_BAD_VALUE = 2
NACK_UNKNOWN_TYPE = 3
NACK_REASONS = {NACK_BAD_LENGTH: "bad length", NACK_BAD_VALUE: "bad value", NACK_UNKNOWN_TYPE: "unknown type"}


@dataclass(frozen=True)
class Hello:
    pass


@dataclass(frozen=True)
class Config:
    period_ms: int = DEFAULT_PERIOD_MS
    watchdog_periods: int = DEFAULT_WATCHDOG_PERIODS
    flags: int = DEFAULT_FLAGS


@dataclass(frozen=True)
class Pwm:
    sample_seq: int
    duty_r: int
    duty_l: int


@dataclass(frozen=True)
class Stop:
    pass


@dataclass(frozen=True)
class GetStats:
    pass


@dataclass(frozen=True)
class Info:
    proto_version: int
    fw_version: int
    boot_id: int
    period_ms: int
    watchdog_periods: int
    flags: int
    pwm_max: int
    encoder_cpr: int


@dataclass(frozen=True)
class Sample:
    tick: int
    count_r: int
    count_l: int
    applied_seq: int
    status: int


@dataclass(frozen=True)
class Stats:
    rx_frames: int
    crc_errors: int
    framing_errors: int
    overruns: int
    unknown_type: int
    bad_length: int
    watchdog_trips: int
    late_commands: int


@dataclass(frozen=True)
class Nack:
    rejected_type: int
    reason: int


@dataclass(frozen=True)
class Layout:
    """Wire facts of one message type."""

    code: int
    name: str
    to_mcu: bool
    body: struct.Struct


def _layout(code: int, cls: type, name: str, to_mcu: bool, fmt: str) -> tuple[type, Layout]:
    return cls, Layout(code, name, to_mcu, struct.Struct("<" + fmt))


LAYOUTS: dict[type, Layout] = dict(
    [
        _layout(0x01, Hello, "HELLO", True, ""),
        _layout(0x02, Config, "CONFIG", True, "BBB"),
        _layout(0x03, Pwm, "PWM", True, "Bhh"),
        _layout(0x04, Stop, "STOP", True, ""),
        _layout(0x05, GetStats, "GET_STATS", True, ""),
        _layout(0x81, Info, "INFO", False, "BHHBBBHH"),
        _layout(0x82, Sample, "SAMPLE", False, "HHHBB"),
        _layout(0x83, Stats, "STATS", False, "HHHHHHHH"),
        _layout(0x8F, Nack, "NACK", False, "BB"),
    ]
)
BY_CODE: dict[int, type] = {layout.code: cls for cls, layout in LAYOUTS.items()}
BY_NAME: dict[str, type] = {layout.name: cls for cls, layout in LAYOUTS.items()}

Message = Hello | Config | Pwm | Stop | GetStats | Info | Sample | Stats | Nack


def field_names(cls: type) -> list[str]:
    return [f.name for f in fields(cls)]
