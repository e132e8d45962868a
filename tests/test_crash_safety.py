"""Crash safety: a host killed with SIGKILL leaves log.csv and run.mcap readable up to
at most 1 s before the kill; an emulator killed with SIGKILL, at any moment around its EEPROM
writes, leaves a valid EEPROM file, and the next boot still gets a new boot_id."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.records import Message
from mcap.stream_reader import StreamReader
from simhost import REPO, Host, Sim

from host.recording.mcap_reader import PARSE_ERRORS
from protocol.link import LinkError
from sim_mcu.eeprom_file import EepromFile
from sim_mcu.mcu import EEPROM_SIZE

# `python -m host` as it is, but every row that reaches RunLog.write is also told at once on a
# pipe: the kernel keeps what a killed writer put in a pipe, so the test knows every row the host
# had produced, and when (at the latest) it was produced.
ROW_ECHO = """
import os, sys
from host import __main__ as host_main
from host import outputs

fd = int(sys.argv.pop(1))
write = outputs.RunLog.write

def echoed(self, row):
    write(self, row)
    os.write(fd, f"{row['tick']} {row['t']!r}\\n".encode())

outputs.RunLog.write = echoed
sys.exit(host_main.main(sys.argv[1:]))
"""


class RowEcho:
    """Reads the rows a host reports on a pipe, with the monotonic time each was read."""

    def __init__(self, fd: int) -> None:
        self.rows: list[tuple[float, int, float]] = []  # (read at, tick, t)
        self.first = threading.Event()
        self._file = os.fdopen(fd, "r")
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self._file:
            tick, t = line.split()
            self.rows.append((time.monotonic(), int(tick), float(t)))
            self.first.set()

    def join(self) -> None:
        """Until the writer is gone (end of file)."""
        self._thread.join(timeout=30)
        self._file.close()


def complete_rows(log: Path) -> list[list[str]]:
    """log.csv's complete lines after the header, each checked to have every column; a last line
    cut by the kill (no newline yet) is left out."""
    text = log.read_text(encoding="utf-8")
    lines = text.split("\n")[:-1]  # the piece after the last newline is unfinished or empty
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:
        assert len(row) == len(header), row
        [float(cell) for cell in row if cell != ""]
    return rows


def mcap_row_times(path: Path) -> list[float]:
    """Run time of every /controller message a reader gets from the file, up to the cut."""
    times = []
    controller = None
    with path.open("rb") as f:
        try:
            for record in StreamReader(f).records:
                if getattr(record, "topic", None) == "/controller":
                    controller = record.id
                elif isinstance(record, Message) and record.channel_id == controller:
                    times.append(record.log_time / 1e9)
        except PARSE_ERRORS:  # the cut: an unfinished record at the end
            pass
    return times


@pytest.mark.parametrize("seed", [1, 2])
def test_a_host_killed_with_sigkill_leaves_its_log_and_recording_readable_to_1_s_before(tmp_path, seed):
    rng = random.Random(seed)
    sim = Sim(tmp_path, "--clock", "realtime", "--plant", "analytic", "--scenario", "circle")
    out = tmp_path / "out"
    read_fd, write_fd = os.pipe()
    cmd = [sys.executable, "-c", ROW_ECHO, str(write_fd), "run", "--port", str(sim.link)]
    cmd += ["--duration", "60", "--out", str(out)]
    try:
        host = subprocess.Popen(
            cmd, cwd=REPO, pass_fds=(write_fd,), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        os.close(write_fd)
        echo = RowEcho(read_fd)
        assert echo.first.wait(30), host.communicate()[1]
        time.sleep(rng.uniform(1.5, 4.0))  # a pseudo-random moment of the run
        killed_at = time.monotonic()
        host.send_signal(signal.SIGKILL)
        host.communicate(timeout=30)
        echo.join()
    finally:
        sim.close()
    produced = echo.rows
    logged = complete_rows(out / "log.csv")
    # The log is the produced rows in order, none missing before the cut ...
    assert [int(r[0]) for r in logged] == [tick for _, tick, _ in produced[: len(logged)]]
    # ... and it has every row the host had produced 1 s before the kill (read on the pipe by
    # then, so produced by then), and reaches to within 1 s of run time of the last one.
    assert len(logged) >= sum(read_at <= killed_at - 1.0 for read_at, _, _ in produced)
    t_column = 6  # tick, seq, count_r, count_l, status, lost, t
    assert float(logged[-1][t_column]) >= produced[-1][2] - 1.0
    recorded = mcap_row_times(out / "run.mcap")
    assert recorded and max(recorded) >= produced[-1][2] - 1.0


# --- the emulator's EEPROM ---------------------------------------------------------------------


def image(boot: int) -> bytes:
    """An EEPROM image whose boot counter is boot (firmware/app.c: record A, bytes 0-2: low byte,
    high byte, check)."""
    lo, hi = boot & 0xFF, boot >> 8
    return bytes([lo, hi, (lo + hi + 0xA5) & 0xFF]) + b"\xff" * (EEPROM_SIZE - 3)


class Crash(Exception):
    pass


@pytest.mark.parametrize("where", ["write", "fsync", "replace"])
def test_a_write_cut_short_leaves_the_previous_image(tmp_path, monkeypatch, where):
    path = tmp_path / "robot.eeprom"
    first = EepromFile(path)
    first.write(image(7))
    real_write = os.write

    def half_then_crash(fd: int, data: bytes) -> int:
        real_write(fd, bytes(data)[: len(data) // 2])
        raise Crash

    def crash(*_args: object) -> None:
        raise Crash

    monkeypatch.setattr(os, where, half_then_crash if where == "write" else crash)
    with pytest.raises(Crash):
        first.write(image(8))
    monkeypatch.undo()
    first.close()
    assert path.read_bytes() == image(7)
    again = EepromFile(path)  # and a left-over temporary file does not stand in the way
    assert again.initial == image(7)
    again.write(image(9))
    again.close()
    assert EepromFile(path).initial == image(9)


def boot_id(host: Host) -> int | None:
    """HELLO until an INFO gets through (a power cycle in progress loses the bytes in flight)."""
    for _ in range(10):
        try:
            return host.hello(timeout_s=0.5).boot_id
        except LinkError:
            pass
    return None


def test_an_emulator_killed_around_its_eeprom_writes_still_boots_with_a_new_boot_id(tmp_path):
    """SIGKILL at seeded moments among power cycles (each writes the boot counter): the file stays
    a whole image, the boot_ids seen never go back, and each emulator's first is a new one."""
    rng = random.Random(17)
    eeprom = tmp_path / "robot.eeprom"
    seen: list[int] = []
    for _ in range(6):
        sim = Sim(tmp_path, "--clock", "realtime", "--plant", "analytic", eeprom=eeprom)
        try:
            host = Host(sim.link)
            first = boot_id(host)
            assert first is not None and (not seen or first > max(seen))
            seen.append(first)
            for _ in range(rng.randint(1, 4)):
                sim.proc.send_signal(signal.SIGUSR1)
                time.sleep(rng.uniform(0.0, 0.02))
                if rng.random() < 0.5:  # seen now: it must have been saved
                    later = boot_id(host)
                    assert later is not None and later >= seen[-1]
                    seen.append(later)
            sim.proc.send_signal(signal.SIGUSR1)  # one more, and the kill in its wake
            time.sleep(rng.uniform(0.0, 0.005))
            host.close()
        finally:
            sim.proc.kill()
            sim.proc.communicate(timeout=20)
        assert len(eeprom.read_bytes()) == EEPROM_SIZE
