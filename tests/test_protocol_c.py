"""The C codec (protocol/c) against the shared vectors and the Python reference codec.

One ``build/proto_tool`` process (built with sanitizers by make) serves the whole session; each
command is one line in, one or more lines out (see protocol/c/tests/proto_tool.c).
"""

from __future__ import annotations

import json
import struct
import subprocess
from dataclasses import astuple, dataclass, field
from pathlib import Path

import pytest
from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import Decoder, crc16, encode
from protocol.messages import BY_CODE, BY_NAME, LAYOUTS, field_names

REPO = Path(__file__).resolve().parents[1]
TOOL = REPO / "build" / "proto_tool"
FRAME_VECTORS = json.loads((REPO / "protocol" / "vectors" / "frames.json").read_text())
STREAM_VECTORS = json.loads((REPO / "protocol" / "vectors" / "streams.json").read_text())
COUNTERS = ("rx_frames", "crc_errors", "framing_errors", "unknown_type", "bad_length")
MCU_TYPES = [layout.code for layout in LAYOUTS.values() if layout.to_mcu]
HOST_TYPES = [layout.code for layout in LAYOUTS.values() if not layout.to_mcu]


@dataclass
class Decoded:
    """What a receiver made of a byte stream: valid frames, NACK-able rejects, counters."""

    frames: list[tuple[int, int, bytes]] = field(default_factory=list)  # (type, seq, body)
    rejected: list[tuple[int, int, int]] = field(default_factory=list)  # (type, seq, reason)
    stats: dict[str, int] = field(default_factory=dict)


