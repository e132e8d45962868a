"""The firmware and the C codec on a real 8-bit core: an 8052 simulated by ucsim's s51.

`make firmware-8bit` builds, with sdcc, firmware/app.c, firmware/ring.c and protocol/c/proto.c
unchanged with the 8052 HAL (firmware/mcs51/), and the codec's test harness codec_tool.c. Here:
- the codec and the ring on the 8052 give the native build's answers to the same commands (the
  shared vectors, the cases test_protocol_c.py checks, the type table, seeded random streams,
  and the ring tests of firmware/tests/test_firmware.c);
- the conformance suite passes against the firmware running on the 8052, its UART on a pty,
  except the checks that need motors and encoders (the board has none);
- `python -m sim_mcu.mcs51.ucsim --measure` reports the cycle figures.
Skipped, saying why, without sdcc or s51 (`.ci/run` installs both).
"""

from __future__ import annotations

import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_protocol_c import FRAME_VECTORS, HELLO, STREAM_VECTORS, body_from_fields, body_of, raw_frame

import protocol as p
from protocol.conformance import NAMES
from protocol.messages import LAYOUTS
from sim_mcu.mcs51.s51 import run_batch

REPO = Path(__file__).resolve().parents[1]
MCS51 = REPO / "build" / "mcs51"
END = "ERROR unknown or malformed command: end"  # both tools' answer to the last line
NEED_MOTORS = {"pwm_direction", "watchdog", "stop", "flood"}  # wheels must turn or slow down
REAL_TIME = {"sample_period"}  # judged on the host's clock: run on the 9.216 MHz build only
# waits 3 watchdog timeouts of the host's clock for one to trip on the device's: on a device
# slower than 96 / (288 + 50) of real time it cannot trip, however right the firmware is
WALL_CLOCK = {"not_streaming"}
NOT_STREAMING_MIN_RTF = 1.5 * 96.0 / (288.0 + 50.0)

pytestmark = pytest.mark.skipif(
    shutil.which("sdcc") is None or shutil.which("s51") is None,
    reason="sdcc or s51 not installed (Debian: apt-get install sdcc sdcc-ucsim; .ci/run does)",
)


