"""python -m protocol.conformance --port PORT: check a device against protocol v1 (SPEC.md).

Talks to whatever is on the port (a real board, the emulator's pty in either clock, a
fault-injecting proxy) through ``protocol.link.RobotLink`` and knows nothing else about it. Each
check prints one line, ``PASS``, ``FAIL`` or ``SKIP``, its name and what it measured; the
process exits 0 when no check failed, 1 when one did and 2 when the port cannot be opened.

Timing is measured on the MCU's own clock wherever the protocol allows: a SAMPLE's ``tick``
numbers its period, and ``applied_seq`` tells which PWM the MCU had received when it sent the
SAMPLE. So the watchdog, late and clamp checks are exact on a slow or busy host and on a
lockstep emulator. Only the SAMPLE period itself is measured on the host's wall clock, as the
median slope of arrival time against tick, which shrugs off scheduling delays.

Several checks drive the motors (up to full duty for one period): put a real robot on blocks.
The device is left with streaming off, motors stopped and the default settings.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import signal
import statistics
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from cobs import cobs

import protocol as p
from protocol.link import DEFAULT_BAUD, LinkError, LinkPortError, LinkTimeout, RobotLink, count_delta

ANSWER_S = 2.5  # a lockstep emulator holds frames up to 1 s while it waits for an answer
SAMPLE_S = 2.5  # ... and a SAMPLE likewise
GRACE_S = 0.05  # listening for stray answers after the one expected
COUNTERS = ("rx_frames", "crc_errors", "framing_errors", "overruns", "unknown_type", "bad_length")


class CheckFailed(Exception):
    """A check found the device at odds with the SPEC; the message says how."""


class Skipped(Exception):
    """A check cannot run on this device (e.g. no way to reset it)."""


def expect(condition: bool, message: str) -> None:
    if not condition:
        raise CheckFailed(message)


def raw_frame(type_code: int, seq: int, body: bytes, crc_xor: int = 0) -> bytes:
    """Wire bytes of a frame with any type and body; crc_xor spoils the CRC."""
    head = bytes((type_code, seq)) + body
    return cobs.encode(head + struct.pack("<H", p.crc16(head) ^ crc_xor)) + b"\x00"


@dataclass
class Device:
    """The link to the device under test and what the suite learnt about it."""

    link: RobotLink
    reset: Callable[[], None] | None = None
    info: p.Info | None = None

    @property
    def pwm_max(self) -> int:
        return self.info.pwm_max if self.info else 1023

    # --- requests that keep a streaming (or lockstep) device moving --------------------------

    def request(self, msg: p.Message, answers: tuple[type, ...]) -> tuple[p.Message, list[p.Message]]:
        """Send msg; return its answer (the first frame of one of the answer kinds) and every
        other non-SAMPLE frame received before it. SAMPLEs meanwhile are answered with STOP,
        so a lockstep emulator is not kept waiting."""
        link = self.link
        link._pending = [f for f in link._pending if not isinstance(f[1], answers)]
        link.send(msg)
        end, others = time.monotonic() + ANSWER_S, []
        while True:
            try:
                _, got = link.receive(object, max(0.0, end - time.monotonic()))
            except LinkTimeout:
                names = " or ".join(k.__name__.upper() for k in answers)
                raise CheckFailed(
                    f"no {names} within {ANSWER_S:g} s after {type(msg).__name__.upper()}"
                ) from None
            if isinstance(got, answers):
                return got, others
            if isinstance(got, p.Sample):
                link.stop()
            else:
                others.append(got)

    def stats(self) -> p.Stats:
        return self.request(p.GetStats(), (p.Stats,))[0]

    def hello(self) -> p.Info:
        return self.request(p.Hello(), (p.Info,))[0]

    def listen(self, seconds: float) -> list[p.Message]:
        """Non-SAMPLE frames arriving within seconds (SAMPLEs are answered with STOP)."""
        got = []
        for _, msg in self.link.drain(seconds):
            if isinstance(msg, p.Sample):
                self.link.stop()
            else:
                got.append(msg)
        return got

    def settle(self) -> None:
        """Motors off, streaming off, default settings, nothing queued."""
        self.link.stop()
        info, _ = self.request(p.Config(16, 6, 0), (p.Info,))
        expect(
            (info.period_ms, info.watchdog_periods, info.flags) == (16, 6, 0), f"CONFIG not applied: {info}"
        )
        self.listen(GRACE_S)


def stats_delta(before: p.Stats, after: p.Stats) -> dict[str, int]:
    return {
        name: (getattr(after, name) - getattr(before, name)) % 65536
        for name in (*COUNTERS, "watchdog_trips", "late_commands")
    }


def describe(delta: dict[str, int]) -> str:
    moved = [f"{k} +{v}" for k, v in delta.items() if v]
    return ", ".join(moved) or "no counter moved"


# --- streaming ---------------------------------------------------------------------------------


@dataclass
class Step:
    """One PWM the suite sent and what the MCU reported after it."""

    sample_seq: int
    duty_r: int
    duty_l: int
    status: int | None  # of the next SAMPLE, if that SAMPLE reflects this PWM (applied_seq)
    late: bool  # by the SPEC's rule, known exactly from applied_seq


@dataclass
class Stream:
    """A streaming session: every SAMPLE is received in order; the suite answers the newest one.

    ``current`` is the newest SAMPLE not answered yet. A PWM answering SAMPLE s is *observed*
    when the next SAMPLE's ``applied_seq`` is s: it then reached the MCU before that SAMPLE was
    sent, so that SAMPLE's status describes it, and it was on time unless it named another seq.
    A PWM the next SAMPLE does not reflect arrived after it, so it was late.
    """

    dev: Device
    period_ms: int
    watchdog_periods: int
    samples: list[tuple[int, p.Sample, float]] = field(default_factory=list)  # (seq, sample, t)
    frames: list[tuple[int, p.Message]] = field(default_factory=list)  # every frame, as numbered
    steps: list[Step] = field(default_factory=list)
    current: tuple[int, p.Sample] | None = None

    def __post_init__(self) -> None:
        info, _ = self.dev.request(p.Config(self.period_ms, self.watchdog_periods, p.FLAG_STREAM), (p.Info,))
        expect(info.flags & p.FLAG_STREAM, f"streaming not switched on: {info}")
        self.current = self.next_sample()

    def next_sample(self, timeout_s: float = SAMPLE_S) -> tuple[int, p.Sample]:
        end = time.monotonic() + timeout_s
        while True:
            try:
                seq, msg = self.dev.link.receive(object, max(0.0, end - time.monotonic()))
            except LinkTimeout:
                raise CheckFailed(f"no SAMPLE within {timeout_s:g} s while streaming") from None
            self.frames.append((seq, msg))
            if isinstance(msg, p.Sample):
                self.samples.append((seq, msg, time.monotonic()))
                return seq, msg

    def step(self, duty_r: int = 0, duty_l: int = 0, sample_seq: int | None = None) -> Step:
        """Answer the current SAMPLE with a PWM (naming sample_seq instead, if given, which makes
        it late) and wait for the next SAMPLE."""
        seq, _ = self.current
        named = seq if sample_seq is None else sample_seq
        self.dev.link.pwm(named, duty_r, duty_l)
        self.current = self.next_sample()
        reflected = self.current[1].applied_seq == named
        step = Step(
            named,
            duty_r,
            duty_l,
            self.current[1].status if reflected else None,
            late=named != seq or not reflected,
        )
        self.steps.append(step)
        return step

    def observe(self, duty_r: int = 0, duty_l: int = 0, sample_seq: int | None = None, tries: int = 4) -> int:
        """Status the MCU reports right after this PWM (retried while a slow host missed it)."""
        for _ in range(tries):
            step = self.step(duty_r, duty_l, sample_seq)
            if step.status is not None:
                return step.status
        raise CheckFailed(f"no SAMPLE reflected the PWM in {tries} tries (applied_seq never matched)")

    def wait(self, ticks: int, until: Callable[[p.Sample], bool] | None = None) -> list[p.Sample]:
        """Stop answering; collect SAMPLEs for `ticks` periods (or until `until` holds)."""
        start = self.current[1].tick
        got = [self.current[1]]
        # A lockstep emulator waits 1 s for the answer, then follows the wall clock.
        end = time.monotonic() + 1.5 + 3 * ticks * self.period_ms / 1000.0
        while (got[-1].tick - start) % 65536 < ticks:
            if until is not None and until(got[-1]):
                break
            self.current = self.next_sample(max(0.1, end - time.monotonic()))
            got.append(self.current[1])
        return got

    def close(self) -> None:
        """STOP, streaming off; every SAMPLE sent before the INFO is received (and answered
        with STOP), so ``samples`` ends with the last one the MCU sent."""
        link = self.dev.link
        link.stop()
        link._pending = [f for f in link._pending if not isinstance(f[1], p.Info)]
        link.send(p.Config(16, 6, 0))
        end = time.monotonic() + ANSWER_S
        while True:
            try:
                seq, msg = link.receive(object, max(0.0, end - time.monotonic()))
            except LinkTimeout:
                raise CheckFailed(f"no INFO within {ANSWER_S:g} s after CONFIG") from None
            self.frames.append((seq, msg))
            if isinstance(msg, p.Info):
                break
            if isinstance(msg, p.Sample):
                self.samples.append((seq, msg, time.monotonic()))
                link.stop()
        self.dev.listen(GRACE_S)

    def ticks(self) -> list[int]:
        return [s.tick for _, s, _ in self.samples]


# --- the checks --------------------------------------------------------------------------------


def check_hello(dev: Device) -> str:
    """HELLO gets INFO with sane fields; a second HELLO gets the same INFO."""
    dev.listen(GRACE_S)
    a = dev.hello()
    b = dev.hello()
    dev.info = a
    expect(a.proto_version == p.PROTO_VERSION, f"proto_version {a.proto_version}, expected 1")
    expect(0 < a.pwm_max <= 0x7FFF, f"pwm_max {a.pwm_max} is not a positive i16 duty")
    expect(a.encoder_cpr > 0, f"encoder_cpr {a.encoder_cpr}")
    expect(1 <= a.period_ms <= 100, f"period_ms {a.period_ms} outside 1..100")
    expect(a.watchdog_periods >= 1, "watchdog_periods 0")
    expect(not a.flags & 0xFE, f"reserved flags set: {a.flags:#04x}")
    expect(a == b, f"a second HELLO changed something: {a} then {b}")
    return (
        f"proto {a.proto_version}, fw_version {a.fw_version:#06x}, boot_id {a.boot_id}, "
        f"pwm_max {a.pwm_max}, encoder_cpr {a.encoder_cpr}, settings {a.period_ms}/{a.watchdog_periods}/{a.flags}"
    )


def check_config_echo(dev: Device) -> str:
    """Valid CONFIGs are applied and echoed in INFO, and a HELLO after one reports it too; the
    other INFO fields stay."""
    dev.settle()
    echoed = []
    for cfg in ((20, 4, 0), (1, 1, 0), (100, 255, 0), (50, 6, 1)):
        info, _ = dev.request(p.Config(*cfg), (p.Info, p.Nack))
        expect(isinstance(info, p.Info), f"CONFIG {cfg} refused: {info}")
        got = (info.period_ms, info.watchdog_periods, info.flags)
        expect(got == cfg, f"CONFIG {cfg} echoed as {got}")
        if not cfg[2]:  # not streaming: HELLO reports the settings and keeps them
            again = dev.hello()
            kept = (again.period_ms, again.watchdog_periods, again.flags)
            expect(kept == cfg, f"a HELLO after CONFIG {cfg} reports {kept}")
        fixed = (info.proto_version, info.fw_version, info.boot_id, info.pwm_max, info.encoder_cpr)
        ref = dev.info
        expect(
            fixed == (ref.proto_version, ref.fw_version, ref.boot_id, ref.pwm_max, ref.encoder_cpr),
            f"CONFIG {cfg} changed fixed INFO fields: {info}",
        )
        echoed.append("/".join(map(str, got)))
    dev.settle()
    return "echoed " + ", ".join(echoed)


def check_config_bad_values(dev: Device) -> str:
    """Out-of-range CONFIGs get NACK(0x02, 2) and change nothing (nor start streaming)."""
    dev.settle()
    dev.request(p.Config(20, 4, 0), (p.Info,))
    bad = [
        (0, 4, 0),
        (101, 4, 0),
        (255, 4, 0),
        (20, 0, 0),
        (20, 4, 0x02),
        (20, 4, 0x80),
        (0, 0, 0x03),
        (20, 4, 0x81),
    ]
    for cfg in bad:
        got, _ = dev.request(p.Config(*cfg), (p.Nack, p.Info))
        expect(isinstance(got, p.Nack), f"CONFIG {cfg} was accepted: {got}")
        expect(
            (got.rejected_type, got.reason) == (0x02, 2),
            f"CONFIG {cfg}: NACK {got.rejected_type:#04x}/{got.reason}",
        )
    info = dev.hello()
    now = (info.period_ms, info.watchdog_periods, info.flags)
    samples = [m for _, m in dev.link.drain(0.2) if isinstance(m, p.Sample)]
    dev.settle()
    expect(now == (20, 4, 0), f"settings changed to {now} by refused CONFIGs")
    expect(not samples, f"a refused CONFIG started streaming ({len(samples)} SAMPLEs)")
    return f"{len(bad)}/{len(bad)} NACK 0x02/2, settings unchanged 20/4/0"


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
    return _error_check(dev, raw_frame(0x03, 9, b"\x00\x10\x00\x10"), "bad_length", [(0x03, 1)])


def check_err_unknown_type(dev: Device) -> str:
    """Type 0x7E, then a host-bound SAMPLE sent to the MCU: unknown_type +1 each, NACK(type, 3)."""
    a = _error_check(dev, raw_frame(0x7E, 3, b""), "unknown_type", [(0x7E, 3)])
    b = _error_check(dev, raw_frame(0x82, 4, bytes(8)), "unknown_type", [(0x82, 3)])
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


def check_tick_and_seq(dev: Device) -> str:
    """While streaming, tick +1 per SAMPLE, seq +1 per frame of any type (a STATS in between),
    and a new streaming session goes on from the last tick."""
    dev.settle()
    s = Stream(dev, 16, 6)
    for i in range(25):
        s.step()
        if i == 10:
            dev.link.send(p.GetStats())  # its STATS takes a seq between two SAMPLEs
    s.step()
    s.close()
    ticks = s.ticks()
    seqs = [seq for seq, _ in s.frames]
    expect(any(isinstance(m, p.Stats) for _, m in s.frames), "no STATS while streaming")
    tick_steps = {(b - a) % 65536 for a, b in zip(ticks, ticks[1:], strict=False)}
    expect(tick_steps == {1}, f"tick steps {sorted(tick_steps)} (ticks {ticks[:4]}...), expected 1")
    seq_steps = {(b - a) % 256 for a, b in zip(seqs, seqs[1:], strict=False)}
    expect(seq_steps == {1}, f"seq steps {sorted(seq_steps)}, expected 1 across every frame")
    last = ticks[-1]
    s2 = Stream(dev, 16, 6)
    s2.step()
    s2.close()
    first = s2.ticks()[0]
    expect(first == (last + 1) % 65536, f"streaming again started at tick {first}, expected {last + 1}")
    return (
        f"{len(ticks)} SAMPLEs, ticks {ticks[0]}..{ticks[-1]} consecutive, seq +1 over "
        f"{len(seqs)} frames (a STATS included), next session from tick {first}"
    )


def check_sample_period(dev: Device) -> str:
    """SAMPLEs come every period_ms: the median slope of host arrival time against tick is
    within 2 % of period_ms. Jitter (host scheduling included) is reported, not judged."""
    dev.settle()
    period = 16
    s = Stream(dev, period, 6)  # never answered: no PWM, so the watchdog stays disarmed
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0 or len(s.samples) < 40:
        s.current = s.next_sample()
        if time.monotonic() - t0 > 6.0:
            break
    s.close()
    tick0 = s.samples[0][1].tick
    pts = [((x.tick - tick0) % 65536, t) for _, x, t in s.samples]
    n = len(pts)
    expect(n >= 20, f"only {n} SAMPLEs in {time.monotonic() - t0:.1f} s")
    # Median of the slopes over pairs h SAMPLEs apart: the arrival delays of the two ends
    # cancel in the median, and a stalled first SAMPLE, a burst after a scheduling hiccup or a
    # clock slip spoils only the pairs that span it.
    h = max(5, n // 8)
    slopes = [(pts[i + h][1] - pts[i][1]) / max(1, pts[i + h][0] - pts[i][0]) for i in range(n - h)]
    est_s = statistics.median(slopes)
    offset = statistics.median(t - k * est_s for k, t in pts)
    dev_ms = sorted(abs(t - k * est_s - offset) * 1000.0 for k, t in pts)
    p95 = dev_ms[int(0.95 * (n - 1))]
    err = (est_s * 1000.0 - period) / period
    measured = (
        f"period {est_s * 1000.0:.3f} ms ({err * 100:+.2f} % of {period}), "
        f"jitter p95 {p95:.1f} ms, max {dev_ms[-1]:.1f} ms, over {n} SAMPLEs"
    )
    expect(abs(err) <= 0.02, measured)
    return measured


def check_pwm_direction(dev: Device) -> str:
    """PWM takes effect: each wheel's counts move the way its duty says, right and left apart."""
    dev.settle()
    d = max(1, dev.pwm_max // 3)
    s = Stream(dev, 16, 6)
    moves = []
    for dr, dl in ((d, -d), (-d, d)):
        for _ in range(20):
            s.step(dr, dl)
        a = s.current[1]
        for _ in range(10):
            s.step(dr, dl)
        b = s.current[1]
        moves.append((dr, dl, count_delta(a.count_r, b.count_r), count_delta(a.count_l, b.count_l)))
    s.close()
    text = "; ".join(
        f"duty {dr:+d}/{dl:+d}: counts {cr:+d}/{cl:+d} in 10 periods" for dr, dl, cr, cl in moves
    )
    for dr, dl, cr, cl in moves:
        expect(cr * dr > 0 and cl * dl > 0, f"counts moved against the duty: {text}")
    return text


def check_clamp(dev: Device) -> str:
    """A duty beyond ±pwm_max sets status bit1 (clamped); one within range, ±pwm_max itself
    included, clears it."""
    dev.settle()
    m = dev.pwm_max
    s = Stream(dev, 16, 6)
    seen = []
    for dr, dl, want in (
        (0, 0, False),
        (m + 1, 0, True),
        (0, 0, False),
        (0, -m - 1, True),
        (m, -m, False),
        (0x7FFF, -0x8000, True),
        (0, 0, False),
    ):
        status = s.observe(dr, dl)
        seen.append(f"{dr:+d}/{dl:+d}:{'C' if status & p.STATUS_CLAMPED else '-'}")
        if bool(status & p.STATUS_CLAMPED) != want:
            s.close()
            raise CheckFailed(
                f"duty {dr:+d}/{dl:+d} (pwm_max {m}): clamped bit {'not ' * want}set; {' '.join(seen)}"
            )
    s.close()
    return "clamped bit after " + " ".join(seen)


def check_late(dev: Device) -> str:
    """A PWM naming another SAMPLE's seq is applied but late: status bit2, late_commands +1;
    the next PWM on time clears the bit. Every PWM the suite sent is judged exactly (on time or
    late) from applied_seq, so late_commands must move by exactly the late ones."""
    dev.settle()
    before = dev.stats()
    s = Stream(dev, 16, 6)
    s.step()
    seq = s.current[0]
    late_status = s.observe(0, 0, sample_seq=(seq + 128) % 256)
    cleared = s.observe(0, 0)
    s.step()
    s.close()
    after = dev.stats()
    counted = stats_delta(before, after)["late_commands"]
    expected = sum(st.late for st in s.steps)
    measured = f"status {late_status:#04x} after the late PWM, {cleared:#04x} after the next; late_commands +{counted} (expected +{expected} of {len(s.steps)} PWMs)"
    expect(late_status & p.STATUS_LATE, f"late bit not set: {measured}")
    expect(not cleared & p.STATUS_LATE, f"late bit not cleared by an on-time PWM: {measured}")
    expect(counted == expected, f"late_commands counted wrong: {measured}")
    return measured


def check_watchdog(dev: Device) -> str:
    """With the host silent after a PWM, the motors stop after watchdog_periods (±1, counted in
    the MCU's ticks from the SAMPLE that first reflects the PWM): status bit0, watchdog_trips
    +1 exactly, cleared by the next PWM."""
    dev.settle()
    period, w = 20, 5
    before = dev.stats()
    s = Stream(dev, period, w)
    d = max(1, dev.pwm_max // 4)
    for _ in range(8):
        s.step(d, d)
    arming = s.step(d, d)
    # The SAMPLE that first reflects the arming PWM: the PWM arrived in the period before it.
    got = s.wait(3 * w + 3, until=lambda x: x.applied_seq == arming.sample_seq)
    k_a = got[-1].tick
    expect(got[-1].applied_seq == arming.sample_seq, "the last PWM never took effect")
    got = s.wait(3 * w + 3, until=lambda x: bool(x.status & p.STATUS_WATCHDOG))
    if not got[-1].status & p.STATUS_WATCHDOG:
        s.close()
        raise CheckFailed(f"no watchdog stop within {3 * w + 3} periods of silence (watchdog_periods {w})")
    k_f = got[-1].tick
    periods = (k_f - k_a) % 65536
    trip_counts = got[-1]
    later = s.wait(w + 2)  # more silence: a disarmed watchdog does not trip again
    still = all(x.status & p.STATUS_WATCHDOG for x in later)
    moved_after = count_delta(trip_counts.count_r, later[-1].count_r)
    cleared = s.observe(0, 0)
    s.close()
    trips = stats_delta(before, dev.stats())["watchdog_trips"]
    measured = (
        f"tripped {periods} periods after the PWM took effect (watchdog_periods {w}), watchdog_trips +{trips}, "
        f"status {cleared:#04x} after the next PWM, right wheel {moved_after:+d} counts in the {w + 2} periods after the trip"
    )
    expect(abs(periods - w) <= 1, measured)
    # The trip must stop the motors: the wheels coast down, as after STOP (check_stop).
    drive = abs(count_delta(got[0].count_r, trip_counts.count_r)) * (w + 2) / max(1, len(got))
    expect(abs(moved_after) * 4 < drive, f"the motors kept running after the trip: {measured}")
    expect(still, f"watchdog bit cleared without a PWM: {measured}")
    expect(trips == 1, f"trip not counted once: {measured}")
    expect(not cleared & p.STATUS_WATCHDOG, f"watchdog bit not cleared by a PWM: {measured}")
    return measured


def check_stop(dev: Device) -> str:
    """STOP stops the motors and disarms the watchdog: no trip in 2·watchdog_periods of
    silence, and the wheels slow to under a quarter of their speed."""
    dev.settle()
    period, w = 20, 4
    before = dev.stats()
    s = Stream(dev, period, w)
    d = max(1, dev.pwm_max // 3)
    for _ in range(15):
        s.step(d, d)
    a = s.current[1]
    s.step(d, d)
    b = s.current[1]
    drive = abs(count_delta(a.count_r, b.count_r)) + abs(count_delta(a.count_l, b.count_l))
    dev.link.stop()  # the answer to the current SAMPLE
    got = s.wait(2 * w + 8)
    tail = got[-2:]
    coast = abs(count_delta(tail[0].count_r, tail[1].count_r)) + abs(
        count_delta(tail[0].count_l, tail[1].count_l)
    )
    tripped = any(x.status & p.STATUS_WATCHDOG for x in got)
    s.close()
    trips = stats_delta(before, dev.stats())["watchdog_trips"]
    measured = f"counts per period {drive} driving, {coast} after {2 * w + 8} periods stopped; watchdog_trips +{trips}"
    expect(not tripped and trips == 0, f"the watchdog tripped after STOP: {measured}")
    expect(drive > 0 and coast * 4 < drive, f"the wheels did not slow down: {measured}")
    return measured


def check_rx_error_status(dev: Device) -> str:
    """Each class of bad frame while streaming (a bad CRC, an unknown type, a wrong length) sets
    status bit3 in the next SAMPLE sent, and the SAMPLE after that has it clear again."""
    dev.settle()
    bad_frames = (
        ("bad CRC", raw_frame(0x04, 1, b"", crc_xor=0x0001)),  # a STOP with a spoilt CRC
        ("unknown type", raw_frame(0x7E, 2, b"")),
        ("wrong length", raw_frame(0x03, 3, b"\x00\x00\x00\x00")),  # a PWM body of 4 bytes
    )
    s = Stream(dev, 16, 6)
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


def check_not_streaming(dev: Device) -> str:
    """With streaming off: a PWM is applied (the next SAMPLE's applied_seq names it), it is never
    late, and it arms the watchdog, which trips as it does while streaming."""
    dev.settle()
    period, w = 16, 6
    before = dev.stats()
    dev.link.pwm(123, 0, 0)  # zero duty: the motors stay still, the watchdog is armed all the same
    dev.listen(3 * w * period / 1000.0 + GRACE_S)
    delta = stats_delta(before, dev.stats())
    dev.link.pwm(77, 0, 0)
    s = Stream(dev, period, w)
    first = s.current[1]
    s.close()
    measured = (
        f"after a PWM and {3 * w} silent periods: watchdog_trips +{delta['watchdog_trips']}, "
        f"late_commands +{delta['late_commands']}; a later PWM's seq 77 reported as applied_seq "
        f"{first.applied_seq} by the first SAMPLE"
    )
    expect(delta["late_commands"] == 0, f"a PWM counted late while not streaming: {measured}")
    expect(delta["watchdog_trips"] == 1, f"the watchdog did not trip once while not streaming: {measured}")
    expect(first.applied_seq == 77, f"a PWM sent while not streaming was not applied: {measured}")
    return measured


def check_boot_id_on_reset(dev: Device) -> str:
    """After a reset: a new boot_id, default settings, counters at 0."""
    if dev.reset is None:
        raise Skipped("no reset hook (give --reset-cmd CMD or --reset-pid PID)")
    dev.settle()
    dev.request(p.Config(20, 4, 0), (p.Info,))
    before = dev.hello()
    dev.reset()
    end, info = time.monotonic() + 10.0, None
    time.sleep(0.2)
    while info is None:
        try:
            info = dev.hello()
        except CheckFailed:
            if time.monotonic() > end:
                raise CheckFailed("no INFO within 10 s of the reset") from None
    stats = dev.stats()
    errors = {k: getattr(stats, k) for k in COUNTERS[1:] + ("watchdog_trips", "late_commands")}
    dev.info = info
    dev.settle()
    measured = (
        f"boot_id {before.boot_id} -> {info.boot_id}, settings {info.period_ms}/{info.watchdog_periods}/{info.flags}, "
        f"rx_frames {stats.rx_frames}, other counters {sum(errors.values())}"
    )
    expect(info.boot_id != before.boot_id, f"boot_id unchanged: {measured}")
    expect(
        (info.period_ms, info.watchdog_periods, info.flags) == (16, 6, 0), f"settings not reset: {measured}"
    )
    expect(not any(errors.values()) and stats.rx_frames <= 4, f"counters not reset: {measured}")
    return measured


CHECKS: list[Callable[[Device], str]] = [
    check_hello,
    check_config_echo,
    check_config_bad_values,
    check_err_bad_crc,
    check_err_bad_cobs,
    check_err_oversize,
    check_err_too_short,
    check_err_wrong_length,
    check_err_unknown_type,
    check_resync,
    check_tick_and_seq,
    check_sample_period,
    check_pwm_direction,
    check_clamp,
    check_late,
    check_watchdog,
    check_stop,
    check_rx_error_status,
    check_not_streaming,
    check_boot_id_on_reset,
]
NAMES = [c.__name__.removeprefix("check_") for c in CHECKS]


def reset_hook(cmd: str | None, pid: int | None) -> Callable[[], None] | None:
    if pid is not None:
        return lambda: os.kill(pid, signal.SIGUSR1)
    if cmd:

        def run() -> None:
            res = subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=30)
            if res.returncode != 0:
                raise CheckFailed(
                    f"reset command {shlex.quote(cmd)} exited {res.returncode}: {res.stderr.strip()}"
                )

        return run
    return None


def run_checks(dev: Device, names: list[str], out=sys.stdout) -> tuple[int, int, int]:
    """Run the named checks (hello always first); returns (passed, failed, skipped)."""
    passed = failed = skipped = 0
    width = max(map(len, NAMES))
    for check, name in zip(CHECKS, NAMES, strict=True):
        if name not in names and name != "hello":
            continue
        try:
            measured = check(dev)
            passed += 1
            print(f"PASS {name:<{width}}  {measured}", file=out, flush=True)
        except Skipped as exc:
            skipped += 1
            print(f"SKIP {name:<{width}}  {exc}", file=out, flush=True)
        except LinkPortError as exc:
            failed += 1
            print(f"FAIL {name:<{width}}  {exc}", file=out, flush=True)
            print("conformance: the port failed; the other checks were not run", file=out)
            return passed, failed, skipped
        except (CheckFailed, LinkError, OSError) as exc:
            failed += 1
            print(f"FAIL {name:<{width}}  {exc}", file=out, flush=True)
            if name == "hello":
                print(
                    "conformance: the device does not speak protocol v1; the other checks were not run",
                    file=out,
                )
                return passed, failed, skipped
            with contextlib.suppress(CheckFailed, LinkError, OSError):
                dev.settle()
    return passed, failed, skipped


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m protocol.conformance", description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", required=True, help="serial port or pyserial URL")
    ap.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    ap.add_argument("--reset-cmd", help="shell command that resets the device (for the boot_id check)")
    ap.add_argument("--reset-pid", type=int, help="reset by sending SIGUSR1 to this process (the emulator)")
    ap.add_argument("--only", help=f"comma-separated checks to run (hello always runs): {', '.join(NAMES)}")
    args = ap.parse_args(argv)
    names = NAMES if not args.only else [n.strip() for n in args.only.split(",")]
    unknown = [n for n in names if n not in NAMES]
    if unknown:
        print(
            f"conformance: error: unknown check {', '.join(unknown)}; known: {', '.join(NAMES)}",
            file=sys.stderr,
        )
        return 2
    try:
        link = RobotLink(args.port, args.baud)
    except LinkError as exc:
        print(f"conformance: error: {exc}", file=sys.stderr)
        return 2
    with link:
        dev = Device(link, reset_hook(args.reset_cmd, args.reset_pid))
        passed, failed, skipped = run_checks(dev, names)
        try:
            if dev.info is not None:  # it speaks the protocol
                dev.settle()
        except (CheckFailed, LinkError, OSError) as exc:
            print(f"conformance: could not restore the defaults: {exc}", file=sys.stderr)
    print(f"conformance: {passed} passed, {failed} failed, {skipped} skipped")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
