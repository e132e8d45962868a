"""Worst-case cycles of the firmware on the 8052 under s51, and what they mean for the PIC16F877.

`python -m sim_mcu.mcs51.ucsim --measure` runs build/mcs51/firmware.ihx a few times under s51 with
breakpoint scripts that read the simulated clock (sim_ticks, oscillator periods) and the time spent
in interrupts (sim_isr_ticks), so a super-loop figure excludes the interrupts that hit it:

- interrupts: from the fetch at the vector to the fetch of RETI, plus 4 cycles (the hardware
  LCALL and RETI), over 40 ms of streaming at the shortest period (5 ms) with PWMs arriving and
  SAMPLEs leaving;
- one frame: all its bytes are written into the receive ring as a pass of the super-loop starts
  (as after a pass held up by a burst), and that pass is measured: the decoder takes every byte,
  the frame is acted on and the answer is built and encoded, all in the one pass;
- building and encoding a SAMPLE, from send_sample() to the return of send().

In the frame passes, the calls of sdcc's generic-pointer routines (__gptrget, __gptrput) are
counted too: they are the 8052's big handicap against a PIC16 on this code (see the estimate).

The image's own listing (build/mcs51/firmware/*.rst) and linker map give the addresses.
"""

from __future__ import annotations

import re
import select
import time
from dataclasses import dataclass
from pathlib import Path

import protocol as p
from sim_mcu.mcs51.s51 import CLOCKS_PER_CYCLE, S51, UcsimError, map_symbols

TCY_PIC_S = 200e-9  # PIC16F877 at 20 MHz: one instruction cycle is 4 clock periods
PIC_TCY_PER_INSTRUCTION = 1.3  # 1 Tcy each, 2 for a taken branch, call, return or goto (~30 %)
PIC_PER_8051_INSTRUCTIONS = (0.7, 1.0, 1.5)  # low, central, high: see the report's notes
GPTR_8051_INSTRUCTIONS = 11  # LCALL + the 10 of __gptrget/__gptrput's pdata path (their listing)
GPTR_PIC_INSTRUCTIONS = 2  # the same access through FSR/INDF with the IRP bank bit
PIC_TICK_TCY = 2500  # the PIC HAL's 500 us time base
PIC_BYTE_TCY = 440  # one byte at 113,636 baud (88 us)
RING_HEAD, RING_TAIL = 32, 33  # offsets in ring_t (firmware/ring.h: buf[32], head, tail)
SETUP_S, FRAME_S, END_S = 0.020, 0.040, 0.060  # simulated times of the two injections and the stop
_TAGGED = re.compile(rb"^0x([0-9a-f])([0-9a-f]{7})$")
_STATE = re.compile(rb"Inst= (\d+).*?\((\d+) clks\)", re.S)


@dataclass
class Image:
    """Where things are in one build of the firmware."""

    path: Path
    xtal_hz: int
    symbols: dict[str, int]
    ring: int
    tick_reti: int
    uart_reti: int
    send_sample: int
    send_ret: int

    @classmethod
    def load(cls, path: Path, xtal_hz: int) -> Image:
        objs = path.with_suffix("")  # the Makefile compiles each image's sources into this folder
        hal, app = _read(objs / "hal.rst"), _read(objs / "app.rst")
        symbols = map_symbols(path.with_suffix(".map"))
        missing = {"_fw_poll", "_hal_pwm_service", "_hal_take_ticks", "_hal_uart_take_overruns"} - set(
            symbols
        )
        if missing:
            raise UcsimError(
                f"{path.with_suffix('.map')} lacks {', '.join(sorted(missing))}: not the 8052 firmware"
            )
        return cls(
            path,
            xtal_hz,
            symbols,
            _label(hal, "_rx_ring"),
            _after(hal, "_hal_tick_isr", "reti"),
            _after(hal, "_hal_uart_isr", "reti"),
            _label(app, "_send_sample"),
            _after(app, "_send", "ret"),
        )


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except OSError as exc:
        raise UcsimError(f"cannot read {path} (make firmware-8bit writes it): {exc.strerror}") from None


def _label(rst: str, name: str) -> int:
    m = re.search(rf"^\s+([0-9A-F]{{6}})\s+\d+\s+{name}:", rst, re.M)
    if m is None:
        raise UcsimError(f"no label {name} in the listing")
    return int(m.group(1), 16)


def _after(rst: str, name: str, mnemonic: str) -> int:
    """Address of the first `mnemonic` instruction after the label."""
    start = re.search(rf"^\s+[0-9A-F]{{6}}\s+\d+\s+{name}:", rst, re.M)
    m = start and re.compile(rf"^\s+([0-9A-F]{{6}})\s+[0-9A-F ]+\[\d+\]\s+\d+\s+{mnemonic}\b", re.M).search(
        rst, start.end()
    )
    if not m:
        raise UcsimError(f"no {mnemonic} after {name} in the listing")
    return int(m.group(1), 16)