@pytest.fixture(scope="module")
def built() -> None:
    res = subprocess.run(
        ["make", "-s", "firmware-8bit", "build/codec_tool", "build/proto_tool"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        pytest.fail(f"make firmware-8bit failed:\n{res.stdout}{res.stderr}")


def _native(tool: str, script: str) -> str:
    res = subprocess.run(
        [str(REPO / "build" / tool)], input=script, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    return res.stdout


def _on_8052(script: str) -> str:
    out = run_batch(MCS51 / "codec_tool.ihx", (script + "end\n").encode(), (END + "\n").encode(), 120)
    return out.decode()[: -len(END) - 1]


# --- the codec's commands -------------------------------------------------------------------


def _codec_script() -> str:
    lines = []
    for v in FRAME_VECTORS:
        code, body = body_from_fields(v["type"], v["fields"])
        lines.append(f"encode {code} {v['seq']} {body.hex() or '-'}")
        for receiver in ("mcu", "host"):
            lines.append(f"decode {receiver} {v['hex']}")
    lines += [f"decode {v['receiver']} {v['hex']}" for v in STREAM_VECTORS]
    for code in range(256):
        lines += [f"body_len {code}", f"accepts mcu {code}", f"accepts host {code:#x}"]
    lines += [
        f"i16 {v.to_bytes(2, 'little', signed=True).hex()}" for v in (0, 1, -1, 1023, -1023, 0x7FFF, -0x8000)
    ]
    lines += ["sizeof", "crc " + b"123456789".hex(), "crc -"]
    lines += [f"decode mcu {(b'U' * n + bytes(1) + HELLO).hex()}" for n in (34, 35, 100, 255, 1000)]
    largest, too_long = raw_frame(0x83, 9, bytes(range(1, 29))), raw_frame(0x83, 9, bytes(range(1, 30)))
    glued = raw_frame(0x83, 9, bytes(range(1, 17)) + bytes(12))
    lines += [
        "decode host 0000000000",
        f"decode host {(largest + too_long).hex()}",
        *(f"decode host {(glued[:-1] + extra + bytes(1)).hex()}" for extra in (b"\x01", b"\x05", b"\xff")),
        "decode mcu ff0102030005010200",
        f"decode mcu {(raw_frame(0x81, 3, bytes(12)) + raw_frame(0x03, 4, bytes(4)) + raw_frame(0x7E, 5, b'')).hex()}",
        f"encode 0x83 0 {bytes(28).hex()}",
        f"encode 0x83 0 {bytes(29).hex()}",
        *(
            f"encode_cap 0x55 1 {bytes(range(n)).hex() or '-'} {n + cap}"
            for n in (0, 5, 28)
            for cap in (5, 6)
        ),
        "decode nobody 00",
        "encode 300 0 -",
        "crc 0",
        "body_len",
    ]
    rng = random.Random(18)
    special = [0x00, 0x01, 0x02, 0x03, 0x05, 0x07, 0x81, 0x83, 0x8F, 0xFF]
    for _ in range(25):
        data = bytes(
            rng.choice(special) if rng.random() < 0.4 else rng.randrange(256)
            for _ in range(rng.randrange(160))
        )
        lines += [
            f"decode mcu {data.hex() or '-'}",
            f"decode host {data.hex() or '-'}",
            f"crc {data[:64].hex() or '-'}",
        ]
    for _ in range(25):
        cls = rng.choice(list(LAYOUTS))
        fmt = LAYOUTS[cls].body.format[1:]
        msg = cls(
            *(
                rng.randrange(256) if c == "B" else rng.randrange(65536) - (32768 if c == "h" else 0)
                for c in fmt
            )
        )
        wire = bytearray(
            p.encode(msg, rng.randrange(256)) + raw_frame(rng.randrange(256), 7, rng.randbytes(10))
        )
        for _ in range(rng.randrange(3)):
            wire[rng.randrange(len(wire))] ^= 1 << rng.randrange(8)
        body = body_of(msg)
        lines += [
            f"decode mcu {wire.hex()}",
            f"decode host {wire.hex()}",
            f"encode {LAYOUTS[cls].code} 5 {body.hex() or '-'}",
        ]
    return "\n".join(lines) + "\n"


def test_the_codec_on_the_8052_answers_as_the_native_build(built):
    script = _codec_script()
    native = _native("proto_tool", script)
    assert _native("codec_tool", script) == native
    assert "ERROR usage" in native and "FRAME" in native and "REJECT" in native
    assert _on_8052(script) == native


# --- the ring: firmware/tests/test_firmware.c's ring tests as ring commands -------------------


def _ring_scripts() -> list[str]:
    wrap = []
    for i in range(300):  # 1..7 puts then as many gets: the 8-bit indices wrap 4 times
        burst = 1 + i % 7
        wrap += [f"p{(i * 7 + k) % 256:02x}" for k in range(burst)] + ["c"] + ["g"] * burst
    across = ["p00g"] * 240 + [f"p{100 + i:02x}" for i in range(32)] + ["c"] + ["g"] * 32
    full = [f"p{i + 1:02x}" for i in range(32)] + ["pee", "pef", "c"] + ["g"] * 33 + ["p42", "g"]
    empty = ["g", "p07", "g", "g", "c"]
    return ["ring " + "".join(ops) for ops in (wrap, across, full, empty)]


def test_the_ring_on_the_8052_behaves_as_natively(built):
    script = "\n".join(_ring_scripts()) + "\n"
    native = _native("codec_tool", script)
    wrap, across, full, empty = (line.split() for line in native.splitlines())
    assert "0" not in wrap and "-" not in wrap  # no put refused, no get empty
    assert across[-33] == "32" and across[-32:] == [f"{100 + i:02x}" for i in range(32)]
    assert full[32:35] == ["0", "0", "32"] and full[35:67] == [f"{i + 1:02x}" for i in range(32)]
    assert full[67:] == ["-", "1", "42"] and empty == ["-", "1", "07", "-", "0"]
    assert _on_8052(script) == native


# --- the firmware on the 8052, against the conformance suite ----------------------------------


class Bridge:
    """`python -m sim_mcu.mcs51.ucsim --link` on one image, stopped with SIGINT (by PID) on close()."""

    def __init__(self, tmp: Path, image: str, xtal_mhz: str) -> None:
        self.link = tmp / image.removesuffix(".ihx")
        cmd = [
            sys.executable,
            "-m",
            "sim_mcu.mcs51.ucsim",
            "--link",
            str(self.link),
            "--image",
            str(MCS51 / image),
        ]
        self.proc = subprocess.Popen(
            [*cmd, "--xtal-mhz", xtal_mhz],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        ready = self.proc.stdout.readline()
        if not ready.startswith("READY"):
            self.proc.kill()
            raise RuntimeError(f"the bridge did not start: {ready!r} {self.proc.communicate()[1]}")

    def close(self) -> str:
        self.proc.send_signal(signal.SIGINT)
        out, err = self.proc.communicate(timeout=20)
        assert self.proc.returncode == 0, err
        return out


def _real_time_factor(tmp: Path, image: str, xtal_mhz: str) -> float:
    """The speed s51 simulates this image at on this machine, idle for 2 s: simulated over wall
    time, as the bridge's summary prints it (the bridge never runs it faster than real time)."""
    bridge = Bridge(tmp, image, xtal_mhz)
    time.sleep(2.0)
    summary = bridge.close()
    return float(re.search(r"real-time factor ([0-9.]+)", summary).group(1))


def _suite(bridge: Bridge, checks: list[str]) -> str:
    cmd = [sys.executable, "-m", "protocol.conformance", "--port", str(bridge.link)]
    res = subprocess.run(
        [*cmd, "--reset-pid", str(bridge.proc.pid), "--only", ",".join(checks)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
    )
    return res.stdout + res.stderr


def test_the_firmware_on_the_8052_passes_every_check_that_needs_no_motors(built, tmp_path):
    checks = [n for n in NAMES if n not in NEED_MOTORS | REAL_TIME | WALL_CLOCK]
    bridge = Bridge(tmp_path, "firmware.ihx", "36.864")
    try:
        out = _suite(bridge, checks)
    finally:
        summary = bridge.close()
    for name in checks:
        assert f"PASS {name} " in out, out + summary
    assert out.rstrip().endswith(f"conformance: {len(checks)} passed, 0 failed, 0 skipped"), out
    assert "power cycles 1" in summary, summary


def test_the_watchdog_trips_while_not_streaming_on_the_8052(built, tmp_path):
    rtf = _real_time_factor(tmp_path, "firmware.ihx", "36.864")
    if rtf < NOT_STREAMING_MIN_RTF:
        pytest.skip(
            f"s51 runs the 36.864 MHz image at {rtf:.2f} of real time on this machine; not_streaming "
            f"waits on the host's clock and needs {NOT_STREAMING_MIN_RTF:.2f}"
        )
    bridge = Bridge(tmp_path, "firmware.ihx", "36.864")
    try:
        out = _suite(bridge, sorted(WALL_CLOCK))
    finally:
        summary = bridge.close()
    assert "PASS not_streaming " in out, out + summary


KEPT_REAL_TIME = 0.005  # of wall time a simulator may lose during the run and still be judged


def test_the_samples_come_every_16ms_of_real_time_from_the_8052s_timer(built, tmp_path):
    rtf = _real_time_factor(tmp_path, "firmware-9mhz.ihx", "9.216")
    if rtf < 0.95:
        pytest.skip(
            f"s51 runs the 9.216 MHz image at {rtf:.2f} of real time on this machine; sample_period needs 1"
        )
    bridge = Bridge(tmp_path, "firmware-9mhz.ihx", "9.216")
    try:
        out = _suite(bridge, sorted(REAL_TIME))
    finally:
        summary = bridge.close()
    virtual_s, wall_s = map(float, re.search(r"simulated ([0-9.]+) s in ([0-9.]+) s wall", summary).groups())
    if "PASS sample_period " not in out and virtual_s / wall_s < 1.0 - KEPT_REAL_TIME:
        # the check allows the period 2 %: a simulator that lost that much time meanwhile (the
        # machine was busy) measured itself, not the firmware's timer
        pytest.skip(f"s51 kept {virtual_s / wall_s:.4f} of real time during the run; {summary}")
    assert "PASS sample_period " in out, out + summary
    assert out.rstrip().endswith("conformance: 2 passed, 0 failed, 0 skipped"), out


def test_the_cycle_report_covers_the_interrupts_and_one_frame_of_each_kind(built):
    res = subprocess.run(
        [sys.executable, "-m", "sim_mcu.mcs51.ucsim", "--measure"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    report = res.stdout
    worst_tick = int(report.split("Timer 0 (", 1)[1].split("worst ", 1)[1].split()[0])
    assert 10 < worst_tick < 100, report
    for name in ("HELLO", "GET_STATS", "CONFIG", "PWM", "STOP"):
        assert f"    {name}" in report and f"  {name}" in report.split("PIC16F877 estimate", 1)[1], report
