"""State shared between the interrupt and the super-loop, checked in the HAL's source.

A variable that the interrupt (or a function it calls) touches and any other function but
hal_init() touches too must be `volatile`, or the compiler may keep a stale copy in main; a
struct may instead declare its shared fields volatile (the byte ring's indices). Only the
super-loop drives the bridge: an interrupt that finished motor reversals through a function
writing a plain shadow of PORTD, read by hal_pwm_set() outside its critical section, would fail
this.
"""

from __future__ import annotations

import re
import subprocess

import pytest
import xc8_build

REPO = xc8_build.REPO
_STATIC = re.compile(r"^static\s+(volatile\s+)?(\w+)\s+(\w+)\s*(?:\[[^\]]*\])?\s*;", re.MULTILINE)
_FUNCTION = re.compile(r"^[\w ]*?\b(\w+)\s*\([^;{)]*\)\s*\{", re.MULTILINE)


def _functions(code: str) -> dict[str, str]:
    """Function name -> body, by brace matching."""
    bodies = {}
    for m in _FUNCTION.finditer(code):
        depth, i = 1, m.end()
        while depth:
            depth += {"{": 1, "}": -1}.get(code[i], 0)
            i += 1
        bodies[m.group(1)] = code[m.end() : i - 1]
    return bodies


@pytest.fixture(scope="module")
def hal(tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("xc8")
    _, graph = xc8_build.build(out)
    code = subprocess.run(
        ["gcc", "-E", "-P", "-D__XC8", f"-I{out}", "-Ifirmware", "-Iprotocol/c", "firmware/hal.c"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return code, graph


def test_state_the_interrupt_shares_with_main_is_volatile(hal) -> None:
    code, graph = hal
    statics = {name: (bool(vol), typ) for vol, typ, name in _STATIC.findall(code)}
    bodies = _functions(code)
    in_isr = set()
    pending = [xc8_build.ISR]
    while pending:
        fn = pending.pop()
        if fn not in in_isr:
            in_isr.add(fn)
            pending.extend(graph.calls.get(fn, ()))
    uses = {fn: {n for n in statics if re.search(rf"\b{n}\b", body)} for fn, body in bodies.items()}
    isr_uses = set().union(*(uses.get(fn, set()) for fn in in_isr))
    main_uses = set().union(*(u for fn, u in uses.items() if fn not in in_isr and fn != "hal_init"))
    safe_types = {t for t in re.findall(r"typedef struct \{[^}]*\bvolatile\b[^}]*\}\s*(\w+);", code)}
    shared = isr_uses & main_uses
    unsafe = sorted(n for n in shared if not statics[n][0] and statics[n][1] not in safe_types)
    assert "rx_ring" in shared and len(shared) >= 4, f"the scan missed shared state: {sorted(shared)}"
    assert not unsafe, f"shared with the interrupt but not volatile: {unsafe}"


def test_only_the_super_loop_drives_the_bridge(hal) -> None:
    code, _ = hal
    isr = _functions(code)[xc8_build.ISR]
    assert "portd_shadow" not in isr and "PORTD" not in isr and "CCPR1L" not in isr
