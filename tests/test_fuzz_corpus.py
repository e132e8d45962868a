"""The firmware fuzzer's seed corpus (firmware/tests/corpus/) is what fuzz_corpus.py makes of the
shared vectors today: after a changed vector, `.venv/bin/python firmware/tests/fuzz_corpus.py`."""

from __future__ import annotations

import importlib.util

from simhost import REPO

CORPUS = REPO / "firmware" / "tests" / "corpus"


def _generator():
    spec = importlib.util.spec_from_file_location(
        "fuzz_corpus", REPO / "firmware" / "tests" / "fuzz_corpus.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_seed_corpus_in_the_repository_is_the_generated_one():
    seeds = _generator().seeds()
    on_disk = {p.name: p.read_bytes() for p in CORPUS.glob("seed-*")}
    assert on_disk == seeds


def test_every_seed_is_a_whole_list_of_pieces():
    for name, data in _generator().seeds().items():
        at = 0
        while at < len(data):
            at += 1 + (data[at] & 0x3F)
        assert at == len(data), name
