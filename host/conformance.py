"""python -m host.conformance --port PORT: check a device against protocol v1.

Runs the checks below against whatever is on the port (the emulator's pty or a real board)
and prints PASS/FAIL for each; exits 0 only if all pass. The clamp check drives both motors
at full duty for one sample period, so put a real robot on blocks first. The device is left
with streaming off, motors stopped and the default settings.
"""

from __future__ import annotations

import argparse
import contextlib
import struct
import sys
import time
from collections.abc import Callable

from cobs import cobs

import protocol as p

from .link import DEFAULT_BAUD, LinkError, RobotLink


class CheckFailed(Exception):
    pass


def expect(condition: bool, message: str) -> None:
    if not condition:
        raise CheckFailed(message)


def raw_frame(type_code: int, seq: int, body: bytes, crc_xor: int = 0) -> bytes:
    head = bytes((type_code, seq)) + body
    return cobs.encode(head + struct.pack("<H", p.crc16(head) ^ crc_xor)) + b"\x00"


def silent(link: RobotLink, seconds: float = 0.15) -> list:
    """Frames (other than SAMPLEs) that arrive within seconds."""
    end, got = time.monotonic() + seconds, []
    while time.monotonic() < end:
        with contextlib.suppress(LinkError):
            got.append(link.receive(object, 0.02)[1])
    return [m for m in got if not isinstance(m, p.Sample)]


def check_hello(link: RobotLink) -> None:
    info = link.hello()
    expect(info.proto_version == 1, f"proto_version {info.proto_version}, expected 1")
    expect(info.pwm_max > 0 and info.encoder_cpr > 0, f"pwm_max/encoder_cpr must be > 0: {info}")


def check_config_applies(link: RobotLink) -> None:
    info = link.configure(20, 4, stream=False)
    expect((info.period_ms, info.watchdog_periods, info.flags) == (20, 4, 0), f"INFO after CONFIG: {info}")


def check_config_bad_values_nack(link: RobotLink) -> None:
    link.configure(16, 6, stream=False)
    for bad in (p.Config(0, 6, 0), p.Config(101, 6, 0), p.Config(16, 0, 0), p.Config(16, 6, 0x80)):
        nack = link.request(bad, p.Nack)
        expect((nack.rejected_type, nack.reason) == (0x02, 2), f"{bad} answered {nack}, expected NACK 2/2")
    info = link.hello()
    expect(
        (info.period_ms, info.watchdog_periods, info.flags) == (16, 6, 0), "a refused CONFIG changed settings"
    )


def expect_nack_and_count(link: RobotLink, frame: bytes, nack: tuple[int, int], counter: str) -> None:
    """frame gets NACK (type, reason) and is counted once in the STATS counter named."""
    before = getattr(link.stats(), counter)
    link.send_raw(frame)
    _, got = link.receive(p.Nack, 1.0)
    expect((got.rejected_type, got.reason) == nack, f"got {got}, expected NACK {nack[0]:#04x}/{nack[1]}")
    expect(getattr(link.stats(), counter) == (before + 1) % 65536, f"{counter} did not count the frame")


def check_unknown_type_nack(link: RobotLink) -> None:
    expect_nack_and_count(link, raw_frame(0x7E, 0, b""), (0x7E, 3), "unknown_type")


def check_bad_length_nack(link: RobotLink) -> None:
    expect_nack_and_count(link, raw_frame(0x03, 0, b"\x01\x02\x03\x04"), (0x03, 1), "bad_length")


def check_bad_crc_is_dropped(link: RobotLink) -> None:
    before = link.stats().crc_errors
    link.send_raw(raw_frame(0x01, 0, b"", crc_xor=0x0100))
    answers = silent(link)
    expect(not answers, f"a HELLO with a bad CRC was answered: {answers}")
    expect(link.stats().crc_errors == (before + 1) % 65536, "crc_errors did not count the frame")


def check_garbage_is_a_framing_error(link: RobotLink) -> None:
    before = link.stats().framing_errors
    link.send_raw(bytes([0x40, 0x41, 0x42, 0x00]))
    expect(not silent(link), "garbage was answered")
    expect(link.stats().framing_errors == (before + 1) % 65536, "framing_errors did not count the garbage")


