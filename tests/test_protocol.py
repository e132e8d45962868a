"""Python codec against the shared vectors, plus round trips and garbage resistance."""

from __future__ import annotations

import json
import re
import struct
from dataclasses import asdict
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

import protocol
from protocol import BY_NAME, LAYOUTS, Decoder, crc16, encode

VECTORS = Path(protocol.__file__).parent / "vectors"
FRAMES = json.loads((VECTORS / "frames.json").read_text())
STREAMS = json.loads((VECTORS / "streams.json").read_text())
ERROR_COUNTERS = ("crc_errors", "framing_errors", "unknown_type", "bad_length")


def test_crc_matches_ccitt_false_check_value():
    assert crc16(b"123456789") == 0x29B1


def test_reset_cause_reads_sample_status_bits_4_and_5():
    by_name = {v["name"]: v["fields"]["status"] for v in FRAMES if v["type"] == "SAMPLE"}
    assert protocol.reset_cause(by_name["sample_first"]) == "power-on"
    assert protocol.reset_cause(by_name["sample_after_a_watchdog_timer_reset"]) == "watchdog timer"
    assert protocol.reset_cause(by_name["sample_after_a_brown_out_with_a_watchdog_stop"]) == "brown-out"
    assert protocol.reset_cause(by_name["sample_after_mclr_every_bit"]) == "MCLR"


def test_the_c_header_numbers_the_reset_causes_as_the_python_codec():
    header = (VECTORS.parent / "c" / "proto.h").read_text()
    defines = {k: int(v, 0) for k, v in re.findall(r"#define (PROTO_\w+) (0x[0-9A-Fa-f]+|\d+)u", header)}
    assert defines["PROTO_STATUS_RESET_MASK"] == protocol.messages.STATUS_RESET_MASK
    assert defines["PROTO_STATUS_RESET_SHIFT"] == protocol.messages.STATUS_RESET_SHIFT
    for code, cause in protocol.RESET_CAUSES.items():
        assert defines["PROTO_RESET_" + cause.upper().replace("-", "_").replace(" TIMER", "")] == code


def test_status_bit_6_flags_an_implausible_tick_in_the_c_header_the_codec_and_the_vectors():
    header = (VECTORS.parent / "c" / "proto.h").read_text()
    defines = {k: int(v, 0) for k, v in re.findall(r"#define (PROTO_\w+) (0x[0-9A-Fa-f]+|\d+)u", header)}
    assert defines["PROTO_STATUS_IMPLAUSIBLE"] == protocol.STATUS_IMPLAUSIBLE == 1 << 6
    by_name = {v["name"]: v["fields"]["status"] for v in FRAMES if v["type"] == "SAMPLE"}
    assert by_name["sample_with_an_implausible_tick"] & protocol.STATUS_IMPLAUSIBLE
    flagged = by_name["sample_implausible_after_a_watchdog_timer_reset"]
    assert flagged & protocol.STATUS_IMPLAUSIBLE and protocol.reset_cause(flagged) == "watchdog timer"


def test_vectors_cover_every_message_type():
    assert {v["type"] for v in FRAMES} == {layout.name for layout in LAYOUTS.values()}


@pytest.mark.parametrize("vec", FRAMES, ids=[v["name"] for v in FRAMES])
def test_encoder_produces_vector_bytes(vec):
    msg = BY_NAME[vec["type"]](**vec["fields"])
    assert encode(msg, vec["seq"]).hex() == vec["hex"]


@pytest.mark.parametrize("vec", FRAMES, ids=[v["name"] for v in FRAMES])
def test_decoder_reads_vector_bytes_fed_one_byte_at_a_time(vec):
    cls = BY_NAME[vec["type"]]
    decoder = Decoder("mcu" if LAYOUTS[cls].to_mcu else "host")
    got = [f for b in bytes.fromhex(vec["hex"]) for f in decoder.feed(bytes([b]))]
    assert got == [(vec["seq"], cls(**vec["fields"]))]
    assert decoder.stats.errors == 0


