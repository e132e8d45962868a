"""One process per serial port: an advisory lock taken before the port is opened.

Two hosts on one robot would both send PWMs to the same motors. pyserial's ``exclusive=True``
(a flock on the open port) also refuses a second user, but only once the port is open, and
opening a real board's port can already toggle its DTR line. So the host first takes a flock
on a lock file named after the port's real path (a symlinked link such as the emulator's and
the /dev/pts/N it points to share one). A lock dies with its process, so a crash leaves no
stale lock behind; root is bound by it as anyone is. The holder's PID comes from
/proc/locks, where the system has one.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import BinaryIO

LOCK_DIRS = (Path("/run/lock"), Path("/tmp"))  # the first this user may write in holds them
PROC_LOCKS = Path("/proc/locks")
COMMAND_SHOWN_CHARS = 80


class PortBusy(Exception):
    """Another process holds the port; the message names it where it can be known."""


def lock_path(port: str) -> Path:
    """The lock file of port: one per real path, whatever symlink the port was named by."""
    real = os.path.realpath(port)
    folder = next((d for d in LOCK_DIRS if os.access(d, os.W_OK)), LOCK_DIRS[-1])
    return folder / f"neuro-robot-port{real.replace('/', '_')}.lock"


def _open_lock_file(path: Path) -> BinaryIO:
    try:  # an existing file first: a sticky folder may refuse O_CREAT on another user's file
        return path.open("rb")
    except FileNotFoundError:
        return os.fdopen(os.open(path, os.O_RDONLY | os.O_CREAT, 0o644), "rb")


def lock_port(port: str) -> BinaryIO:
    """Take the port's lock; returns the lock file, which holds it until it is closed (or
    collected: a link dropped unclosed does not keep its port). Raises PortBusy when another
    process holds it, OSError when the lock file cannot be opened."""
    file = _open_lock_file(lock_path(port))
    try:
        fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = holder_of(os.fstat(file.fileno()))
        file.close()
        raise busy(port, holder) from None
    return file


def busy(port: str, holder: str) -> PortBusy:
    return PortBusy(f"{port} is in use by {holder}: one host per robot")


def holder_of(st: os.stat_result) -> str:
    """'PID 123 (its command line)' of whoever holds a flock on this file, or 'another process'."""
    pid = _flock_holder_pid(st)
    if pid is None:
        return "another process"
    return f"PID {pid}{_command_of(pid)}"


def _flock_holder_pid(st: os.stat_result) -> int | None:
    """The PID /proc/locks gives for a flock on this file (None: no such line, or a PID
    outside this namespace, shown as 0 or -1)."""
    wanted = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        lines = PROC_LOCKS.read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        fields = line.split()  # "1: FLOCK  ADVISORY  WRITE 6137 fe:00:2147684 0 EOF"
        if len(fields) >= 6 and fields[1] == "FLOCK" and fields[5] == wanted and fields[4].isdigit():
            pid = int(fields[4])
            return pid if pid > 0 else None
    return None


def _command_of(pid: int) -> str:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return ""
    command = " ".join(a.decode(errors="replace") for a in argv if a)
    if len(command) > COMMAND_SHOWN_CHARS:
        command = command[: COMMAND_SHOWN_CHARS - 3] + "..."
    return f" ({command})" if command else ""
