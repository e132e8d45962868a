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

import signal
import subprocess
import sys
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--" not in argv or argv.index("--") == len(argv) - 1:
        print(
            "with_host: usage: python -m sim_mcu.with_host [emulator options] -- COMMAND ...", file=sys.stderr
        )
        return 2
    cut = argv.index("--")
    emu_args, command = argv[:cut], argv[cut + 1 :]
    with tempfile.TemporaryDirectory(prefix="robot-") as tmp:
        link = Path(tmp) / "robot"
        emu = subprocess.Popen(
            [sys.executable, "-m", "sim_mcu", "--link", str(link), *emu_args],
            stdout=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        ready = emu.stdout.readline().strip()
        if not ready.startswith("READY"):
            emu.wait()
            return emu.returncode or 2
        print(ready, flush=True)
        try:
            code = _call([arg.replace("{port}", str(link)) for arg in command])
        except OSError as exc:
            print(f"with_host: cannot run {command[0]}: {exc.strerror}", file=sys.stderr)
            code = 2
        finally:
            emu.send_signal(signal.SIGINT)
            print(emu.communicate(timeout=30)[0].strip(), flush=True)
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
