"""Test helpers: start `python -m sim_mcu` as a process and talk to it over its pty."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import serial

import protocol as p

REPO = Path(__file__).resolve().parent.parent


class Sim:
    """One emulator process; stopped with SIGINT on close()."""

    def __init__(self, tmp: Path, *args: str, eeprom: Path | None = None) -> None:
        self.link = tmp / "robot"
        eeprom = eeprom or tmp / "eeprom.bin"
        cmd = [sys.executable, "-m", "sim_mcu", "--link", str(self.link), "--eeprom", str(eeprom), *args]
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ready = self.proc.stdout.readline().strip()
        if not self.ready.startswith("READY"):
            self.proc.kill()
            raise RuntimeError(f"emulator did not start: {self.ready!r} {self.proc.stderr.read()}")

    def close(self) -> tuple[int, str]:
        """Stop the emulator (once); returns (exit code, remaining stdout)."""
        if self.proc.returncode is None:
            self.proc.send_signal(signal.SIGINT)
            self._out, _ = self.proc.communicate(timeout=20)
        return self.proc.returncode, self._out


class Host:
    """A minimal protocol host over pyserial, as the real host opens a port."""

    def __init__(self, port: str | os.PathLike) -> None:
        self.port = serial.serial_for_url(str(port), baudrate=115200, timeout=0.01)
        self.decoder = p.Decoder("host")
        self.seq = 0
        self.received = bytearray()
        self._pending: list[tuple[int, p.Message]] = []
        self.port.write(b"\x00")

    def send(self, msg: p.Message) -> None:
        self.port.write(p.encode(msg, self.seq))
        self.seq = (self.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        self.port.write(data)

    def _read(self) -> None:
        data = self.port.read(max(1, self.port.in_waiting))
        self.received += data
        self._pending += self.decoder.feed(data)

    def frames(self, timeout_s: float = 0.2) -> list[tuple[int, p.Message]]:
        """Frames arriving within timeout_s (and any already read)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self._read()
        out, self._pending = self._pending, []
        return out

    def wait_for(self, kind: type, timeout_s: float = 5.0) -> tuple[int, p.Message]:
        """The next frame of this kind; frames of other kinds before it are skipped."""
        end = time.monotonic() + timeout_s
        while True:
            while self._pending:
                frame = self._pending.pop(0)
                if isinstance(frame[1], kind):
                    return frame
            if time.monotonic() > end:
                raise AssertionError(f"no {kind.__name__} within {timeout_s} s")
            self._read()

    def request(self, msg: p.Message, kind: type) -> p.Message:
        self.send(msg)
        return self.wait_for(kind)[1]

    def close(self) -> None:
        self.port.close()
