"""The MCU's serial port as a pseudo-terminal, reached through a symlink (e.g. /tmp/robot).

The host opens the symlink with pyserial like any serial device. The emulator holds only the
master side, so it can tell whether anyone has the port open (the master then reports no
hang-up). Bytes the MCU sends while nobody has the port open are dropped and counted, as on a
serial line with nothing plugged in; they are never queued for a later listener.
"""

from __future__ import annotations

import errno
import os
import select
import time
import tty
from pathlib import Path


class LinkError(Exception):
    """The link cannot be created where asked."""


class PtyLink:
    def __init__(self, link: Path) -> None:
        link = Path(link)
        if not link.parent.is_dir():
            raise LinkError(f"cannot create link {link}: folder {link.parent} does not exist")
        if link.exists() and not link.is_symlink():
            raise LinkError(f"cannot create link {link}: a file that is not a symlink is there")
        self.link = link
        master, slave = os.openpty()
        tty.setraw(slave)  # kept by the pty after we close our end
        self.pty_name = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        self.fd = master
        self._poll = select.poll()
        self._poll.register(master, select.POLLIN)
        tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
        try:
            tmp.unlink(missing_ok=True)
            os.symlink(self.pty_name, tmp)
            os.replace(tmp, link)  # replaces a stale link atomically
        except OSError as exc:
            os.close(master)
            raise LinkError(f"cannot create link {link}: {exc.strerror}") from None
        self.bytes_in = 0
        self.bytes_out = 0
        self.bytes_dropped = 0

    def listening(self) -> bool:
        """True while some process has the port open."""
        return not any(ev & select.POLLHUP for _, ev in self._poll.poll(0))

    def readable(self, timeout_s: float) -> bool:
        """Wait up to timeout_s for host bytes; False on timeout or while nobody listens."""
        timeout_s = max(0.0, timeout_s)
        if not self.listening():  # the master reads as ready (EIO) while nobody listens
            time.sleep(timeout_s)
            return False
        return bool(select.select([self.fd], [], [], timeout_s)[0])

    def read(self) -> bytes:
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # nobody has the port open
                return b""
            raise
        self.bytes_in += len(data)
        return data

    def write(self, data: bytes) -> None:
        """Send bytes to the host; drops what nobody is there to read, or what a host that
        stopped reading has no room for."""
        if not data:
            return
        if not self.listening():
            self.bytes_dropped += len(data)
            return
        try:
            sent = os.write(self.fd, data)
        except (BlockingIOError, OSError):
            sent = 0
        self.bytes_out += sent
        self.bytes_dropped += len(data) - sent

    def close(self) -> None:
        """Remove the link if it still points at this pty, and close the pty."""
        try:
            if self.link.is_symlink() and os.readlink(self.link) == self.pty_name:
                self.link.unlink()
        except OSError:
            pass
        os.close(self.fd)
