"""Checks of bad frames: each dropped and counted once, NACKed when SPEC §4 says so, flagged in status."""

from __future__ import annotations

from cobs import cobs

import protocol as p
from protocol.conformance.harness import (
    GRACE_S,
    CheckFailed,
    Device,
    describe,
    expect,
    raw_frame,
    stats_delta,
)
from protocol.conformance.session import Stream


def _error_check(
    dev: Device, data: bytes, counter: str | None, nacks: list[tuple[int, int]], valid_frames: int = 0
) -> str:
    """Send data; exactly `counter` moves by one (and rx_frames by the valid frames plus the
    GET_STATS), and the answers are exactly `nacks` (plus one INFO per valid HELLO)."""
    dev.settle()
    before = dev.stats()
    dev.link.send_raw(data)
    after, answers = dev.request(p.GetStats(), (p.Stats,))
    answers += dev.listen(GRACE_S)
    delta = stats_delta(before, after)
    want = dict.fromkeys(delta, 0)
    want["rx_frames"] = 1 + valid_frames
    if counter:
        want[counter] = 1
    got_nacks = [(m.rejected_type, m.reason) for m in answers if isinstance(m, p.Nack)]
    others = [m for m in answers if not isinstance(m, (p.Nack, p.Info))]
    infos = sum(isinstance(m, p.Info) for m in answers)
    measured = f"{describe(delta)}; answers: " + (
        ", ".join([f"NACK {t:#04x}/{r}" for t, r in got_nacks] + ["INFO"] * infos) or "none"
    )
    expect(delta == want, f"counted {describe(delta)}, expected {describe(want)} (GET_STATS included)")
    expect(
        got_nacks == nacks, f"answers {measured.split('; answers: ')[1]}, expected NACKs {nacks or 'none'}"
    )
    expect(infos == valid_frames and not others, f"unexpected answers: {answers}")
    return measured


def check_err_bad_crc(dev: Device) -> str:
    """A HELLO with a wrong CRC: dropped, crc_errors +1, no answer."""
    return _error_check(dev, raw_frame(0x01, 7, b"", crc_xor=0x0100), "crc_errors", [])


def check_err_bad_cobs(dev: Device) -> str:
    """A COBS code pointing past the delimiter: framing_errors +1, no answer."""
    return _error_check(dev, bytes([0x08, 0x01, 0x02, 0x03, 0x00]), "framing_errors", [])


def check_err_oversize(dev: Device) -> str:
    """200 bytes without a delimiter: counted once as a framing error, no answer."""
    return _error_check(dev, bytes([0x41]) * 200 + b"\x00", "framing_errors", [])


def check_err_too_short(dev: Device) -> str:
    """A well-formed COBS payload of 3 bytes: framing_errors +1, no answer."""
    return _error_check(dev, cobs.encode(b"\x01\x05\x09") + b"\x00", "framing_errors", [])


def check_err_wrong_length(dev: Device) -> str:
    """A PWM with a 4-byte body (good CRC): bad_length +1, NACK(0x03, 1)."""
    return _error_check(
        dev, raw_frame(0x03, 9, b"\x00\x10\x00\x10"), "bad_length", [(0x03, p.NACK_BAD_LENGTH)]
    )


def check_err_unknown_type(dev: Device) -> str:
    """Type 0x7E, then a host-bound SAMPLE sent to the MCU: unknown_type +1 each, NACK(type, 3)."""
    a = _error_check(dev, raw_frame(0x7E, 3, b""), "unknown_type", [(0x7E, p.NACK_UNKNOWN_TYPE)])
    b = _error_check(dev, raw_frame(0x82, 4, bytes(8)), "unknown_type", [(0x82, p.NACK_UNKNOWN_TYPE)])
    return f"0x7E: {a}; 0x82: {b}"


def check_resync(dev: Device) -> str:
    """After garbage, a cut frame, or garbage glued to a frame, the receiver starts afresh at the
    byte after the next 0x00: the next frame is answered and each bad candidate counted once
    (as the reference decoder, protocol/codec.py, counts it)."""
    hello = p.encode(p.Hello(), 0)
    streams = {
        "garbage": bytes([0x13, 0x37, 0xAA, 0x55] * 10) + b"\x00" + hello,
        "cut frame": hello[:3] + b"\x00" + hello,
        "glued frame": bytes([0x05, 0x11, 0x22]) + hello + hello,
        "stray zeros": b"\x00\x00\x00" + hello,
    }
    parts = []
    for name, data in streams.items():
        ref = p.Decoder("mcu")
        frames = ref.feed(data)
        errors = {
            k: getattr(ref.stats, k) for k in ("crc_errors", "framing_errors", "unknown_type", "bad_length")
        }
        counter = [k for k, v in errors.items() if v]
        assert len(frames) == 1 and sum(errors.values()) <= 1, name  # the streams are built so
        try:
            got = _error_check(dev, data, counter[0] if counter else None, [], valid_frames=1)
        except CheckFailed as exc:
            raise CheckFailed(f"{name}: {exc}") from None
        parts.append(f"{name}: {got.split(';')[0]}")
    return "; ".join(parts)


def check_rx_error_status(dev: Device) -> str:
    """Each class of bad frame while streaming (a bad CRC, an unknown type, a wrong length) sets
    status bit3 in the next SAMPLE sent, and the SAMPLE after that has it clear again."""
    dev.settle()
    bad_frames = (
        ("bad CRC", raw_frame(0x04, 1, b"", crc_xor=0x0001)),  # a STOP with a spoilt CRC
        ("unknown type", raw_frame(0x7E, 2, b"")),
        ("wrong length", raw_frame(0x03, 3, b"\x00\x00\x00\x00")),  # a PWM body of 4 bytes
    )
    s = Stream(dev)
    s.step()
    s.step()
    report, problems = [], []
    for what, frame in bad_frames:
        first = len(s.samples)
        dev.link.send_raw(frame)
        # Up to the SAMPLE that reflects a PWM sent after the bad frame, one SAMPLE is flagged.
        for _ in range(4):
            if s.step().status is not None:
                break
        s.step()
        s.step()
        after = [x.status for _, x, _ in s.samples[first:]]
        flagged = [i for i, st in enumerate(after) if st & p.STATUS_RX_ERROR]
        report.append(f"{what}: " + " ".join(f"{st:#04x}" for st in after))
        if not flagged:
            problems.append(f"receive-error bit never set after a frame with a {what}")
        elif not (flagged[0] + 1 < len(after) and not after[flagged[0] + 1] & p.STATUS_RX_ERROR):
            problems.append(f"receive-error bit not cleared by the SAMPLE after the {what}")
    s.close()
    measured = "statuses after each bad frame: " + "; ".join(report)
    expect(not problems, f"{', '.join(problems)}: {measured}")
    return measured
