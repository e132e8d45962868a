"""The device under test: opening it, requests that keep it moving, probes and counter deltas."""

from __future__ import annotations

import os
import shlex
import signal
import struct
import subprocess
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

from cobs import cobs

import protocol as p
from protocol.link import LinkTimeout, RobotLink

ANSWER_S = 2.5  # a lockstep emulator holds frames up to 1 s while it waits for an answer
GRACE_S = 0.05  # listening for stray answers after the one expected
BOOT_SETTINGS = (p.DEFAULT_PERIOD_MS, p.DEFAULT_WATCHDOG_PERIODS, p.DEFAULT_FLAGS)

FrameHook = Callable[[int, p.Message], None]


class CheckFailed(Exception):
    """A check found the device at odds with the SPEC; the message says how."""


class Skipped(Exception):
    """A check cannot run on this device (e.g. no way to reset it)."""


def expect(condition: bool, message: str) -> None:
    if not condition:
        raise CheckFailed(message)


def settings_of(info: p.Info) -> tuple[int, int, int]:
    """The settings an INFO reports in force: (period_ms, watchdog_periods, flags)."""
    return info.period_ms, info.watchdog_periods, info.flags


def raw_frame(type_code: int, seq: int, body: bytes, crc_xor: int = 0) -> bytes:
    """Wire bytes of a frame with any type and body; crc_xor spoils the CRC."""
    head = bytes((type_code, seq)) + body
    return cobs.encode(head + struct.pack("<H", p.crc16(head) ^ crc_xor)) + b"\x00"


def stats_delta(before: p.Stats, after: p.Stats) -> dict[str, int]:
    """How far each STATS counter moved (they wrap at 65536)."""
    a, b = asdict(before), asdict(after)
    return {name: (b[name] - a[name]) % 65536 for name in a}


def describe(delta: dict[str, int]) -> str:
    moved = [f"{k} +{v}" for k, v in delta.items() if v]
    return ", ".join(moved) or "no counter moved"


def reset_hook(cmd: str | None, pid: int | None) -> Callable[[], None] | None:
    """How to reset the device: SIGUSR1 to pid (the emulator), else the shell command, else none."""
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


@dataclass
class Device:
    """The link to the device under test and what the suite learnt about it."""

    link: RobotLink
    reset: Callable[[], None] | None = None
    info: p.Info | None = None

    @classmethod
    def open(cls, port: str, baudrate: int, reset: Callable[[], None] | None = None) -> Device:
        """The device on port; LinkError when the port cannot be opened."""
        return cls(RobotLink(port, baudrate), reset)

    def __enter__(self) -> Device:
        return self

    def __exit__(self, *exc: object) -> None:
        self.link.close()

    @property
    def pwm_max(self) -> int:
        return self.info.pwm_max if self.info else 1023

    # --- requests that keep a streaming (or lockstep) device moving --------------------------

    def request(
        self, msg: p.Message, answers: tuple[type, ...], on_frame: FrameHook | None = None
    ) -> tuple[p.Message, list[p.Message]]:
        """Send msg; return its answer (the first frame of one of the answer kinds) and every
        other non-SAMPLE frame received before it. SAMPLEs meanwhile are answered with STOP,
        so a lockstep emulator is not kept waiting. on_frame sees every frame received, the
        answer included."""
        link = self.link
        link.drop_queued(answers)  # an answer still queued from before does not answer msg
        link.send(msg)
        end, others = time.monotonic() + ANSWER_S, []
        while True:
            try:
                seq, got = link.receive(object, max(0.0, end - time.monotonic()))
            except LinkTimeout:
                names = " or ".join(k.__name__.upper() for k in answers)
                raise CheckFailed(
                    f"no {names} within {ANSWER_S:g} s after {type(msg).__name__.upper()}"
                ) from None
            if on_frame is not None:
                on_frame(seq, got)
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

    def restore_defaults(self, on_frame: FrameHook | None = None) -> p.Info:
        """STOP, then CONFIG the boot settings (streaming off); returns the INFO answering it."""
        self.link.stop()
        info, _ = self.request(p.Config(*BOOT_SETTINGS), (p.Info,), on_frame)
        return info

    def settle(self) -> None:
        """Motors off, streaming off, default settings, nothing queued."""
        info = self.restore_defaults()
        expect(settings_of(info) == BOOT_SETTINGS, f"CONFIG not applied: {info}")
        self.listen(GRACE_S)
