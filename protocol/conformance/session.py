"""A streaming session with the device: every SAMPLE received in order, PWMs judged by the MCU's clock.

Timing is read from the MCU's own clock wherever the protocol allows: a SAMPLE's ``tick``
numbers its period, and ``applied_seq`` tells which PWM the MCU had received when it sent the
SAMPLE. So the checks built on a session are exact on a slow or busy host and on a lockstep
emulator.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import protocol as p
from protocol.conformance.harness import GRACE_S, CheckFailed, Device, expect
from protocol.link import LinkTimeout, tick_delta

SAMPLE_S = 2.5  # a lockstep emulator holds a SAMPLE up to 1 s while it waits for an answer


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
    period_ms: int = p.DEFAULT_PERIOD_MS
    watchdog_periods: int = p.DEFAULT_WATCHDOG_PERIODS
    samples: list[tuple[int, p.Sample, float]] = field(default_factory=list)  # (seq, sample, t)
    frames: list[tuple[int, p.Message]] = field(default_factory=list)  # every frame, as numbered
    steps: list[Step] = field(default_factory=list)
    current: tuple[int, p.Sample] | None = None

    def __post_init__(self) -> None:
        info, _ = self.dev.request(p.Config(self.period_ms, self.watchdog_periods, p.FLAG_STREAM), (p.Info,))
        expect(info.flags & p.FLAG_STREAM, f"streaming not switched on: {info}")
        self.current = self.next_sample()

    def _record(self, seq: int, msg: p.Message) -> None:
        self.frames.append((seq, msg))
        if isinstance(msg, p.Sample):
            self.samples.append((seq, msg, time.monotonic()))

    def next_sample(self, timeout_s: float = SAMPLE_S) -> tuple[int, p.Sample]:
        end = time.monotonic() + timeout_s
        while True:
            try:
                seq, msg = self.dev.link.receive(object, max(0.0, end - time.monotonic()))
            except LinkTimeout:
                raise CheckFailed(f"no SAMPLE within {timeout_s:g} s while streaming") from None
            self._record(seq, msg)
            if isinstance(msg, p.Sample):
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
        """Status the MCU reports right after this PWM, on time; tried again while a slow host
        missed the period. Each try answers the newest SAMPLE received (a stream left
        unanswered runs on: a lockstep emulator on the wall clock), and a try that came late
        reads on until the MCU shows the PWM, so that the next one answers the MCU's newest
        SAMPLE: however far behind the suite was, it catches up in periods, not seconds."""
        for _ in range(tries):
            self._catch_up()
            step = self.step(duty_r, duty_l, sample_seq)
            if step.status is not None:
                return step.status
            self._read_until_applied(step.sample_seq)
        raise CheckFailed(f"no SAMPLE reflected the PWM in {tries} tries (applied_seq never matched)")

    def _catch_up(self) -> None:
        """Read every frame already waiting; the newest SAMPLE becomes the current one."""
        while (frame := self.dev.link.poll(object)) is not None:
            self._record(*frame)
            if isinstance(frame[1], p.Sample):
                self.current = frame

    def _read_until_applied(self, sample_seq: int) -> None:
        """SAMPLEs, for up to watchdog_periods, until one's applied_seq is sample_seq."""
        for _ in range(self.watchdog_periods):
            if self.current[1].applied_seq == sample_seq:
                return
            self.current = self.next_sample()

    def wait(self, ticks: int, until: Callable[[p.Sample], bool] | None = None) -> list[p.Sample]:
        """Stop answering; collect SAMPLEs for `ticks` periods (or until `until` holds). Counted
        in SAMPLEs, not seconds: an unanswered lockstep emulator waits 1 s, then follows the wall
        clock, which a loaded machine runs slow; each SAMPLE may take SAMPLE_S."""
        start = self.current[1].tick
        got = [self.current[1]]
        while tick_delta(start, got[-1].tick) < ticks:
            if until is not None and until(got[-1]):
                break
            self.current = self.next_sample()
            got.append(self.current[1])
        return got

    def close(self) -> None:
        """STOP, streaming off, default settings; every SAMPLE sent before the INFO is received
        (and answered with STOP), so ``samples`` ends with the last one the MCU sent."""
        self.dev.restore_defaults(on_frame=self._record)
        self.dev.listen(GRACE_S)

    def ticks(self) -> list[int]:
        return [s.tick for _, s, _ in self.samples]
