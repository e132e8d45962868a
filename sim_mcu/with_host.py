"""python -m sim_mcu.with_host [emulator options] -- COMMAND ...: run a host command against
a fresh emulator.

Starts `python -m sim_mcu` on a link in a temporary folder, waits for its READY line,
runs COMMAND with every `{port}` replaced by the link, then stops the emulator and prints
its summary. Exits with COMMAND's exit code.

Ctrl-C reaches COMMAND only (the emulator runs in its own session), SIGTERM and SIGHUP are
passed on to it: the host stops the motors and saves its outputs, and the emulator is shut down
after it, whatever happened.
"""

from __future__ import annotations

import ctypes
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Emulator:
    link: Path  # the pty's symlink, to give the host as its port
    ready: str  # the emulator's READY line
    process: subprocess.Popen
    summary: str = ""  # its last words, once stopped


class EmulatorDidNotStart(Exception):
    """`python -m sim_mcu` exited instead of printing READY (it said why on stderr)."""

    def __init__(self, returncode: int) -> None:
        super().__init__(f"the emulator exited with code {returncode} before it was ready")
        self.returncode = returncode


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> None:
    """For Popen's preexec_fn: the child gets SIGTERM when the thread that started it ends,
    however that happens (a Dask worker told to close, a SIGKILL), so it cannot outlive it.
    Linux only; elsewhere nothing happens."""
    with suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


@contextmanager
def emulator(emu_args: Sequence[str]) -> Iterator[Emulator]:
    """A fresh `python -m sim_mcu` with emu_args on a link in a temporary folder, in its own
    session (a Ctrl-C at the terminal reaches the host only), once READY; stopped with SIGINT
    when the block ends, whatever happened (killed if it takes over 30 s)."""
    with tempfile.TemporaryDirectory(prefix="robot-") as tmp:
        link = Path(tmp) / "robot"
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_mcu", "--link", str(link), *emu_args],
            stdout=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=die_with_parent,
        )
        ready = proc.stdout.readline().strip()
        if not ready.startswith("READY"):
            proc.wait()
            raise EmulatorDidNotStart(proc.returncode or 2)
        emu = Emulator(link, ready, proc)
        try:
            yield emu
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                emu.summary = proc.communicate(timeout=30)[0].strip()
            except subprocess.TimeoutExpired:
                proc.kill()
                emu.summary = proc.communicate()[0].strip()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--" not in argv or argv.index("--") == len(argv) - 1:
        print(
            "with_host: usage: python -m sim_mcu.with_host [emulator options] -- COMMAND ...", file=sys.stderr
        )
        return 2
    cut = argv.index("--")
    emu_args, command = argv[:cut], argv[cut + 1 :]
    try:
        with emulator(emu_args) as emu:
            print(emu.ready, flush=True)
            try:
                code = _call([arg.replace("{port}", str(emu.link)) for arg in command])
            except OSError as exc:
                print(f"with_host: cannot run {command[0]}: {exc.strerror}", file=sys.stderr)
                code = 2
    except EmulatorDidNotStart as exc:
        return exc.returncode
    print(emu.summary, flush=True)
    return code


def _call(command: list[str]) -> int:
    """Run command to its end; a Ctrl-C meant for it does not cut us loose from it, and a
    SIGTERM or SIGHUP is passed on to it, so that it can stop the robot and save."""
    proc = subprocess.Popen(command)

    def pass_on(signum: int, _frame: object) -> None:
        if proc.poll() is None:
            proc.send_signal(signum)

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, pass_on)
    while True:
        try:
            return proc.wait()
        except KeyboardInterrupt:
            continue


if __name__ == "__main__":
    sys.exit(main())