class ProtoTool:
    def __init__(self, path: Path) -> None:
        self._proc = subprocess.Popen(
            [str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1
        )

    def _send(self, command: str) -> None:
        assert self._proc.stdin is not None
        self._proc.stdin.write(command + "\n")
        self._proc.stdin.flush()

    def _line(self) -> str:
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline()
        assert line, f"proto_tool exited (rc {self._proc.poll()})"
        assert not line.startswith("ERROR"), line
        return line.rstrip("\n")

    def ask(self, command: str) -> str:
        self._send(command)
        return self._line()

    def decode(self, receiver: str, data: bytes) -> Decoded:
        self._send(f"decode {receiver} {data.hex() or '-'}")
        out = Decoded()
        while True:
            kind, *rest = self._line().split(" ")
            if kind == "FRAME":
                out.frames.append((int(rest[0], 16), int(rest[1], 16), _unhex(rest[2])))
            elif kind == "REJECT":
                out.rejected.append((int(rest[0], 16), int(rest[1], 16), int(rest[2])))
            else:
                assert kind == "STATS", kind
                out.stats = dict(zip(COUNTERS, map(int, rest), strict=True))
                return out

    def encode(self, type_code: int, seq: int, body: bytes, out_cap: int | None = None) -> bytes | None:
        cmd = f"{type_code} {seq} {body.hex() or '-'}"
        line = self.ask(f"encode {cmd}" if out_cap is None else f"encode_cap {cmd} {out_cap}")
        return None if line == "ENCODE_FAILED" else bytes.fromhex(line)

    def close(self) -> None:
        assert self._proc.stdin is not None
        self._proc.stdin.close()
        assert self._proc.wait(timeout=10) == 0


def _unhex(text: str) -> bytes:
    return b"" if text == "-" else bytes.fromhex(text)


@pytest.fixture(scope="session")
def tool():
    build = subprocess.run(["make", "build/proto_tool"], cwd=REPO, capture_output=True, text=True)
    if build.returncode != 0:
        pytest.fail(f"make build/proto_tool failed:\n{build.stdout}{build.stderr}")
    proc = ProtoTool(TOOL)
    yield proc
    proc.close()


# --- Python side, through the reference codec -----------------------------------------------


def body_of(msg) -> bytes:
    return LAYOUTS[type(msg)].body.pack(*astuple(msg))


def body_from_fields(type_name: str, fields: dict) -> tuple[int, bytes]:
    cls = BY_NAME[type_name]
    return LAYOUTS[cls].code, LAYOUTS[cls].body.pack(*(fields[name] for name in field_names(cls)))


def fields_from_body(type_code: int, body: bytes) -> dict:
    cls = BY_CODE[type_code]
    return dict(zip(field_names(cls), LAYOUTS[cls].body.unpack(body), strict=True))


def python_decode(receiver: str, data: bytes) -> Decoded:
    dec = Decoder(receiver)
    frames = [(LAYOUTS[type(msg)].code, seq, body_of(msg)) for seq, msg in dec.feed(data)]
    rejected = [(r.type_code, r.seq, r.reason) for r in dec.rejected]
    return Decoded(frames, rejected, {name: getattr(dec.stats, name) for name in COUNTERS})


def raw_frame(type_code: int, seq: int, body: bytes, crc_xor: int = 0) -> bytes:
    """Any frame, even one the codecs refuse to encode (wrong length, unknown type, bad CRC)."""
    head = bytes((type_code, seq)) + body
    return cobs.encode(head + struct.pack("<H", crc16(head) ^ crc_xor)) + b"\x00"


def receiver_for(type_code: int) -> str:
    return "mcu" if type_code in MCU_TYPES else "host"


# --- strategies -----------------------------------------------------------------------------

_FIELD = {"B": st.integers(0, 0xFF), "H": st.integers(0, 0xFFFF), "h": st.integers(-0x8000, 0x7FFF)}


@st.composite
def messages(draw):
    cls = draw(st.sampled_from(list(LAYOUTS)))
    return cls(*(draw(_FIELD[code]) for code in LAYOUTS[cls].body.format[1:]))


seqs = st.integers(0, 0xFF)
# Bytes with the values that matter to COBS and the type check over-represented.
stream_bytes = st.one_of(
    st.integers(0, 0xFF), st.sampled_from([0x00, 0x01, 0x02, 0x03, 0x05, 0x07, 0x81, 0x83, 0x8F, 0xFF])
)
garbage = st.lists(stream_bytes, max_size=160).map(bytes)


@st.composite
def frame_pieces(draw) -> bytes:
    kind = draw(st.sampled_from(["message", "raw", "garbage", "delimiter"]))
    if kind == "message":
        return encode(draw(messages()), draw(seqs))
    if kind == "raw":
        type_code = draw(st.one_of(st.sampled_from(MCU_TYPES + HOST_TYPES), st.integers(0, 0xFF)))
        body = draw(st.binary(max_size=30))
        return raw_frame(type_code, draw(seqs), body, crc_xor=draw(st.sampled_from([0, 0, 0, 1, 0x8000])))
    if kind == "garbage":
        return draw(st.lists(stream_bytes, max_size=12).map(bytes))
    return b"\x00"


@st.composite
def mutated_streams(draw) -> bytes:
    data = bytearray(b"".join(draw(st.lists(frame_pieces(), min_size=1, max_size=6))))
    for _ in range(draw(st.integers(0, 4))):
        if not data:
            break
        pos = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate", "splice"]))
        if op == "flip":
            data[pos] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[pos] = draw(stream_bytes)
        elif op == "insert":
            data.insert(pos, draw(stream_bytes))
        elif op == "delete":
            del data[pos]
        elif op == "truncate":
            del data[pos:]
        else:
            end = draw(st.integers(pos + 1, len(data)))
            at = draw(st.integers(0, len(data)))
            data[at:at] = data[pos:end]
    return bytes(data)


# --- CRC and helpers ------------------------------------------------------------------------


def test_c_crc_gives_check_value_29b1(tool):
    assert tool.ask("crc " + b"123456789".hex()) == "29b1"


@given(st.binary(max_size=64))
def test_c_crc_matches_python_crc(tool, data):
    assert int(tool.ask(f"crc {data.hex() or '-'}"), 16) == crc16(data)


def test_c_type_table_matches_layouts(tool):
    for code in range(256):
        cls = BY_CODE.get(code)
        assert int(tool.ask(f"body_len {code}")) == (LAYOUTS[cls].body.size if cls else -1)
        assert tool.ask(f"accepts mcu {code}") == str(int(code in MCU_TYPES))
        assert tool.ask(f"accepts host {code}") == str(int(code in HOST_TYPES))


@pytest.mark.parametrize("value", [0, 1, -1, 1023, -1023, 0x7FFF, -0x8000])
def test_c_reads_little_endian_i16(tool, value):
    assert int(tool.ask(f"i16 {struct.pack('<h', value).hex()}")) == value


def test_c_decoder_state_is_small(tool):
    assert int(tool.ask("sizeof")) <= 48


# --- shared vectors -------------------------------------------------------------------------


@pytest.mark.parametrize("vector", FRAME_VECTORS, ids=[v["name"] for v in FRAME_VECTORS])
def test_c_encodes_frame_vector_to_its_bytes(tool, vector):
    code, body = body_from_fields(vector["type"], vector["fields"])
    assert tool.encode(code, vector["seq"], body) == bytes.fromhex(vector["hex"])


@pytest.mark.parametrize("vector", FRAME_VECTORS, ids=[v["name"] for v in FRAME_VECTORS])
def test_c_decodes_frame_vector_to_its_fields(tool, vector):
    code = LAYOUTS[BY_NAME[vector["type"]]].code
    out = tool.decode(receiver_for(code), bytes.fromhex(vector["hex"]))
    assert [(t, s) for t, s, _ in out.frames] == [(code, vector["seq"])]
    assert fields_from_body(code, out.frames[0][2]) == vector["fields"]
    assert out.stats == dict.fromkeys(COUNTERS, 0) | {"rx_frames": 1}
    assert out.rejected == []


@pytest.mark.parametrize("vector", FRAME_VECTORS, ids=[v["name"] for v in FRAME_VECTORS])
def test_c_decoder_rejects_frame_vector_sent_the_wrong_way(tool, vector):
    code = LAYOUTS[BY_NAME[vector["type"]]].code
    wrong = "host" if receiver_for(code) == "mcu" else "mcu"
    out = tool.decode(wrong, bytes.fromhex(vector["hex"]))
    assert out.frames == []
    assert out.rejected == [(code, vector["seq"], 3)]
    assert out.stats == dict.fromkeys(COUNTERS, 0) | {"unknown_type": 1}


@pytest.mark.parametrize("vector", STREAM_VECTORS, ids=[v["name"] for v in STREAM_VECTORS])
def test_c_decodes_stream_vector_to_its_frames_and_errors(tool, vector):
    out = tool.decode(vector["receiver"], bytes.fromhex(vector["hex"]))
    expected = []
    for frame in vector["frames"]:
        code, body = body_from_fields(frame["type"], frame["fields"])
        expected.append((code, frame["seq"], body))
    assert out.frames == expected
    want = dict.fromkeys(COUNTERS, 0) | {"rx_frames": len(expected)} | vector["errors"]
    assert out.stats == want


# --- specific behaviour ---------------------------------------------------------------------

HELLO = encode(BY_NAME["HELLO"](), 0)


@pytest.mark.parametrize("length", [34, 35, 100, 254, 255, 256, 1000])
def test_c_decoder_counts_oversize_frame_once(tool, length):
    out = tool.decode("mcu", b"\x55" * length + b"\x00" + HELLO)
    assert out.frames == [(0x01, 0, b"")]
    assert out.stats == dict.fromkeys(COUNTERS, 0) | {"rx_frames": 1, "framing_errors": 1}


def test_c_decoder_ignores_empty_frames(tool):
    out = tool.decode("host", b"\x00" * 5)
    assert out.stats == dict.fromkeys(COUNTERS, 0)
    assert tool.decode("mcu", b"\x00\x00" + HELLO + b"\x00\x00").stats["rx_frames"] == 1


def test_c_decoder_takes_33_encoded_bytes_but_not_34(tool):
    """A 32-byte payload reaches the later checks; a 33-byte one is a framing error."""
    largest = raw_frame(0x83, 9, bytes(range(1, 29)))
    too_long = raw_frame(0x83, 9, bytes(range(1, 30)))
    assert (len(largest), len(too_long)) == (34, 35)
    out = tool.decode("host", largest + too_long)
    assert out.rejected == [(0x83, 9, 1)]
    assert out.stats == dict.fromkeys(COUNTERS, 0) | {"bad_length": 1, "framing_errors": 1}


@pytest.mark.parametrize("extra", [b"\x01", b"\x05", b"\xff", b"\x01\x01"])
def test_c_decoder_drops_largest_frame_with_bytes_glued_on(tool, extra):
    """The 33 leading bytes are a valid frame, but the candidate is longer: a framing error."""
    largest = raw_frame(0x83, 9, bytes(range(1, 17)) + bytes(12))
    out = tool.decode("host", largest[:-1] + extra + b"\x00")
    assert out.stats == python_decode("host", largest[:-1] + extra + b"\x00").stats
    assert out.stats == dict.fromkeys(COUNTERS, 0) | {"framing_errors": 1}


def test_c_decoder_counts_cobs_code_past_the_end_as_framing_error(tool):
    # 0xFF announces 254 data bytes; 0x05 four, of which only two follow.
    out = tool.decode("mcu", b"\xff\x01\x02\x03\x00\x05\x01\x02\x00")
    assert out.stats == dict.fromkeys(COUNTERS, 0) | {"framing_errors": 2}


def test_c_decoder_reports_type_and_seq_of_frames_it_nacks(tool):
    stream = (
        raw_frame(0x81, 3, bytes(12))  # INFO sent to the MCU
        + raw_frame(0x03, 4, bytes(4))  # PWM one byte short
        + raw_frame(0x7E, 5, b"")  # no such type
        + raw_frame(0x7E, 6, b"", crc_xor=1)  # CRC first: no NACK
    )
    out = tool.decode("mcu", stream)
    assert out.rejected == [(0x81, 3, 3), (0x03, 4, 1), (0x7E, 5, 3)]
    assert out.stats == dict.fromkeys(COUNTERS, 0) | {"unknown_type": 2, "bad_length": 1, "crc_errors": 1}


def test_c_decoder_counters_wrap_at_65536(tool):
    bad_crc = raw_frame(0x01, 0, b"", crc_xor=1)
    out = tool.decode("mcu", bad_crc * 65537)
    assert out.stats["crc_errors"] == 1


def test_c_encoder_refuses_body_over_28_bytes(tool):
    assert tool.encode(0x83, 0, bytes(28)) == raw_frame(0x83, 0, bytes(28))
    assert tool.encode(0x83, 0, bytes(29)) is None


@pytest.mark.parametrize("body_len", [0, 5, 28])
def test_c_encoder_refuses_too_small_output_buffer(tool, body_len):
    body = bytes(range(body_len))
    assert tool.encode(0x55, 1, body, out_cap=body_len + 5) is None
    assert tool.encode(0x55, 1, body, out_cap=body_len + 6) == raw_frame(0x55, 1, body)


# --- C against Python on random input -------------------------------------------------------


@given(messages(), seqs)
def test_c_decodes_python_encoded_messages(tool, msg, seq):
    layout = LAYOUTS[type(msg)]
    out = tool.decode("mcu" if layout.to_mcu else "host", encode(msg, seq))
    assert len(out.frames) == 1
    code, got_seq, body = out.frames[0]
    assert (code, got_seq) == (layout.code, seq)
    assert type(msg)(*layout.body.unpack(body)) == msg


@given(messages(), seqs)
def test_c_encodes_messages_like_python(tool, msg, seq):
    layout = LAYOUTS[type(msg)]
    wire = tool.encode(layout.code, seq, body_of(msg))
    assert wire == encode(msg, seq)
    assert Decoder("mcu" if layout.to_mcu else "host").feed(wire) == [(seq, msg)]


@settings(max_examples=300)
@given(garbage)
def test_c_decoder_matches_python_on_random_bytes(tool, data):
    for receiver in ("mcu", "host"):
        assert tool.decode(receiver, data) == python_decode(receiver, data)


@settings(max_examples=400)
@given(mutated_streams())
def test_c_decoder_matches_python_on_mutated_frame_streams(tool, data):
    for receiver in ("mcu", "host"):
        assert tool.decode(receiver, data) == python_decode(receiver, data)
