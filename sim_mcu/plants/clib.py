"""The plants' C parts (csrc/, built by `make firmware` into build/): loaded and checked one
way for both plants, and the arrays of doubles they are handed."""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path


def load(path: Path, abi_function: str, abi_version: int) -> ctypes.CDLL:
    """The library at path, checked against the ABI its Python side was written for: a missing or
    stale file is an error that names it and the command that builds it."""
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: build it with `make firmware`")
    lib = ctypes.CDLL(str(path))
    found = getattr(lib, abi_function)()
    if found != abi_version:
        raise OSError(f"{path}: ABI {found}, this plant needs {abi_version}: run `make firmware`")
    return lib


def doubles(values: Sequence[float]) -> ctypes.Array:
    """values as a C array of doubles, of one element at least so that an empty one has an address;
    whoever hands it to C keeps it alive as long as C points into it."""
    return (ctypes.c_double * max(1, len(values)))(*values)