def check_streaming_is_periodic(link: RobotLink) -> None:
    link.configure(16, 6, stream=True)
    seqs, ticks = [], []
    for _ in range(20):
        seq, sample = link.receive(p.Sample, 0.5)  # every SAMPLE, in order (none skipped)
        seqs.append(seq)
        ticks.append(sample.tick)
        link.pwm(seq, 0, 0)
    expect(
        all((b - a) % 65536 == 1 for a, b in zip(ticks, ticks[1:], strict=False)),
        f"ticks not consecutive: {ticks}",
    )
    expect(
        all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False)), f"seq not consecutive: {seqs}"
    )


def check_clamp_and_late_status(link: RobotLink) -> None:
    # Requests while streaming go right after an answer, so a lockstep emulator is not kept
    # waiting for one.
    seq, _ = link.next_sample()
    link.pwm(seq, 0, 0)
    late_before = link.stats().late_commands
    seq, _ = link.next_sample()
    link.pwm(seq, 5000, -5000)
    seq, sample = link.next_sample()
    link.pwm(seq, 0, 0)
    expect(sample.status & p.STATUS_CLAMPED, f"status {sample.status:#x} after an out-of-range PWM")
    seq, sample = link.next_sample()
    link.pwm((seq + 128) % 256, 0, 0)  # answers no SAMPLE that was sent
    seq, sample = link.next_sample()
    link.pwm(seq, 0, 0)
    expect(sample.status & p.STATUS_LATE, f"status {sample.status:#x} after a late PWM")
    expect(not sample.status & p.STATUS_CLAMPED, "clamp flag not cleared by an in-range PWM")
    # At least the deliberate one: on a real-time link a slow host adds late answers of its own.
    expect((link.stats().late_commands - late_before) % 65536 >= 1, "late_commands did not count")


def check_watchdog_trips(link: RobotLink) -> None:
    info = link.configure(16, 3, stream=True)
    seq, _ = link.next_sample()
    link.pwm(seq, 0, 0)
    trips = link.stats().watchdog_trips
    # Then silence: a lockstep emulator follows the wall clock after 1 s without an answer.
    end = time.monotonic() + 3.0 + info.watchdog_periods * info.period_ms / 1000.0
    tripped = False
    while not tripped and time.monotonic() < end:
        _, sample = link.next_sample(timeout_s=3.0)
        tripped = bool(sample.status & p.STATUS_WATCHDOG)
    expect(tripped, "no watchdog stop after the host went quiet")
    expect((link.stats().watchdog_trips - trips) % 65536 >= 1, "watchdog_trips did not count")


CHECKS: list[Callable[[RobotLink], None]] = [
    check_hello,
    check_config_applies,
    check_config_bad_values_nack,
    check_unknown_type_nack,
    check_bad_length_nack,
    check_bad_crc_is_dropped,
    check_garbage_is_a_framing_error,
    check_streaming_is_periodic,
    check_clamp_and_late_status,
    check_watchdog_trips,
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.conformance", description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", required=True, help="serial port or pyserial URL")
    ap.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    args = ap.parse_args(argv)
    failed = 0
    try:
        link = RobotLink(args.port, args.baud)
    except LinkError as exc:
        print(f"conformance: error: {exc}", file=sys.stderr)
        return 2
    with link:
        for check in CHECKS:
            name = check.__name__.removeprefix("check_")
            try:
                check(link)
                print(f"PASS {name}")
            except (CheckFailed, LinkError) as exc:
                failed += 1
                print(f"FAIL {name}: {exc}")
                if check is check_hello:
                    print("conformance: the device does not speak protocol v1; the other checks were not run")
                    return 1
        try:
            link.stop()
            link.configure(16, 6, stream=False)
        except LinkError as exc:
            print(f"conformance: could not restore the defaults: {exc}", file=sys.stderr)
    print(f"conformance: {len(CHECKS) - failed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
