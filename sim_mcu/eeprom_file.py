"""The emulated chip's data EEPROM as a file, held locked while an emulator runs.

A missing file is an erased chip. Every write goes to PATH.tmp, is synced, and then renamed over
PATH, so an emulator killed at any moment (or a machine that loses power) leaves either the old
image or the new one, never a torn one: the boot counter in it survives, and the next boot gets a
new boot_id. The lock is on PATH.lock, which the renames leave alone; it makes a second emulator
that would share the same EEPROM (and so the same link, by default) refuse to start instead of
racing the first one.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from sim_mcu.mcu import EEPROM_SIZE


class EepromError(Exception):
    """The EEPROM file cannot be used; the message names it and says why."""


class EepromFile:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._tmp = path.with_name(path.name + ".tmp")
        if not path.parent.is_dir():
            raise EepromError(f"--eeprom {path}: folder {path.parent} does not exist")
        if path.is_dir():
            raise EepromError(f"--eeprom {path}: is a folder, not a file")
        lock = path.with_name(path.name + ".lock")
        try:
            self._lock_fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise EepromError(f"--eeprom {path}: cannot open its lock {lock.name} ({exc.strerror})") from None
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._lock_fd)
            raise EepromError(
                f"--eeprom {path}: another emulator is using it (running on the same link?)"
            ) from None
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            data = b""
        except OSError as exc:
            os.close(self._lock_fd)
            raise EepromError(f"--eeprom {path}: cannot read it ({exc.strerror})") from None
        if data and len(data) != EEPROM_SIZE:
            os.close(self._lock_fd)
            raise EepromError(
                f"--eeprom {path}: an EEPROM image is {EEPROM_SIZE} bytes, this one has {len(data)}"
            )
        self.initial: bytes | None = data or None  # None: erased

    def write(self, data: bytes) -> None:
        """Replace the image: PATH holds the old one until the new one is complete on disk."""
        fd = os.open(self._tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(self._tmp, self.path)
        folder = os.open(self.path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)  # the rename itself survives a power loss
        finally:
            os.close(folder)

    def close(self) -> None:
        os.close(self._lock_fd)  # releases the lock
