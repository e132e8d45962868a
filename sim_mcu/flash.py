"""The emulator's flash slot: `make flash` writes an emulation image into it, the emulator
boots whatever is there.

A slot is a folder holding ``firmware.img`` (the image: the firmware linked with the
peripheral models, a shared library) and ``firmware.json`` (its size and SHA-256, written by
the programmer), so a truncated or overwritten image is refused instead of booted.

    python -m sim_mcu.flash build/firmware.img [--slot build/flash]
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import json
import os
import shutil
import struct
import sys
import tempfile
from pathlib import Path

from model.config_file import REPO_ROOT
from sim_mcu.mcu import ABI_VERSION, REQUIRED_SYMBOLS

DEFAULT_SLOT = REPO_ROOT / "build" / "flash"
IMAGE_NAME = "firmware.img"
META_NAME = "firmware.json"


class FlashError(Exception):
    """Nothing usable is flashed, or an image cannot be flashed."""


def _check_elf(path: Path, data: bytes) -> None:
    """Refuse what is not a whole 64-bit little-endian ELF shared object: loading a truncated
    library faults the loader instead of failing cleanly."""
    if len(data) < 64 or data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise FlashError(f"{path}: not an emulation image (not a 64-bit little-endian ELF file)")
    e_type = struct.unpack_from("<H", data, 16)[0]
    phoff, shoff = struct.unpack_from("<QQ", data, 32)
    phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", data, 54)
    if e_type != 3:  # ET_DYN
        raise FlashError(f"{path}: not an emulation image (not a shared object)")
    if phoff + phentsize * phnum > len(data) or shoff + shentsize * shnum > len(data):
        raise FlashError(f"{path}: image truncated ({len(data)} bytes)")
    for i in range(phnum):
        p_offset, _, _, p_filesz = struct.unpack_from("<QQQQ", data, phoff + i * phentsize + 8)
        if p_offset + p_filesz > len(data):
            raise FlashError(f"{path}: image truncated ({len(data)} bytes)")


def check_image(path: Path) -> None:
    """Raise FlashError unless path is an emulation image this emulator can boot."""
    if not path.is_file():
        raise FlashError(f"{path}: no such image (run `make firmware`)")
    _check_elf(path, path.read_bytes())
    # Load a private copy: a shared library stays mapped, and its state must not leak.
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / IMAGE_NAME
        shutil.copyfile(path, copy)
        try:
            lib = ctypes.CDLL(str(copy))
            abi = lib.emu_abi_version()
        except (OSError, AttributeError) as exc:
            raise FlashError(f"{path}: not an emulation image ({exc})") from None
        missing = [name for name in REQUIRED_SYMBOLS if not hasattr(lib, name)]
    if abi != ABI_VERSION:
        raise FlashError(f"{path}: image ABI {abi}, this emulator needs {ABI_VERSION}")
    if missing:
        raise FlashError(f"{path}: not an emulation image (missing {', '.join(missing)})")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def flash(image: Path, slot: Path = DEFAULT_SLOT) -> tuple[int, str]:
    """Write image into slot; returns (size in bytes, SHA-256)."""
    check_image(image)
    slot.mkdir(parents=True, exist_ok=True)
    data = image.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    # Write beside and rename, so an emulator booting meanwhile sees the old or the new image.
    tmp = slot / (IMAGE_NAME + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, slot / IMAGE_NAME)
    meta = {"size": len(data), "sha256": digest, "source": str(image)}
    (slot / META_NAME).write_text(json.dumps(meta, indent=1) + "\n")
    return len(data), digest


def flashed_image(slot: Path = DEFAULT_SLOT) -> Path:
    """The image in slot after checking it against what was flashed; raises FlashError."""
    image, meta_path = slot / IMAGE_NAME, slot / META_NAME
    if not image.is_file() or not meta_path.is_file():
        raise FlashError(f"nothing is flashed in {slot} (run `make flash`)")
    try:
        meta = json.loads(meta_path.read_text())
        size, digest = int(meta["size"]), str(meta["sha256"])
    except (ValueError, KeyError, TypeError):
        raise FlashError(f"{meta_path}: unreadable flash record (run `make flash` again)") from None
    if image.stat().st_size != size or sha256(image) != digest:
        raise FlashError(f"{image}: image does not match what was flashed (run `make flash` again)")
    check_image(image)
    return image


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_mcu.flash", description=__doc__.split("\n\n")[0])
    parser.add_argument("image", type=Path)
    parser.add_argument("--slot", type=Path, default=DEFAULT_SLOT, help="flash slot folder")
    args = parser.parse_args(argv)
    try:
        size, digest = flash(args.image, args.slot)
    except (FlashError, OSError) as exc:
        print(f"flash: {exc}", file=sys.stderr)
        return 2
    print(f"flashed {args.image} -> {args.slot / IMAGE_NAME}: {size} bytes, sha256 {digest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
