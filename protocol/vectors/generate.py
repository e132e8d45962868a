"""Regenerate frames.json and streams.json: `python -m protocol.vectors.generate`.

The cases and the errors each stream must produce are written here by hand; the wire bytes
come from the Python codec, and the generator refuses to write a stream whose decoding
disagrees with its hand-written expectation. Once written, the JSON files are the contract:
both codecs are tested against them.
"""

from __future__ import annotations

import json
import struct
from dataclasses import asdict
from pathlib import Path

from cobs import cobs

from protocol import LAYOUTS, Decoder, crc16, encode
from protocol.messages import (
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

HERE = Path(__file__).parent
ERROR_COUNTERS = ("crc_errors", "framing_errors", "unknown_type", "bad_length")

FRAMES: list[tuple[str, int, Message]] = [
    ("hello_seq0", 0, Hello()),
    ("config_defaults", 1, Config(16, 6, 0)),
    ("config_stream_fastest", 2, Config(5, 1, 1)),
    ("config_slowest_longest_watchdog", 3, Config(100, 255, 1)),
    ("pwm_zero_needs_middle_code_bytes", 4, Pwm(0, 0, 0)),
    ("pwm_full_forward_right_full_reverse_left", 5, Pwm(7, 1023, -1023)),
    ("pwm_full_reverse_right_full_forward_left", 6, Pwm(8, -1023, 1023)),
    ("pwm_one_count", 7, Pwm(9, 1, -1)),
    ("pwm_i16_extremes_seq_ff", 0xFF, Pwm(0xFF, 32767, -32768)),
    ("stop", 9, Stop()),
    ("get_stats", 10, GetStats()),
    ("info_defaults", 0, Info(1, 0x0100, 0x1234, 16, 6, 0, 1023, 600)),
    ("info_extremes", 0xFF, Info(1, 0xFFFF, 0xFFFF, 100, 255, 1, 1023, 600)),
    ("sample_first", 1, Sample(0, 0, 0, 0, 0)),
    ("sample_counts_wrapping", 2, Sample(0xFFFF, 0xFFFF, 0x8000, 0xFF, 0x0F)),
    ("sample_typical", 3, Sample(517, 1200, 65000, 42, 0x04)),
    ("sample_after_a_watchdog_timer_reset", 0, Sample(0, 0, 0, 0, 0x20)),
    ("sample_after_a_brown_out_with_a_watchdog_stop", 9, Sample(300, 65535, 1, 8, 0x11)),
    ("sample_after_mclr_every_bit", 10, Sample(1, 2, 3, 4, 0x3F)),
    ("sample_with_an_implausible_tick", 11, Sample(40, 120, 65500, 10, 0x40)),
    ("sample_implausible_after_a_watchdog_timer_reset", 12, Sample(41, 170, 65500, 11, 0x68)),
    ("stats_zero", 4, Stats(0, 0, 0, 0, 0, 0, 0, 0)),
    ("stats_counting", 5, Stats(65535, 1, 2, 3, 4, 5, 6, 256)),
    ("nack_bad_length", 6, Nack(0x03, 1)),
    ("nack_bad_value", 7, Nack(0x02, 2)),
    ("nack_unknown_type", 8, Nack(0x7E, 3)),
]


def raw_frame(type_code: int, seq: int, body: bytes, crc_xor: int = 0) -> bytes:
    """A frame built by hand, for streams the encoder would refuse to make."""
    head = bytes((type_code, seq)) + body
    return cobs.encode(head + struct.pack("<H", crc16(head) ^ crc_xor)) + b"\x00"


def frame_entry(msg: Message, seq: int) -> dict:
    return {"type": LAYOUTS[type(msg)].name, "seq": seq, "fields": asdict(msg)}


def streams() -> list[dict]:
    pwm = encode(Pwm(3, 100, -100), 4)
    hello = encode(Hello(), 0)
    stop = encode(Stop(), 1)
    sample = encode(Sample(10, 20, 30, 4, 0), 5)
    oversize_body = bytes(range(1, 30))  # 2 + 29 + 2 = 33-byte payload
    cases = [
        ("two_frames_back_to_back", "mcu", hello + stop, [(0, Hello()), (1, Stop())], {}),
        ("empty_frames_are_not_errors", "mcu", b"\x00\x00" + pwm + b"\x00", [(4, Pwm(3, 100, -100))], {}),
        (
            "garbage_then_delimiter_then_frame",
            "mcu",
            bytes([0x10, 0x20, 0x30, 0]) + pwm,
            [(4, Pwm(3, 100, -100))],
            {"framing_errors": 1},
        ),
        (
            "garbage_between_frames",
            "mcu",
            hello + bytes([0x44, 0x55, 0x66, 0x77, 0]) + stop,
            [(0, Hello()), (1, Stop())],
            {"framing_errors": 1},
        ),
        (
            "garbage_glued_to_frame_loses_it",
            "mcu",
            bytes([0x01, 0x02]) + pwm + stop,
            [(1, Stop())],
            {"framing_errors": 1},
        ),
        (
            "valid_cobs_garbage_fails_crc",
            "mcu",
            bytes([1, 1, 1, 1, 1, 0]) + stop,
            [(1, Stop())],
            {"crc_errors": 1},
        ),
        (
            "bad_crc",
            "mcu",
            raw_frame(0x03, 4, struct.pack("<Bhh", 3, 100, -100), crc_xor=0x0001) + stop,
            [(1, Stop())],
            {"crc_errors": 1},
        ),
        ("truncated_frame", "mcu", pwm[:-4] + b"\x00" + stop, [(1, Stop())], {"framing_errors": 1}),
        (
            "truncated_at_cobs_block_boundary_fails_crc",
            "mcu",
            pwm[:5] + b"\x00" + stop,
            [(1, Stop())],
            {"crc_errors": 1},
        ),
        (
            "truncated_inside_cobs_block",
            "host",
            sample[:5] + b"\x00" + sample,
            [(5, Sample(10, 20, 30, 4, 0))],
            {"framing_errors": 1},
        ),
        (
            "payload_too_short",
            "mcu",
            cobs.encode(b"\x01\x02\x03") + b"\x00" + stop,
            [(1, Stop())],
            {"framing_errors": 1},
        ),
        (
            "payload_too_long_with_good_crc",
            "host",
            raw_frame(0x83, 0, oversize_body) + sample,
            [(5, Sample(10, 20, 30, 4, 0))],
            {"framing_errors": 1},
        ),
        (
            "runaway_garbage_is_one_framing_error",
            "mcu",
            bytes([0x55] * 100) + b"\x00" + hello,
            [(0, Hello())],
            {"framing_errors": 1},
        ),
        (
            "wrong_body_length",
            "mcu",
            raw_frame(0x03, 7, b"\x01\x02\x03\x04") + hello,
            [(0, Hello())],
            {"bad_length": 1},
        ),
        ("unknown_type", "mcu", raw_frame(0x7E, 7, b"") + hello, [(0, Hello())], {"unknown_type": 1}),
        (
            "host_type_sent_to_mcu_is_unknown",
            "mcu",
            encode(Info(1, 1, 2, 16, 6, 0, 1023, 600), 3) + hello,
            [(0, Hello())],
            {"unknown_type": 1},
        ),
        (
            "mcu_type_sent_to_host_is_unknown",
            "host",
            encode(Pwm(1, 2, 3), 3) + sample,
            [(5, Sample(10, 20, 30, 4, 0))],
            {"unknown_type": 1},
        ),
        (
            "unknown_type_wins_over_bad_length",
            "mcu",
            raw_frame(0x7E, 1, b"\x01\x02\x03") + hello,
            [(0, Hello())],
            {"unknown_type": 1},
        ),
        (
            "crc_wins_over_bad_length",
            "mcu",
            raw_frame(0x01, 1, b"\x09", crc_xor=0x8000) + hello,
            [(0, Hello())],
            {"crc_errors": 1},
        ),
        (
            "seq_wraps",
            "host",
            encode(Nack(2, 2), 255) + encode(Nack(3, 1), 0),
            [(255, Nack(2, 2)), (0, Nack(3, 1))],
            {},
        ),
    ]
    out = []
    for name, receiver, wire, frames, errors in cases:
        decoder = Decoder(receiver)
        got = decoder.feed(wire)
        counters = {
            k: v for k, v in asdict(decoder.stats).items() if k not in ("rx_frames", "lost_frames") and v
        }
        if got != frames or counters != errors:
            raise SystemExit(f"stream {name}: decoder gave {got} {counters}, expected {frames} {errors}")
        out.append(
            {
                "name": name,
                "receiver": receiver,
                "hex": wire.hex(),
                "frames": [frame_entry(m, s) for s, m in frames],
                "errors": errors,
            }
        )
    return out


def main() -> None:
    frames = [dict(name=n, **frame_entry(m, s), hex=encode(m, s).hex()) for n, s, m in FRAMES]
    (HERE / "frames.json").write_text(json.dumps(frames, indent=1) + "\n")
    (HERE / "streams.json").write_text(json.dumps(streams(), indent=1) + "\n")


if __name__ == "__main__":
    main()
