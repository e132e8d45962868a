"""The codec at its edges: what the encoder refuses, the decoder's counters, the size limits,
the wire length of each type and the hold cap of a candidate fed in pieces."""

from __future__ import annotations

import struct

import pytest
from cobs import cobs

import protocol as p
from protocol.codec import Decoder, crc16, encode
from protocol.messages import _layout, field_names


def _wire(payload: bytes) -> bytes:
    return cobs.encode(payload) + b"\x00"


def _with_crc(head: bytes) -> bytes:
    return head + struct.pack("<H", crc16(head))


# --- codec --------------------------------------------------------------------------------------


def test_encoder_refuses_what_is_not_a_protocol_message():
    with pytest.raises(ValueError, match="not a protocol message: 'PWM'"):
        encode("PWM", 0)


def test_default_decoder_is_the_hosts():
    decoder = Decoder()
    assert decoder.rejected == []
    assert decoder.feed(encode(p.Sample(1, 2, 3, 4, 5), 7)) == [(7, p.Sample(1, 2, 3, 4, 5))]
    assert decoder.feed(encode(p.Pwm(1, 2, 3), 8)) == []  # a →MCU type is unknown to the host
    assert decoder.stats.unknown_type == 1


def test_decoder_counts_every_dropped_frame_not_just_the_first_of_each_kind():
    bad_cobs = b"\x05\x01\x00"  # the code byte points past the end of the candidate
    too_short = _wire(_with_crc(b"\x82"))  # a 3-byte payload
    bad_crc = _wire(b"\x82\x00" + bytes(8) + b"\x00\x00")
    unknown = _wire(_with_crc(b"\x7f\x01"))
    bad_length = _wire(_with_crc(b"\x82\x01\x00"))  # SAMPLE with a 1-byte body
    decoder = Decoder("host")
    for frame in (bad_cobs, too_short, bad_crc, unknown, bad_length) * 2:
        assert decoder.feed(frame) == []
    s = decoder.stats
    assert (s.framing_errors, s.crc_errors, s.unknown_type, s.bad_length) == (4, 2, 2, 2)
    assert s.rx_frames == 0


def test_a_32_byte_payload_passes_the_length_check_and_a_33_byte_one_does_not():
    """SPEC §2: payloads of 4..32 bytes; the 32-byte one here fails only its body length."""
    decoder = Decoder("host")
    longest = _wire(_with_crc(bytes([0x82, 5]) + b"\x01" * 28))
    assert len(longest) == 32 + 2
    assert decoder.feed(longest) == []
    assert (decoder.stats.bad_length, decoder.stats.framing_errors) == (1, 0)
    assert decoder.rejected == [p.Rejected(0x82, 5, 1)]
    decoder.feed(_wire(_with_crc(bytes([0x82, 6]) + b"\x01" * 29)))
    assert (decoder.stats.bad_length, decoder.stats.framing_errors) == (1, 1)


def test_layout_helper_builds_the_little_endian_body_of_its_type():
    cls, layout = _layout(0x03, p.Pwm, "PWM", True, "Bhh")
    assert cls is p.Pwm
    assert (layout.code, layout.name, layout.to_mcu) == (0x03, "PWM", True)
    assert layout.body.size == 5
    assert layout.body.pack(7, 0x0102, -2) == bytes([7, 0x02, 0x01, 0xFE, 0xFF])


def test_field_names_are_in_wire_order():
    assert field_names(p.Pwm) == ["sample_seq", "duty_r", "duty_l"]
    assert field_names(p.Info) == [
        "proto_version",
        "fw_version",
        "boot_id",
        "period_ms",
        "watchdog_periods",
        "flags",
        "pwm_max",
        "encoder_cpr",
    ]
    assert field_names(p.Hello) == []


def test_frame_length_is_the_wire_length_of_every_message_type():
    """frame_length is what RobotLink waits for: every frame of a type is that long on the wire."""
    for cls, layout in p.LAYOUTS.items():
        fields = layout.body.unpack(bytes([0x5A]) * layout.body.size) if layout.body.size else ()
        assert p.frame_length(cls) == len(p.encode(cls(*fields), 7)), cls.__name__


def test_a_candidate_fed_in_pieces_is_held_up_to_one_byte_more_than_a_frame_can_have():
    from protocol.codec import MAX_ENCODED

    decoder = p.Decoder("mcu")
    decoder.feed(b"\x01" * 20)
    assert decoder.partial_bytes == 20
    decoder.feed(b"\x01" * (MAX_ENCODED + 1 - 20))  # exactly fills what is held
    assert decoder.partial_bytes == MAX_ENCODED + 1
    decoder.feed(b"\x01" * 20)
    assert decoder.partial_bytes == MAX_ENCODED + 1
    assert decoder.feed(b"\x00" + p.encode(p.Stop(), 3)) == [(3, p.Stop())]
    assert decoder.stats.framing_errors == 1
    assert decoder.partial_bytes == 0
