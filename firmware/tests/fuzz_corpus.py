"""The seed corpus of the firmware's libFuzzer target (fuzz_rx_libfuzzer.c), from the shared
vectors: `.venv/bin/python firmware/tests/fuzz_corpus.py [DIR]` (default firmware/tests/corpus/)
rewrites the seed-* files there; other files (regression inputs of crashes and findings) are left
alone. tests/test_fuzz_corpus.py checks that the files in the repository are what this writes.

An input is a list of pieces: a control byte (bits 0-5 how many wire bytes follow, bits 6-7 then
0 drain, 1 and 16 ms more, 2 and 100 ms, 3 power cycle), then those bytes. The seeds are each
vector frame and stream on its own, and a few host sessions that reach streaming, answered and
late PWMs, the watchdog, clamping and reboots, whose PWMs echo the SAMPLE seq the MCU will use.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from protocol import encode
from protocol.messages import PERIOD_MS_MIN, Config, GetStats, Hello, Pwm, Stop

REPO = Path(__file__).resolve().parents[2]
VECTORS = REPO / "protocol" / "vectors"
CORPUS = Path(__file__).resolve().parent / "corpus"
MAX_PIECE = 0x3F
DRAIN, PERIOD, WATCHDOG, POWER_CYCLE = range(4)


def piece(wire: bytes, then: int = DRAIN) -> bytes:
    """One piece; a longer run of bytes is cut into several, the last one doing `then`."""
    out = bytearray()
    chunks = [wire[i : i + MAX_PIECE] for i in range(0, len(wire), MAX_PIECE)] or [b""]
    for i, chunk in enumerate(chunks):
        out += bytes([len(chunk) | ((then if i == len(chunks) - 1 else DRAIN) << 6)]) + chunk
    return bytes(out)


def session(period_ms: int, steps: int, then_last: int) -> bytes:
    """HELLO, CONFIG streaming at period_ms, then `steps` PWMs each a period apart, echoing the
    seq of the SAMPLE sent just before (INFO is seq 0, the CONFIG's INFO 1, SAMPLEs from 2)."""
    out = piece(encode(Hello(), 0)) + piece(encode(Config(period_ms, 6, 1), 1), PERIOD)
    for k in range(steps):
        then = then_last if k == steps - 1 else PERIOD
        out += piece(encode(Pwm(2 + k, 300 + 100 * k, -300 - 100 * k), 2 + k), then)
    return out


def sessions() -> dict[str, bytes]:
    stats = piece(encode(GetStats(), 90))
    fastest = piece(encode(Config(PERIOD_MS_MIN, 1, 1), 0), PERIOD)
    return {
        "session_answered_pwms": session(16, 4, PERIOD) + piece(encode(Stop(), 9)),
        "session_period_20_ms": session(20, 6, PERIOD) + stats,
        "session_watchdog_trip": session(16, 2, WATCHDOG) + stats,
        "session_clamped_duties": session(16, 1, PERIOD) + piece(encode(Pwm(3, 0x7FFF, -0x8000), 9), PERIOD),
        "session_fastest_stream": fastest + stats + piece(encode(Hello(), 1)),
        "session_reboot": piece(encode(Hello(), 0), POWER_CYCLE) + piece(encode(Hello(), 0)),
        "session_reboot_while_streaming": session(16, 2, POWER_CYCLE) + piece(encode(Hello(), 0)),
    }


def seeds() -> dict[str, bytes]:
    frames = json.loads((VECTORS / "frames.json").read_text(encoding="utf-8"))
    streams = json.loads((VECTORS / "streams.json").read_text(encoding="utf-8"))
    out = {f"frame_{v['name']}": piece(bytes.fromhex(v["hex"])) for v in frames}
    out |= {f"stream_{v['name']}": piece(bytes.fromhex(v["hex"])) for v in streams}
    out |= sessions()
    return {f"seed-{name}": data for name, data in out.items()}


def write(folder: Path) -> int:
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("seed-*"):
        old.unlink()
    written = seeds()
    for name, data in written.items():
        (folder / name).write_bytes(data)
    return len(written)


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else CORPUS
    print(f"{write(target)} seeds in {target}")
