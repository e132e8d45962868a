"""The emulated chip's data EEPROM as a file, held locked while an emulator runs.

A missing file is an erased chip. The lock makes a second emulator that would share the same
EEPROM (and so the same link, by default) refuse to start instead of racing the first one.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from .mcu import EEPROM_SIZE


class EepromError(Exception):
    """The EEPROM file cannot be used; the message names it and says why."""


class EepromFile:
    def __init__(self, path: Path) -> None:
        self.path = path
        if not path.parent.is_dir():
            raise EepromError(f"--eeprom {path}: folder {path.parent} does not exist")
        if path.is_dir():
            raise EepromError(f"--eeprom {path}: is a folder, not a file")
        try:
            self._fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise EepromError(f"--eeprom {path}: cannot open it ({exc.strerror})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise EepromError(
                f"--eeprom {path}: another emulator is using it (running on the same link?)"
            ) from None
        data = os.pread(self._fd, EEPROM_SIZE + 1, 0)
        if data and len(data) != EEPROM_SIZE:
            os.close(self._fd)
            raise EepromError(
                f"--eeprom {path}: an EEPROM image is {EEPROM_SIZE} bytes, this one has {len(data)}"
            )
        self.initial: bytes | None = data or None  # None: erased

    def write(self, data: bytes) -> None:
        os.pwrite(self._fd, data, 0)
        os.ftruncate(self._fd, len(data))

    def close(self) -> None:
        os.close(self._fd)  # releases the lock
