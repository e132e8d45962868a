"""Static RAM of the firmware against the PIC16F877's data memory, and the HAL's monopoly on SFRs.

The firmware proper (HAL, application, protocol codec; not the emulator's peripheral models) is
compiled with the host gcc, as for the emulation image, and the sizes of its .data and .bss
sections are added up. On the PIC16F877 that static data must fit in the 368 bytes of
general-purpose RAM; .rodata goes to program flash there, so it is reported apart. The host
figure is an estimate: gcc pads structs for x86-64 alignment (XC8 packs them), so it errs on the
large side, while the locals that XC8 places statically (its compiled stack) are not in it.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIRMWARE_SOURCES = ("firmware/app.c", "firmware/hal.c", "firmware/ring.c", "protocol/c/proto.c")
CFLAGS = ("-std=c99", "-Os", "-fno-common", "-Ifirmware", "-Iprotocol/c", "-Isim_mcu/csrc")
GPR_BYTES = 368  # PIC16F877 general-purpose RAM (DS30292, Figure 2-3): 96 + 80 + 96 + 96
LARGEST_BANK_BYTES = 96  # the largest GPR space in one bank (banks 2 and 3, 0x110-0x16F, 0x190-0x1EF)
RAM_SECTION = re.compile(r"^\.(data|bss)(\..*)?$")
ROM_SECTION = re.compile(r"^\.rodata(\..*)?$")

# Files of the firmware that must not name a register: everything but the HAL's source and the
# register map itself. main.c may include <xc.h> (XC8 needs it for __interrupt) but names none.
NO_SFR_FILES = (
    "firmware/app.c",
    "firmware/app.h",
    "firmware/ring.c",
    "firmware/ring.h",
    "firmware/main.c",
    "firmware/hal.h",
    "protocol/c/proto.c",
    "protocol/c/proto.h",
)


def _compile(tmp_path: Path) -> list[Path]:
    if shutil.which("gcc") is None:
        pytest.fail("gcc is needed to measure the firmware's static RAM")
    objects = []
    for source in FIRMWARE_SOURCES:
        obj = tmp_path / (Path(source).stem + ".o")
        subprocess.run(["gcc", *CFLAGS, "-c", "-o", str(obj), source], cwd=REPO, check=True)
        objects.append(obj)
    return objects


def _sections(obj: Path) -> dict[str, int]:
    """Section name -> size in bytes, from `size -A`."""
    out = subprocess.run(["size", "-A", str(obj)], check=True, capture_output=True, text=True).stdout
    sizes = {}
    for line in out.splitlines():
        fields = line.split()
        if len(fields) == 3 and fields[0].startswith(".") and fields[1].isdigit():
            sizes[fields[0]] = int(fields[1])
    return sizes


def _data_symbols(obj: Path) -> list[tuple[str, int]]:
    """(name, size) of each object in .data/.bss, from `nm -S`."""
    out = subprocess.run(
        ["nm", "-S", "--size-sort", str(obj)], check=True, capture_output=True, text=True
    ).stdout
    symbols = []
    for line in out.splitlines():
        fields = line.split()
        if len(fields) == 4 and fields[2] in "bBdDC":
            symbols.append((fields[3], int(fields[1], 16)))
    return symbols


@pytest.fixture(scope="module")
def objects(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    return _compile(tmp_path_factory.mktemp("fw_ram"))


def test_static_ram_fits_pic16f877_general_purpose_ram(objects: list[Path], record_property) -> None:
    ram = {}
    rom = {}
    for obj in objects:
        sections = _sections(obj)
        ram[obj.stem] = sum(size for name, size in sections.items() if RAM_SECTION.match(name))
        rom[obj.stem] = sum(size for name, size in sections.items() if ROM_SECTION.match(name))
    total = sum(ram.values())
    symbols = {obj.stem: _data_symbols(obj) for obj in objects}
    breakdown = ", ".join(f"{stem}.o {size}" for stem, size in ram.items())
    detail = "; ".join(
        f"{stem}: " + " ".join(f"{name}={size}" for name, size in syms)
        for stem, syms in symbols.items()
        if syms
    )
    figure = (
        f"static RAM (.data+.bss) {total} bytes of {GPR_BYTES} [{breakdown}]; objects: {detail}; "
        f".rodata (program flash on the PIC) {sum(rom.values())} bytes"
    )
    print(figure)
    record_property("static_ram_bytes", total)
    record_property("rodata_bytes", sum(rom.values()))
    assert total > 0, f"no static data found: {figure}"
    assert sum(size for syms in symbols.values() for _, size in syms) <= total, figure
    assert total <= GPR_BYTES, figure


def test_each_static_object_fits_in_one_ram_bank(objects: list[Path]) -> None:
    too_big = [
        (f"{obj.stem}.o", name, size)
        for obj in objects
        for name, size in _data_symbols(obj)
        if size > LARGEST_BANK_BYTES
    ]
    assert not too_big, f"objects larger than a {LARGEST_BANK_BYTES}-byte bank: {too_big}"


def _sfr_names() -> set[str]:
    """Register and register-bit names from the register map the HAL uses."""
    header = (REPO / "firmware" / "pic16f877.h").read_text()
    registers = set(re.findall(r"#define SFR_ADDR_(\w+)", header))
    bits = set()
    for name in re.findall(r"#define _(\w+)_POSN\b", header):
        register = max((r for r in registers if name.startswith(r + "_")), key=len, default=None)
        if register is not None:
            bits.add(name[len(register) + 1 :])
    assert {"TXREG", "RCREG", "PIR1", "PORTB", "CCPR1L", "TMR1H", "INTCON"} <= registers
    assert {"GIE", "RCIF", "TXIF", "OERR", "CREN"} <= bits
    return registers | bits


def _sfr_pattern() -> re.Pattern[str]:
    names = sorted(_sfr_names(), key=len, reverse=True)
    return re.compile(r"\b(?:" + "|".join(names) + r")\b|\bSFR_\w*|\bemu_sfr_\w+|pic16f877\.h")


def _code(path: Path) -> str:
    """C source without its comments (string literals kept)."""
    text = path.read_text()
    return re.sub(r"/\*.*?\*/|//[^\n]*", " ", text, flags=re.DOTALL)


def test_only_hal_names_special_function_registers() -> None:
    pattern = _sfr_pattern()
    hits = []
    for rel in NO_SFR_FILES:
        for number, line in enumerate(_code(REPO / rel).splitlines(), start=1):
            for match in pattern.finditer(line):
                hits.append(f"{rel}:{number}: {match.group(0)}")
    assert not hits, "register names outside firmware/hal.c: " + ", ".join(hits)
    # The scan does find registers where they are named.
    assert len(pattern.findall(_code(REPO / "firmware" / "hal.c"))) > 50


def test_every_firmware_source_is_checked() -> None:
    sources = {str(p.relative_to(REPO)) for p in (REPO / "firmware").glob("*.[ch]")}
    unchecked = sources - set(NO_SFR_FILES) - {"firmware/hal.c", "firmware/pic16f877.h"}
    assert not unchecked, f"firmware files not scanned for register names: {sorted(unchecked)}"


def test_firmware_with_its_locals_fits_in_368_bytes_on_an_8bit_target(tmp_path: Path) -> None:
    """Debian's sdcc has no PIC port, but its hc08 port is an 8-bit target that, like XC8 on a
    PIC16, places parameters and locals statically: its memory map is an upper bound that the
    gcc symbol sizes above leave out. `.ci/run` installs sdcc."""
    if shutil.which("sdcc") is None:
        pytest.skip("sdcc is not installed (apt-get install sdcc; .ci/run does)")
    sources = (*FIRMWARE_SOURCES, "firmware/tests/ram_map_main.c")
    include = ["-I" + str(REPO / d) for d in ("firmware", "protocol/c", "sim_mcu/csrc")]
    for source in sources:
        cmd = ["sdcc", "-mhc08", "--std-c99", "-c", *include, "-o", f"{tmp_path}/", str(REPO / source)]
        subprocess.run(cmd, check=True, capture_output=True)
    rels = [str(tmp_path / (Path(s).stem + ".rel")) for s in reversed(sources)]  # main first
    subprocess.run(["sdcc", "-mhc08", "-o", str(tmp_path / "fw.ihx"), *rels], check=True, capture_output=True)
    areas = {}
    for line in (tmp_path / "fw.map").read_text().splitlines():
        m = re.match(r"^(DSEG|OSEG|XSEG|BSEG)\s+\S+\s+\S+\s+=\s+(\d+)\. bytes", line)
        if m:
            areas[m.group(1)] = int(m.group(2))
    total = sum(areas.values())
    print(f"\nsdcc -mhc08 memory map: {areas}, {total} bytes of {GPR_BYTES}")
    assert "XSEG" in areas and total > 100, f"unexpected map: {areas}"
    assert total <= GPR_BYTES, f"{total} bytes of data, locals included, exceed {GPR_BYTES}: {areas}"