@pytest.mark.parametrize("vec", STREAMS, ids=[v["name"] for v in STREAMS])
def test_decoder_handles_vector_stream(vec):
    decoder = Decoder(vec["receiver"])
    got = decoder.feed(bytes.fromhex(vec["hex"]))
    assert got == [(f["seq"], BY_NAME[f["type"]](**f["fields"])) for f in vec["frames"]]
    counters = asdict(decoder.stats)
    assert {k: counters[k] for k in ERROR_COUNTERS if counters[k]} == vec["errors"]
    assert decoder.stats.rx_frames == len(vec["frames"])


def test_wire_is_payload_plus_two_bytes_and_has_no_inner_zero():
    for vec in FRAMES:
        wire = bytes.fromhex(vec["hex"])
        body = LAYOUTS[BY_NAME[vec["type"]]].body.size
        assert len(wire) == 2 + body + 2 + 2
        assert wire.index(0) == len(wire) - 1


def test_decoder_reports_rejected_frames_for_nack():
    decoder = Decoder("mcu")
    head = bytes([0x03, 9, 1, 2, 3])
    from cobs import cobs

    decoder.feed(cobs.encode(head + struct.pack("<H", crc16(head))) + b"\x00")
    assert decoder.rejected == [protocol.Rejected(0x03, 9, 1)]
    decoder.feed(encode(protocol.Sample(1, 2, 3, 4, 5), 10))
    assert decoder.rejected == [protocol.Rejected(0x82, 10, 3)]


def test_decoder_counts_seq_gaps_as_lost_frames():
    decoder = Decoder("host")
    for seq in (250, 251, 255, 2):
        decoder.feed(encode(protocol.Nack(1, 1), seq))
    assert decoder.stats.lost_frames == 3 + 2


def test_encoder_names_the_field_that_does_not_fit():
    with pytest.raises(ValueError, match=r"PWM\.duty_r"):
        encode(protocol.Pwm(0, 40000, 0), 0)
    with pytest.raises(ValueError, match="seq"):
        encode(protocol.Stop(), 256)
    with pytest.raises(ValueError, match=r"CONFIG\.period_ms"):
        encode(protocol.Config(-1, 6, 0), 0)


def test_decoder_rejects_unknown_receiver_name():
    with pytest.raises(ValueError, match="receiver"):
        Decoder("robot")


U8, U16, I16 = st.integers(0, 0xFF), st.integers(0, 0xFFFF), st.integers(-0x8000, 0x7FFF)
_FIELD = {"B": U8, "H": U16, "h": I16}


def _message_strategy(cls):
    codes = LAYOUTS[cls].body.format[1:]
    return st.tuples(*[_FIELD[c] for c in codes]).map(lambda values: cls(*values))


MESSAGES = st.one_of([_message_strategy(cls) for cls in LAYOUTS])


@given(MESSAGES, U8)
def test_every_message_round_trips(msg, seq):
    decoder = Decoder(None)
    assert decoder.feed(encode(msg, seq)) == [(seq, msg)]


@given(st.binary(max_size=300))
def test_garbage_never_yields_a_frame_with_bad_crc(junk):
    decoder = Decoder(None)
    candidates = [c for c in junk.split(b"\x00")[:-1] if c]
    for seq, msg in decoder.feed(junk):
        # COBS of a payload <= 32 bytes is unique, so a frame the decoder accepted must appear
        # in the input exactly as the encoder (which computes the right CRC) writes it.
        assert encode(msg, seq)[:-1] in candidates
    assert decoder.stats.rx_frames + decoder.stats.errors == len(candidates)


@given(MESSAGES, U8, st.binary(max_size=40), st.integers(0, 60))
def test_frame_after_garbage_and_flush_byte_is_recovered(msg, seq, junk, cut):
    decoder = Decoder(None)
    decoder.feed(junk[:cut])
    assert decoder.feed(b"\x00" + encode(msg, seq)) == [(seq, msg)]
