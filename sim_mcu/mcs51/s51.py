"""ucsim's s51 simulating the firmware's 8052: the process, a batch run, and the real-time bridge.

How s51 (Debian's ucsim 0.6.4) is driven, and why:
- The UART goes through two FIFOs, not s51's TCP port: that port listens on every address and
  treats the stream as telnet, which eats 0xFF and CR/LF/NUL bytes. s51 reads a FIFO between
  instructions only with `uart0_check_often` set (a select() per instruction, which halves its
  speed); else a byte at most every few hundred thousand instructions.
- The console is frozen while the program runs, so everything s51 must do while running is a
  breakpoint script: one every HEARTBEAT_TICKS of the time base prints the simulated clock
  (the pacing holds the process with SIGSTOP while it is ahead of the wall clock), and one on
  hal_eeprom_write() prints the address and byte it is given (sdcc passes the first argument in
  DPL, the second in the function's pdata cell), for the next power-up.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from model.config_file import REPO_ROOT
from sim_mcu.pty_link import PtyLink
from sim_mcu.with_host import die_with_parent

DEFAULT_IMAGE = REPO_ROOT / "build" / "mcs51" / "firmware.ihx"
CPU = "8052"
DEFAULT_XTAL_HZ = 36_864_000  # firmware.ihx; firmware-9mhz.ihx runs at 9.216 MHz
CLOCKS_PER_CYCLE = 12  # a classic 8052: a machine cycle is 12 oscillator periods
EEPROM_XDATA = range(0x0100, 0x0200)  # firmware/mcs51/hal.c EEPROM_XDATA; erased (0xFF) on a new chip
T0_VECTOR = 0x000B
HEARTBEAT_TICKS = 10  # 5 ms
PAUSE_MIN_S = 0.0005  # ahead by less than this: run on
SLIP_S = 0.5  # behind by more than this (s51 slower than real time): give the time up
_EEPROM_TAG = 0x7E000000  # EEPROM writes print as hex 0x7eAAAAVV, heartbeats as decimal ticks
_HEX = re.compile(rb"^0x7e([0-9a-f]{4})([0-9a-f]{2})$")
_TICKS = re.compile(rb"^-?\d+$")
_MAP_SYMBOL = re.compile(r"^\s*[A-Z]:\s+([0-9A-F]{8})\s+(_\w+)", re.M)


def t0_overflows_per_tick(xtal_hz: int) -> int:
    """Timer 0 interrupts per 500 us tick: firmware/mcs51/hal.c OVERFLOWS_PER_TICK."""
    cycles_per_tick = xtal_hz // CLOCKS_PER_CYCLE // 2000
    return -(-cycles_per_tick // 256)


def map_symbols(path: Path) -> dict[str, int]:
    """Global symbols and their addresses from an sdcc linker map."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise UcsimError(f"cannot read {path}: {exc.strerror}") from None
    return {m.group(2): int(m.group(1), 16) for m in _MAP_SYMBOL.finditer(text)}


class UcsimError(Exception):
    """s51 is missing, would not start or died; the message says which."""


