"""The firmware compiled on its XC8 code path with gcc, for the PIC16 stack and RAM checks.

There is no XC8 here, so gcc stands in: `-D__XC8` selects the code that XC8 would compile
(`SFR_RD(r)` is the register symbol `r`, bit operations go through `rbits.b`, the interrupt is
`__interrupt()`), against a stand-in `xc.h` generated from the register map in
`firmware/pic16f877.h`. `-O0` keeps every call a call, as XC8's free mode does, and
`-fcallgraph-info=su` writes each unit's call graph with every function's frame size.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCES = (
    "firmware/main.c",
    "firmware/app.c",
    "firmware/hal.c",
    "firmware/ring.c",
    "protocol/c/proto.c",
)
ISR = "hal_isr"
# What x86-64 adds to every -O0 frame besides locals and spilled parameters: the return
# address and the saved frame pointer. A PIC16 frame has neither (the return address is in
# the hardware stack), so the rest is an upper bound of the function's compiled-stack bytes.
X86_FRAME_OVERHEAD = 16

_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^\\"]+\\n[^\\"]+(?:\\n(\d+) bytes \([^)]*\))?"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def stand_in_xc_h() -> str:
    """An `xc.h` declaring every register of the map, with a bitfield struct for each one
    whose bits are named, as XC8's device header does."""
    header = (REPO / "firmware" / "pic16f877.h").read_text()
    registers = re.findall(r"#define SFR_ADDR_(\w+)", header)
    positions = re.findall(r"#define _(\w+)_POSN (\d+)", header)
    lines = ["#include <stdint.h>", "#define __interrupt(...)", "#define di() (INTCONbits.GIE = 0)"]
    lines.append("#define ei() (INTCONbits.GIE = 1)")
    lines.append('#define CLRWDT() __asm__ volatile("nop") /* XC8: asm("clrwdt"), no call */')
    for reg in registers:
        lines.append(f"extern volatile uint8_t {reg};")
        bits = {}
        for name, pos in positions:
            if name.startswith(reg + "_"):
                owner = max((r for r in registers if name.startswith(r + "_")), key=len)
                if owner == reg:
                    bits[int(pos)] = name[len(reg) + 1 :]
                    lines.append(f"#define _{name}_POSN {pos}")
        if bits:
            fields = " ".join(f"unsigned {bits.get(i, f'_pad{i}')} : 1;" for i in range(8))
            lines.append(f"extern volatile struct {{ {fields} }} {reg}bits;")
    return "\n".join(lines) + "\n"


@dataclass
class CallGraph:
    frame_bytes: dict[str, int] = field(default_factory=dict)  # function -> -O0 frame size
    calls: dict[str, set[str]] = field(default_factory=dict)  # function -> callees

    def depth(self, root: str) -> tuple[int, list[str]]:
        """Calls on the longest path from root (0: calls nothing), and that path."""
        return self._longest(root, lambda _fn: 1)

    def locals_bytes(self, root: str) -> tuple[int, list[str]]:
        """Largest sum of frame bytes (less the x86 overhead) along a call path from root."""
        return self._longest(
            root, lambda fn: max(0, self.frame_bytes.get(fn, 0) - X86_FRAME_OVERHEAD), own=True
        )

    def _longest(
        self, root: str, weight, own: bool = False, seen: tuple[str, ...] = ()
    ) -> tuple[int, list[str]]:
        if root in seen:
            raise AssertionError(f"recursion: {' > '.join((*seen, root))}")
        best, path = 0, []
        for callee in sorted(self.calls.get(root, ())):
            sub, sub_path = self._longest(callee, weight, own, (*seen, root))
            sub += 0 if own else weight(callee)
            if sub > best:
                best, path = sub, sub_path
        if own:
            best += weight(root)
        return best, [root, *path]


def _plain(title: str) -> str:
    """Static functions are titled `file:name`; the name alone is unique in this firmware."""
    return title.rsplit(":", 1)[-1]


def build(out: Path, *extra_flags: str) -> tuple[list[Path], CallGraph]:
    """Compile every source on the XC8 path into out; returns the objects and the call graph."""
    if shutil.which("gcc") is None:
        raise AssertionError("gcc is needed for the XC8-path checks")
    (out / "xc.h").write_text(stand_in_xc_h())
    flags = [
        "-std=c99",
        "-mno-red-zone",
        "-mgeneral-regs-only",
        "-mpreferred-stack-boundary=3",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-Wno-unknown-pragmas",
        "-Wno-main",
        "-D__XC8",
        "-O0",
    ]
    objects = []
    graph = CallGraph()
    for source in SOURCES:
        obj = out / (Path(source).stem + ".o")
        cmd = ["gcc", *flags, *extra_flags, f"-I{out}", "-Ifirmware", "-Iprotocol/c", "-fcallgraph-info=su"]
        result = subprocess.run(
            [*cmd, "-c", "-o", str(obj), source], cwd=REPO, capture_output=True, text=True
        )
        if result.returncode != 0:
            raise AssertionError(f"{source} does not compile on the XC8 path:\n{result.stderr}")
        objects.append(obj)
        text = obj.with_suffix(".ci").read_text()
        for title, size in _NODE.findall(text):
            if size:
                graph.frame_bytes[_plain(title)] = int(size)
        for caller, callee in _EDGE.findall(text):
            graph.calls.setdefault(_plain(caller), set()).add(_plain(callee))
    return objects, graph