def _run(img: Image, commands: list[str], uart: bytes = b"") -> tuple[dict[int, list[int]], float]:
    """Run to END_S with the breakpoints given; returns the tagged values (tag -> cycles) and the
    machine cycles per instruction over the run."""
    stop = img.symbols["_hal_uart_take_overruns"]
    at = {name: str(round(s * img.xtal_hz)) for name, s in (("{SETUP}", SETUP_S), ("{FRAME}", FRAME_S))}
    with S51(img.path, img.xtal_hz) as sim:
        for line in commands:
            for name, value in at.items():
                line = line.replace(name, value)
            sim.send(line)
        sim.send(f"break {stop:#x} if sim_ticks>{round(END_S * img.xtal_hz)}")
        sim.send("run")
        sim.uart_write(uart)
        console, asked, state = b"", False, None
        deadline = time.monotonic() + 60.0
        while state is None:
            if time.monotonic() > deadline:
                raise UcsimError("the measurement run did not reach its end within 60 s")
            select.select([sim.console], [], [], 0.05)
            console += sim.read_console()
            sim.uart_read()
            sim.uart_write(b"")
            if not asked and b"Stop at" in console:  # the stop breakpoint: the console is back
                sim.send("state")
                asked = True
            if asked and b"Simulation:" in console:
                state = _STATE.search(console.rsplit(b"Stop at", 1)[-1])
                if state is None:
                    raise UcsimError("s51's state report has no instruction count")
    tagged: dict[int, list[int]] = {}
    for line in console.splitlines():
        m = _TAGGED.match(line.strip())
        if m:
            tagged.setdefault(int(m.group(1), 16), []).append(int(m.group(2), 16))
    instructions, clocks = int(state.group(1)), int(state.group(2))
    return tagged, clocks / CLOCKS_PER_CYCLE / instructions


def _pass_after(img: Image, setup: bytes, frame: bytes) -> tuple[int, int, float]:
    """Cycles of the super-loop pass that finds `frame` in the ring (`setup` was put there at
    SETUP_S), interrupts excluded; the generic-pointer calls in it; the run's cycles per
    instruction."""
    commands = ["var armed", "var t0", "var i0", "var calls", "var done1", "var done2"]
    # armed 2 -> 1 at the entry of the pass that takes the frame, 1 -> 0 at the next: tags 1
    # (cycles) and 5 (generic-pointer calls during the pass).
    commands += [
        f"break {img.symbols['_fw_poll']:#x} if armed>0",
        "commands 1 expr /X 0x10000000+((sim_ticks-t0)-(sim_isr_ticks-i0))/12;expr /X 0x50000000+calls;"
        "calls=0;t0=sim_ticks;i0=sim_isr_ticks;armed=armed-1;run",
        f"break {img.symbols['__gptrget']:#x} if armed==1",
        "commands 2 calls=calls+1;run",
        f"break {img.symbols['__gptrput']:#x} if armed==1",
        "commands 3 calls=calls+1;run",
    ]
    injections = (
        ("_hal_take_ticks", "done1", "{SETUP}", setup),
        ("_hal_pwm_service", "done2", "{FRAME}", frame),
    )
    for n, (where, flag, at, data) in enumerate(((w, f, a, d) for w, f, a, d in injections if d), start=4):
        assert len(data) < RING_HEAD
        writes = ";".join(f"xram[{img.ring + i:#x}]={b}" for i, b in enumerate(data))
        arm = ";armed=2" if flag == "done2" else ""
        commands += [
            f"break {img.symbols[where]:#x} if {flag}==0&&sim_ticks>{at}",
            f"commands {n} xram[{img.ring + RING_TAIL:#x}]=0;{writes};xram[{img.ring + RING_HEAD:#x}]={len(data)};"
            f"{flag}=1{arm};run",
        ]
    tagged, cpi = _run(img, commands)
    passes, calls = tagged.get(1, []), tagged.get(5, [])
    if len(passes) < 2 or len(calls) < 2:
        raise UcsimError(f"the pass after the injected frame was not measured ({passes})")
    return passes[1], calls[1], cpi