class S51:
    """One s51 process with the image loaded and stopped, its UART on two FIFOs and its console
    on pipes. The EEPROM is erased, then holds `eeprom` (EEPROM address -> byte) if given."""

    def __init__(
        self,
        image: Path,
        xtal_hz: int = DEFAULT_XTAL_HZ,
        *,
        flow_control: bool = False,
        eeprom: dict[int, int] | None = None,
    ) -> None:
        exe = shutil.which("s51")
        if exe is None:
            raise UcsimError("s51 not found (Debian: apt-get install sdcc-ucsim)")
        if not Path(image).is_file():
            raise UcsimError(f"no image {image} (make firmware-8bit builds it)")
        self._dir = Path(tempfile.mkdtemp(prefix="ucsim-"))
        fifo_in, fifo_out = self._dir / "uart-in", self._dir / "uart-out"
        os.mkfifo(fifo_in)
        os.mkfifo(fifo_out)
        # Read-write opens never block on a FIFO, so s51 finds both ends open.
        self.uart_in = os.open(fifo_in, os.O_RDWR | os.O_NONBLOCK)
        self.uart_out = os.open(fifo_out, os.O_RDWR | os.O_NONBLOCK)
        cmd = [exe, "-t", CPU, "-X", str(xtal_hz), "-S", f"in={fifo_in},out={fifo_out}", str(image)]
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                preexec_fn=die_with_parent,
            )
        except OSError as exc:
            self._close_fds()
            raise UcsimError(f"cannot start s51: {exc}") from None
        self.console = self.proc.stdout.fileno()
        os.set_blocking(self.console, False)
        self._uart_pending = b""
        self._paused = False
        self.send("uart0_check_often=1")
        if flow_control:  # a byte leaves the FIFO only once the program has read SBUF
            self.send("uart0_flowctrl=1")
        self.send(f"fill xram {EEPROM_XDATA.start:#x} {EEPROM_XDATA.stop - 1:#x} 0xff")
        for addr, value in sorted((eeprom or {}).items()):
            self.send(f"set memory xram {EEPROM_XDATA.start + addr:#x} {value:#x}")

    def send(self, line: str) -> None:
        """One console command (the console reads none while the program runs)."""
        try:
            self.proc.stdin.write(line.encode() + b"\n")
            self.proc.stdin.flush()
        except OSError:
            raise UcsimError(f"s51 exited (code {self.proc.poll()})") from None

    def read_console(self) -> bytes:
        """Whatever the console printed since the last call; UcsimError once s51 is gone."""
        try:
            data = os.read(self.console, 1 << 16)
        except BlockingIOError:
            return b""
        if not data:
            raise UcsimError(f"s51 exited (code {self.proc.wait()})")
        return data

    def uart_write(self, data: bytes) -> None:
        """Bytes for the 8052's receiver (kept here while the FIFO is full)."""
        self._uart_pending += data
        if self._uart_pending:
            try:
                sent = os.write(self.uart_in, self._uart_pending)
            except BlockingIOError:
                sent = 0
            self._uart_pending = self._uart_pending[sent:]

    def uart_read(self) -> bytes:
        try:
            return os.read(self.uart_out, 1 << 16)
        except BlockingIOError:
            return b""

    def pause(self) -> None:
        if not self._paused:
            self.proc.send_signal(signal.SIGSTOP)
            self._paused = True

    def resume(self) -> None:
        if self._paused:
            self.proc.send_signal(signal.SIGCONT)
            self._paused = False

    def close(self) -> None:
        """Stop s51 (by its PID) and remove the FIFOs."""
        if self.proc.poll() is None:
            self.resume()
            self.proc.kill()
        self.proc.wait()
        self.proc.stdin.close()
        self.proc.stdout.close()
        self._close_fds()

    def _close_fds(self) -> None:
        os.close(self.uart_in)
        os.close(self.uart_out)
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> S51:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_batch(image: Path, data: bytes, until: bytes, timeout_s: float) -> bytes:
    """Run a program with flow control on its UART: feed it data, return what it sends up to and
    including the first `until` (UcsimError if that takes longer than timeout_s)."""
    with S51(image, flow_control=True) as sim:
        sim.send("run")
        sim.uart_write(data)
        out = bytearray()
        end = time.monotonic() + timeout_s
        while until not in out:
            left = end - time.monotonic()
            if left <= 0:
                raise UcsimError(
                    f"no {until!r} within {timeout_s:g} s; the last bytes were {bytes(out[-120:])!r}"
                )
            select.select([sim.uart_out, sim.console], [], [], min(left, 0.05))
            out += sim.uart_read()
            sim.uart_write(b"")
            sim.read_console()
        return bytes(out[: out.index(until) + len(until)])


@dataclass
class Summary:
    virtual_s: float
    wall_s: float
    bytes_to_mcu: int
    bytes_to_host: int
    bytes_dropped: int
    slips: int
    resets: int

    def line(self) -> str:
        factor = self.virtual_s / self.wall_s if self.wall_s > 0 else 0.0
        return (
            f"ucsim: simulated {self.virtual_s:.3f} s in {self.wall_s:.3f} s wall (real-time factor "
            f"{factor:.2f}), host->mcu {self.bytes_to_mcu} B, mcu->host {self.bytes_to_host} B "
            f"(dropped {self.bytes_dropped} B with no listener), behind by over {SLIP_S:g} s "
            f"{self.slips} times, power cycles {self.resets}"
        )


