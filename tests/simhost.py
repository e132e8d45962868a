"""Test helpers: start `python -m sim_mcu` as a process and talk to it over its pty."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import protocol as p
from protocol.link import RobotLink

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


class Host(RobotLink):
    """The host's own link, keeping every byte it reads; wait_for and frames as the tests say it."""

    def __init__(self, port: str | os.PathLike) -> None:
        super().__init__(str(port), record=True)

    def wait_for(self, kind: type, timeout_s: float = 5.0) -> tuple[int, p.Message]:
        """The next frame of this kind (others stay queued)."""
        return self.receive(kind, timeout_s)

    def frames(self, timeout_s: float = 0.2) -> list[tuple[int, p.Message]]:
        """Frames arriving within timeout_s (and any already read)."""
        return self.drain(timeout_s)
