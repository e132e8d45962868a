"""python -m sim_mcu.faults --upstream LINK --link NEWLINK: a serial proxy that injects faults.

Opens the device at LINK (the emulator's pty, or any port or pyserial URL) and offers a new
pty at NEWLINK; every byte between them may be dropped, corrupted (XOR with a random non-zero
mask), duplicated or delayed, independently in each direction:

    python -m sim_mcu.faults --upstream /tmp/robot --link /tmp/robot-faulty \\
        --drop 0.01 --corrupt 0.01 --duplicate 0.01 --delay-ms 2 --jitter-ms 3 --seed 7

A rate is one number for both directions, or two separated by a comma, towards the MCU first
(`--drop 0.02,0`: drop 2 % of the host's bytes, none of the MCU's). Drops, corruptions and
duplicates are a function of the seed and each byte's position in its direction's stream only,
so the same bytes in get the same faults, however they were chunked or timed; the jitter of the
delays is drawn per chunk, so it depends on timing. Delays keep the byte order. Prints
`READY NEWLINK -> /dev/pts/N` once listening; SIGINT or SIGTERM prints a summary of the faults
per direction and exits 0. Bad arguments get a one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import random
import select
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import serial

from sim_mcu.pty_link import LinkError, PtyLink

TO_MCU, TO_HOST = "to-mcu", "to-host"


@dataclass
class FaultRates:
    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "duplicate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} rate must be 0..1, got {value}")
        if self.drop + self.corrupt + self.duplicate > 1.0:
            raise ValueError("drop + corrupt + duplicate must not exceed 1")
        if self.delay_ms < 0 or self.jitter_ms < 0:
            raise ValueError(f"delays must be >= 0 ms, got {self.delay_ms} and {self.jitter_ms}")


class FaultModel:
    """Per-byte faults for one direction: at most one of drop, corrupt, duplicate per byte."""

    def __init__(self, rates: FaultRates, seed: int, direction: str) -> None:
        self.rates = rates
        self._rng = random.Random(f"{seed}/{direction}/bytes")
        self.bytes_in = self.dropped = self.corrupted = self.duplicated = 0

    def apply(self, data: bytes) -> bytes:
        r = self.rates
        out = bytearray()
        for byte in data:
            self.bytes_in += 1
            x = self._rng.random()
            mask = self._rng.randrange(1, 256)  # drawn for every byte: the stream stays aligned
            if x < r.drop:
                self.dropped += 1
                continue
            if x < r.drop + r.corrupt:
                self.corrupted += 1
                out.append(byte ^ mask)
                continue
            out.append(byte)
            if x < r.drop + r.corrupt + r.duplicate:
                self.duplicated += 1
                out.append(byte)
        return bytes(out)

    def summary(self, direction: str) -> str:
        return (
            f"{direction}: {self.bytes_in} B, dropped {self.dropped}, corrupted {self.corrupted}, "
            f"duplicated {self.duplicated}"
        )


class DelayLine:
    """Holds chunks for delay_ms plus a random 0..jitter_ms each, releasing them in order."""

    def __init__(self, delay_ms: float, jitter_ms: float, seed: int, direction: str) -> None:
        self.delay_s = delay_ms / 1000.0
        self.jitter_s = jitter_ms / 1000.0
        self._rng = random.Random(f"{seed}/{direction}/delay")
        self._queue: deque[tuple[float, bytes]] = deque()
        self._last = 0.0

    def push(self, data: bytes, now: float) -> None:
        if data:
            due = max(self._last, now + self.delay_s + self._rng.uniform(0.0, self.jitter_s))
            self._last = due
            self._queue.append((due, data))

    def pop_due(self, now: float) -> bytes:
        out = bytearray()
        while self._queue and self._queue[0][0] <= now:
            out += self._queue.popleft()[1]
        return bytes(out)

    def next_due(self) -> float | None:
        return self._queue[0][0] if self._queue else None


def parse_rates(text: str, name: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise ValueError(f"--{name} must be a number or two separated by a comma, got {text!r}") from None
    if len(values) not in (1, 2):
        raise ValueError(f"--{name} must be a number or two separated by a comma, got {text!r}")
    return (values[0], values[-1])


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise ValueError(message)


def main(argv: list[str] | None = None) -> int:
    ap = _Parser(prog="python -m sim_mcu.faults", description=__doc__.split("\n\n")[0])
    ap.add_argument("--upstream", required=True, help="the device: a port, a pty link or a pyserial URL")
    ap.add_argument("--link", type=Path, required=True, help="symlink to create for the host's pty")
    ap.add_argument("--baud", type=int, default=115200, help="upstream line rate (for a real port)")
    for name, what in (("drop", "drop"), ("corrupt", "corrupt"), ("duplicate", "duplicate")):
        ap.add_argument(f"--{name}", default="0", help=f"probability to {what} a byte [TO_MCU,TO_HOST]")
    ap.add_argument("--delay-ms", default="0", help="delay of every byte, ms [TO_MCU,TO_HOST]")
    ap.add_argument(
        "--jitter-ms", default="0", help="extra random delay 0..J ms, order kept [TO_MCU,TO_HOST]"
    )
    ap.add_argument("--seed", type=int, default=1)
    try:
        args = ap.parse_args(argv)
        values = {
            k: parse_rates(getattr(args, k), k.replace("_", "-"))
            for k in ("drop", "corrupt", "duplicate", "delay_ms", "jitter_ms")
        }
        rates = {
            d: FaultRates(**{k: v[i] for k, v in values.items()}) for i, d in enumerate((TO_MCU, TO_HOST))
        }
        if not args.link.parent.is_dir():
            raise ValueError(f"--link {args.link}: folder {args.link.parent} does not exist")
        try:
            up = serial.serial_for_url(args.upstream, baudrate=args.baud, timeout=0, write_timeout=1.0)
        except (serial.SerialException, ValueError) as exc:
            raise ValueError(f"cannot open upstream {args.upstream}: {exc}") from None
        host = PtyLink(args.link)
    except (ValueError, LinkError) as exc:
        print(f"faults: error: {exc}", file=sys.stderr)
        return 2

    faults = {d: FaultModel(rates[d], args.seed, d) for d in (TO_MCU, TO_HOST)}
    lines = {d: DelayLine(rates[d].delay_ms, rates[d].jitter_ms, args.seed, d) for d in (TO_MCU, TO_HOST)}
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    print(f"READY {args.link} -> {host.pty_name} (upstream {args.upstream})", flush=True)
    try:
        up_fd = up.fileno()
    except (AttributeError, NotImplementedError, serial.SerialException):
        up_fd = None  # a URL without a file descriptor: poll
    code = 0
    try:
        while not stop:
            now = time.monotonic()
            dues = [t for t in (lines[TO_MCU].next_due(), lines[TO_HOST].next_due()) if t is not None]
            wait = min([0.005, *[max(0.0, t - now) for t in dues]])
            fds = [up_fd] if up_fd is not None else []
            if host.listening():
                fds.append(host.fd)
            select.select(fds, [], [], wait)  # retried on EINTR (PEP 475)
            now = time.monotonic()
            lines[TO_MCU].push(faults[TO_MCU].apply(host.read()), now)
            try:
                data = up.read(up.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                print(f"faults: upstream {args.upstream} failed: {exc}", file=sys.stderr)
                code = 1
                break
            lines[TO_HOST].push(faults[TO_HOST].apply(data), now)
            out = lines[TO_MCU].pop_due(now)
            if out:
                up.write(out)
            host.write(lines[TO_HOST].pop_due(now))
    finally:
        host.close()
        up.close()
    print(
        f"faults: {faults[TO_MCU].summary(TO_MCU)}; {faults[TO_HOST].summary(TO_HOST)}; "
        f"{host.bytes_dropped} B to the host dropped with no listener",
        flush=True,
    )
    return code


if __name__ == "__main__":
    sys.exit(main())