def measure(image: Path, xtal_hz: int) -> str:
    img = Image.load(image, xtal_hz)
    cycle_us = CLOCKS_PER_CYCLE / xtal_hz * 1e6

    # Interrupts, streaming at the shortest period with PWMs arriving: tags 2 (Timer 0) and 3 (UART).
    traffic = p.encode(p.Config(p.PERIOD_MS_MIN, 255, p.FLAG_STREAM), 1) + b"".join(
        p.encode(p.Pwm(k, 300, -300), k) for k in range(2, 40)
    )
    isr_cmds = [
        "var te",
        "var tu",
        "break 0x000b",
        "commands 1 te=sim_ticks;run",
        f"break {img.tick_reti:#x}",
        "commands 2 expr /X 0x20000000+(sim_ticks-te)/12+4;run",
        "break 0x0023",
        "commands 3 tu=sim_ticks;run",
        f"break {img.uart_reti:#x}",
        "commands 4 expr /X 0x30000000+(sim_ticks-tu)/12+4;run",
    ]
    isr, cpi = _run(img, isr_cmds, traffic)

    # Building and encoding a SAMPLE while streaming: tag 4.
    sample_cmds = [
        "var ts",
        "var is",
        "var armed",
        f"break {img.send_sample:#x}",
        "commands 1 ts=sim_ticks;is=sim_isr_ticks;armed=1;run",
        f"break {img.send_ret:#x} if armed==1",
        "commands 2 expr /X 0x40000000+((sim_ticks-ts)-(sim_isr_ticks-is))/12;armed=0;run",
    ]
    sample, _ = _run(img, sample_cmds, p.encode(p.Config(p.PERIOD_MS_MIN, 255, p.FLAG_STREAM), 1))

    stream = p.encode(p.Config(16, 6, p.FLAG_STREAM), 1)
    frames = [
        ("HELLO, answered with INFO", b"", p.encode(p.Hello(), 2)),
        ("GET_STATS, answered with STATS (the largest frame)", b"", p.encode(p.GetStats(), 2)),
        ("CONFIG starting the stream, answered with INFO", b"", stream),
        ("PWM while streaming (no answer)", stream, p.encode(p.Pwm(0, 300, -300), 2)),
        ("STOP while streaming (no answer)", stream, p.encode(p.Stop(), 2)),
        (
            "30 bytes of a candidate too long to be a frame (the decoder's cost per byte x 30)",
            b"",
            b"\x55" * 30,
        ),
    ]
    frame_cycles = [(name, *_pass_after(img, setup, frame)) for name, setup, frame in frames]

    rows = [
        f"8052 at {xtal_hz / 1e6:g} MHz (a machine cycle is {cycle_us * 1e3:.1f} ns), sdcc medium model, "
        f"measured by s51 on {img.path.name}; {cpi:.2f} machine cycles per instruction over the runs",
        "interrupts, vector to RETI done, in machine cycles (each value seen, how often):",
        f"  Timer 0 (no tick / tick / tick and sample instant; 5 ms streaming): {_spread(isr.get(2, []))}",
        f"  UART (TX done / RX byte into the ring): {_spread(isr.get(3, []))}",
        "super-loop, interrupts excluded:",
        f"  build and encode a SAMPLE: {max(sample.get(4, [0]))} cycles",
        "  one frame, all its bytes in the ring as a pass starts: the pass decodes, acts, encodes the answer",
    ]
    for name, cycles, calls, _ in frame_cycles:
        rows.append(
            f"    {name}: {cycles} cycles ({cycles * cycle_us / 1000:.2f} ms), "
            f"{calls} generic-pointer calls ({calls * GPTR_8051_INSTRUCTIONS / (cycles / cpi):.0%} of the instructions)"
        )
    lo, mid, hi = PIC_PER_8051_INSTRUCTIONS
    rows += [
        f"PIC16F877 estimate, Tcy of 200 ns: instructions N = cycles / {cpi:.2f}; a generic-pointer call "
        f"({GPTR_8051_INSTRUCTIONS} instructions) is {GPTR_PIC_INSTRUCTIONS} on the PIC (FSR/INDF); the rest "
        f"x r = {mid} ({lo}..{hi}) PIC16 instructions per 8051 instruction; x {PIC_TCY_PER_INSTRUCTION} Tcy "
        "per PIC16 instruction",
    ]
    worst_isr = (("Timer 0 interrupt", max(isr.get(2, [0])), 0), ("UART interrupt", max(isr.get(3, [0])), 0))
    for label, cycles, calls in (*worst_isr, *((n.split(",")[0], c, g) for n, c, g, _ in frame_cycles)):
        n = cycles / cpi
        tcy = [
            ((n - calls * GPTR_8051_INSTRUCTIONS) * r + calls * GPTR_PIC_INSTRUCTIONS)
            * PIC_TCY_PER_INSTRUCTION
            for r in PIC_PER_8051_INSTRUCTIONS
        ]
        rows.append(
            f"  {label}: {tcy[1]:.0f} Tcy = {tcy[1] * TCY_PIC_S * 1e6:.0f} us ({tcy[0]:.0f}..{tcy[2]:.0f} Tcy); "
            f"{tcy[1] / PIC_TICK_TCY:.0%} of a 500 us tick, {tcy[1] / PIC_BYTE_TCY:.1f} byte times at 113,636 baud"
        )
    return "\n".join(rows)


def _spread(values: list[int]) -> str:
    if not values:
        return "none seen"
    counts = {v: values.count(v) for v in sorted(set(values))}
    return ", ".join(f"{v} ({n}x)" for v, n in counts.items()) + f"; worst {max(values)}"
