"""The Python decoder (protocol/codec.py) under hypothesis: on any byte stream, cut into any
chunks, it never raises, never yields an invalid frame, and its counters add up.

Run as a script for a longer, time-bounded fuzz (`make fuzz`):

    .venv/bin/python tests/test_decoder_fuzz.py --seconds 60
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import astuple

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.codec import MAX_ENCODED, Decoder, encode
from protocol.messages import LAYOUTS, field_names

_FIELD = {"B": st.integers(0, 0xFF), "H": st.integers(0, 0xFFFF), "h": st.integers(-0x8000, 0x7FFF)}
MESSAGES = st.one_of(
    [
        st.tuples(*[_FIELD[c] for c in layout.body.format[1:]]).map(lambda v, cls=cls: cls(*v))
        for cls, layout in LAYOUTS.items()
    ]
)


@st.composite
def mutated_frames(draw) -> bytes:
    """A valid frame, then a few bit flips, insertions, deletions or truncations."""
    data = bytearray(encode(draw(MESSAGES), draw(st.integers(0, 255))))
    for _ in range(draw(st.integers(0, 3))):
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        kind = draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
        if kind == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "insert":
            data.insert(i, draw(st.integers(0, 255)))
        elif kind == "delete":
            del data[i]
        else:
            del data[i:]
    return bytes(data)


PIECES = st.one_of(
    MESSAGES.flatmap(lambda m: st.integers(0, 255).map(lambda s, m=m: encode(m, s))),
    mutated_frames(),
    st.binary(max_size=60),
    st.binary(min_size=30, max_size=120).map(lambda b: b.replace(b"\x00", b"\x01")),  # oversize
    st.just(b"\x00"),
)
STREAMS = st.lists(PIECES, max_size=12).map(b"".join)


def check_stream(receiver: str | None, stream: bytes, cuts: list[int]) -> None:
    decoder = Decoder(receiver)
    frames, rejected = [], []
    edges = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    for a, b in zip(edges, edges[1:], strict=False):
        frames += decoder.feed(stream[a:b])
        rejected += decoder.rejected
    candidates = [c for c in stream.split(b"\x00")[:-1] if c]
    stats = decoder.stats
    # Counters: each non-empty candidate is one valid frame or one error, never both.
    assert stats.rx_frames == len(frames)
    assert stats.rx_frames + stats.errors == len(candidates)
    assert len(rejected) == stats.unknown_type + stats.bad_length
    # Chunking does not matter.
    whole = Decoder(receiver)
    assert whole.feed(stream) == frames and whole.stats == stats
    # Every frame is valid: an accepted type, fields in range, and exactly as the encoder
    # would write it (so its CRC was right and its COBS canonical).
    valid = [c for c in candidates if len(c) <= MAX_ENCODED]
    for seq, msg in frames:
        layout = LAYOUTS[type(msg)]
        assert receiver is None or layout.to_mcu == (receiver == "mcu")
        assert len(field_names(type(msg))) == len(astuple(msg))
        assert encode(msg, seq)[:-1] in valid  # encode() range-checks every field
    lost = 0
    for (a, _), (b, _) in zip(frames, frames[1:], strict=False):
        lost += (b - a - 1) % 256
    assert stats.lost_frames == lost
    for r in rejected:
        assert r.reason in (1, 3)


@given(st.sampled_from(["mcu", "host", None]), STREAMS, st.lists(st.integers(0, 10_000), max_size=6))
@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None, derandomize=True)
def test_decoder_never_raises_never_yields_an_invalid_frame_and_counts_add_up(receiver, stream, cuts):
    check_stream(receiver, stream, cuts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="time-bounded hypothesis fuzz of protocol.codec.Decoder")
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args(argv)
    runs = 0

    @given(st.sampled_from(["mcu", "host", None]), STREAMS, st.lists(st.integers(0, 10_000), max_size=6))
    @settings(max_examples=400, suppress_health_check=list(HealthCheck), deadline=None, database=None)
    def fuzz(receiver, stream, cuts):
        nonlocal runs
        runs += 1
        check_stream(receiver, stream, cuts)

    start = time.monotonic()
    batches = 0
    while time.monotonic() - start < args.seconds:
        try:
            fuzz()
        except Exception as exc:  # a falsifying example: hypothesis has printed it
            print(f"python decoder fuzz: CRASH after {runs} executions: {type(exc).__name__}: {exc}")
            return 1
        batches += 1
    print(
        f"python decoder fuzz: {runs} executions in {time.monotonic() - start:.0f} s ({batches} batches), no crash"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