class Bridge:
    """The firmware under s51, its UART on a pty, held back to the wall clock."""

    def __init__(self, image: Path, xtal_hz: int, link: PtyLink) -> None:
        self.image = image
        self.xtal_hz = xtal_hz
        self.link = link
        self.eeprom: dict[int, int] = {}  # what the firmware wrote, kept across power cycles
        symbols = map_symbols(image.with_suffix(".map"))
        try:
            self._eeprom_write = (symbols["_hal_eeprom_write"], symbols["_hal_eeprom_write_PARM_2"])
        except KeyError as exc:
            raise UcsimError(
                f"{image.with_suffix('.map')} has no symbol {exc}: not the 8052 firmware"
            ) from None
        self._stop = False
        self._reset = False
        self._resets = 0
        self._slips = 0
        self._virtual_s = 0.0  # over all power-ups
        self.sim = self._power_up()

    def stop(self) -> None:
        self._stop = True

    def request_reset(self) -> None:
        """Power-cycle the 8052 at the next turn of the loop (safe to call from a signal handler)."""
        self._reset = True

    def _power_up(self) -> S51:
        sim = S51(self.image, self.xtal_hz, eeprom=self.eeprom)
        sim.send(f"break {T0_VECTOR:#x} {HEARTBEAT_TICKS * t0_overflows_per_tick(self.xtal_hz)}")
        sim.send("commands 1 expr sim_ticks;run")
        entry, value = self._eeprom_write
        sim.send(f"break {entry:#x}")
        sim.send(f"commands 2 expr /X {_EEPROM_TAG:#x}+sfr[0x82]*256+xram[{value:#x}];run")
        sim.send("run")
        self._ticks = 0  # simulated clock of this power-up, unwrapped from s51's 32 bits
        self._last_raw = 0
        self._anchor: float | None = None  # wall time at simulated time 0 of this power-up
        self._resume_at: float | None = None
        return sim

    def run(self) -> Summary:
        link = self.link
        start = time.monotonic()
        console = b""
        try:
            while not self._stop:
                if self._reset:
                    self._reset = False
                    self._resets += 1
                    self._virtual_s += self._ticks / self.xtal_hz
                    self.sim.close()
                    self.sim = self._power_up()
                    console = b""
                sim = self.sim
                now = time.monotonic()
                if self._resume_at is not None and now >= self._resume_at:
                    self._resume_at = None
                    sim.resume()
                wait = 0.005 if self._resume_at is None else max(0.0, min(0.005, self._resume_at - now))
                fds = [sim.console, sim.uart_out] + ([link.fd] if link.listening() else [])
                try:
                    ready, _, _ = select.select(fds, [], [], wait)
                except InterruptedError:
                    continue
                if link.fd in ready:
                    sim.uart_write(link.read())
                else:
                    sim.uart_write(b"")
                if sim.uart_out in ready:
                    link.write(sim.uart_read())
                if sim.console in ready:
                    console += sim.read_console()
                    *lines, console = console.split(b"\n")
                    for line in lines:
                        self._console_line(line.strip())
        finally:
            self.sim.close()
        return Summary(
            self._virtual_s + self._ticks / self.xtal_hz,
            time.monotonic() - start,
            link.bytes_in,
            link.bytes_out,
            link.bytes_dropped,
            self._slips,
            self._resets,
        )

    def _console_line(self, line: bytes) -> None:
        m = _HEX.match(line)
        if m:
            self.eeprom[int(m.group(1), 16)] = int(m.group(2), 16)
        elif _TICKS.match(line):
            raw = int(line) % (1 << 32)
            self._ticks += (raw - self._last_raw) % (1 << 32)
            self._last_raw = raw
            self._pace()

    def _pace(self) -> None:
        now = time.monotonic()
        sim_s = self._ticks / self.xtal_hz
        if self._anchor is None:
            self._anchor = now - sim_s
        lead = sim_s - (now - self._anchor)
        if lead < -SLIP_S:
            self._anchor = now - sim_s
            self._slips += 1
        elif lead > PAUSE_MIN_S and self._resume_at is None:
            self.sim.pause()
            self._resume_at = now + lead
