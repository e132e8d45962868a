"""Mutation testing of the firmware's C: firmware/app.c and protocol/c/proto.c.

    python bench/mutation/c.py --out runs/mutation [--jobs N] [--only FILE] [--limit N [--sample]]
    python bench/mutation/c.py --list [--only FILE]          # the mutants, nothing run
    python bench/mutation/c.py --out DIR --mutant ID ...     # re-run some mutants

Each mutant is one textual change to one of the two files: an operator swapped (+ -, * /,
relational, && ||, & | ^, << >>, += -=, &= |=, ++ --), an integer constant +1 or -1 (0 only to
1), an expression statement deleted (a `return X;` keeps compiling with X replaced by 0), or an
if/while condition negated. Comments, strings and preprocessor lines (macro bodies included)
are left alone, and so are array sizes in declarations. A mutant's id is FILE:LINE:COL:OPERATOR,
stable as long as the file does not change.

One mutant at a time (or --jobs of them), in build/mutation/run-PID/<mutant>/: the sources
copied, the change applied, built like the Makefile builds (warnings are errors: a mutant that
does not build is "invalid" and left out of the score), then run, stopping at the first that
fails:
  1. the C tests, without sanitizers: build/test_firmware's tests and the firmware fuzzer's fixed
     pass (`make ctest` runs both), and for proto.c also the codec fuzzer's fixed pass and every
     test of tests/test_protocol_c.py against the mutant's proto_tool (shared vectors, the Python
     codec as the reference);
  2. only when the C tests did not fail: the conformance suite against the mutant firmware on
     the emulator's lockstep clock, as tests/test_conformance.py runs the broken variants.
The Python-driven stages (the codec tests, the conformance suite) must fail twice to kill: see
confirmed().
A test that fails kills the mutant; one that outlives its timeout is killed and counts as a
"timeout". A mutant no test kills survives, unless bench/mutation/SURVIVORS_C.md names it with a
reason: then it is "equivalent". DIR/c.json has the counts per file (bench/mutation/table.py
prints them) and every survivor; the survivors' folders are kept. The unchanged sources go
through the same stages first, and must pass them all.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import inspect
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FILES = ("firmware/app.c", "protocol/c/proto.c")
GOAL = 0.90
WORK = REPO / "build" / "mutation"
SURVIVORS_MD = REPO / "bench" / "mutation" / "SURVIVORS_C.md"

# --- C lexing --------------------------------------------------------------------------------

_TOKEN = re.compile(
    r"(?P<ws>\s+)|(?P<comment>//[^\n]*|/\*.*?\*/)"
    r"|(?P<string>\"(?:\\.|[^\"\\\n])*\"|'(?:\\.|[^'\\\n])*')"
    r"|(?P<float>\d+\.\d*(?:[eE][+-]?\d+)?[fFlL]?|\d+[eE][+-]?\d+[fFlL]?)"
    r"|(?P<number>0[xX][0-9a-fA-F]+[uUlL]*|\d+[uUlL]*)"
    r"|(?P<ident>[A-Za-z_]\w*)"
    # longest first, so that `<<=` is never read as `<<` then `=`
    r"|(?P<punct><<=|>>=|\.\.\.|->|\+\+|--|<<|>>|&&|\|\||[-+*/%&|^<>=!]=|[-+*/%&|^<>=!~?:;,.#(){}\[\]])",
    re.S,
)
_DIRECTIVE = re.compile(r"#(?:\\\n|[^\n])*")  # a preprocessor line and its continuations


def _words(text: str) -> frozenset[str]:
    return frozenset(text.split())


KEYWORDS = _words(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool"
)
TYPE_WORDS = _words("bool char double float int long short signed unsigned void _Bool")
QUALIFIERS = _words("const static volatile extern register auto inline restrict struct union enum")


@dataclass(frozen=True)
class Token:
    kind: str  # ident, number, float, string, punct
    text: str
    start: int  # offsets into the file's text
    end: int
    line: int
    col: int


def lex(text: str) -> list[Token]:
    """The code tokens of a C file; comments and preprocessor lines are not code."""
    tokens: list[Token] = []
    pos, line, line_start = 0, 1, 0
    while pos < len(text):
        if text[pos] == "#" and not text[line_start:pos].strip():
            match = _DIRECTIVE.match(text, pos)
            kind = "directive"
        else:
            match = _TOKEN.match(text, pos)
            if match is None:
                raise ValueError(f"line {line}: cannot read {text[pos : pos + 20]!r}")
            kind = match.lastgroup
        if kind not in ("ws", "comment", "directive"):
            tokens.append(Token(kind, match.group(), pos, match.end(), line, pos - line_start + 1))
        newlines = match.group().count("\n")
        if newlines:
            line += newlines
            line_start = pos + match.group().rindex("\n") + 1
        pos = match.end()
    return tokens


def is_type(tok: Token) -> bool:
    """A type name: the project's types all end in _t, the rest are C's."""
    return tok.kind == "ident" and (tok.text in TYPE_WORDS or tok.text.endswith("_t"))


def matching(tokens: list[Token], i: int) -> int:
    """Index of the bracket that closes the one at i."""
    opening, closing = tokens[i].text, {"(": ")", "[": "]", "{": "}"}[tokens[i].text]
    depth = 0
    for j in range(i, len(tokens)):
        depth += (tokens[j].text == opening) - (tokens[j].text == closing)
        if depth == 0:
            return j
    raise ValueError(f"line {tokens[i].line}: unbalanced {opening!r}")


def opener(tokens: list[Token], i: int) -> int:
    """Index of the parenthesis that opens the one that closes at i."""
    depth = 0
    for j in range(i, -1, -1):
        depth += (tokens[j].text == ")") - (tokens[j].text == "(")
        if depth == 0:
            return j
    raise ValueError(f"line {tokens[i].line}: unbalanced ')'")


def ends_operand(tokens: list[Token], i: int) -> bool:
    """Whether tokens[i] ends an operand, which makes the next + - * & a binary operator
    (after a cast's parenthesis or a type name they are unary, or a pointer declarator)."""
    tok = tokens[i]
    if tok.kind == "number" or tok.text == "]":
        return True
    if tok.kind == "ident":
        return tok.text not in KEYWORDS and not is_type(tok)
    if tok.text == ")":
        inside = tokens[opener(tokens, i) + 1 : i]
        is_cast = bool(inside) and all(is_type(t) or t.text in QUALIFIERS or t.text == "*" for t in inside)
        return not is_cast
    return False


# --- mutants ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Mutant:
    file: str
    line: int
    col: int
    operator: str
    start: int  # the span of the file's text that is replaced
    end: int
    original: str
    mutated: str

    @property
    def id(self) -> str:
        return f"{self.file}:{self.line}:{self.col}:{self.operator}"

    def apply(self, text: str) -> str:
        return text[: self.start] + self.mutated + text[self.end :]


# Each operator and what it becomes. Relational operators get their boundary shift and their
# negation; the ones marked binary-only are also unary (or a pointer) in C.
SWAPS = {
    "+": ("-",),
    "-": ("+",),
    "*": ("/",),
    "/": ("*",),
    "<": ("<=", ">="),
    "<=": ("<", ">"),
    ">": (">=", "<="),
    ">=": (">", "<"),
    "==": ("!=",),
    "!=": ("==",),
    "&&": ("||",),
    "||": ("&&",),
    "&": ("|",),
    "|": ("&",),
    "^": ("|",),
    "<<": (">>",),
    ">>": ("<<",),
    "+=": ("-=",),
    "-=": ("+=",),
    "&=": ("|=",),
    "|=": ("&=",),
    "++": ("--",),
    "--": ("++",),
}
BINARY_ONLY = _words("+ - * &")
_INTEGER = re.compile(r"(?:(0[xX])([0-9a-fA-F]+)|([1-9]\d*|0))([uUlL]*)")


def _at(
    file: str, tok: Token, operator: str, end: Token | None = None, mutated: str = "", text: str = ""
) -> Mutant:
    last = end or tok
    return Mutant(file, tok.line, tok.col, operator, tok.start, last.end, text or tok.text, mutated)


def swap_mutants(file: str, tokens: list[Token]) -> Iterator[Mutant]:
    for i, tok in enumerate(tokens):
        if tok.kind != "punct" or tok.text not in SWAPS:
            continue
        if tok.text in BINARY_ONLY and not (i > 0 and ends_operand(tokens, i - 1)):
            continue
        for new in SWAPS[tok.text]:
            yield _at(file, tok, f"swap:{new}", mutated=new)


def _plus(literal: str, delta: int) -> str | None:
    """The literal with delta added, written the same way (base, case, width, suffix)."""
    m = _INTEGER.fullmatch(literal)
    if m is None:  # octal: none in these files, and easy to get wrong
        return None
    prefix, hex_digits, dec_digits, suffix = m.groups()
    value = int(hex_digits, 16) if prefix else int(dec_digits)
    if value + delta < 0:
        return None
    if prefix:
        digits = f"{value + delta:0{len(hex_digits)}x}"
        return prefix + (digits.upper() if hex_digits != hex_digits.lower() else digits) + suffix
    return f"{value + delta}{suffix}"


def in_array_size(tokens: list[Token], i: int) -> bool:
    """Whether tokens[i] is inside the brackets of an array declarator (`uint8_t buf[3]`):
    a size change there does not compile or means nothing."""
    depth = 0  # brackets closed between tokens[i] and tokens[j]
    for j in range(i - 1, 1, -1):
        text = tokens[j].text
        if text in ("]", ")"):
            depth += 1
        elif text in ("[", "(") and depth:
            depth -= 1
        elif text == "[":  # the one tokens[i] is in: a declarator has a type or * before its name
            return tokens[j - 1].kind == "ident" and (is_type(tokens[j - 2]) or tokens[j - 2].text == "*")
        elif text in (";", "{", "}"):
            return False
    return False


def constant_mutants(file: str, tokens: list[Token]) -> Iterator[Mutant]:
    for i, tok in enumerate(tokens):
        if tok.kind != "number" or in_array_size(tokens, i):
            continue
        for delta, operator in ((1, "const:+1"), (-1, "const:-1")):
            new = _plus(tok.text, delta)
            if new is not None:
                yield _at(file, tok, operator, mutated=new)


def _statement_end(tokens: list[Token], i: int) -> int:
    """Index of the `;` that ends the statement starting at i (brackets skipped)."""
    j = i
    while tokens[j].text != ";":
        j = matching(tokens, j) + 1 if tokens[j].text in "([{" else j + 1
    return j


def _is_zero(tokens: list[Token]) -> bool:
    return len(tokens) == 1 and tokens[0].kind == "number" and _plus(tokens[0].text, 0) in ("0", "0u", "0U")


def _statement(file: str, tokens: list[Token], i: int, j: int, text: str) -> Iterator[Mutant]:
    """Mutants of the statement tokens[i..j] (j its `;`)."""
    first = tokens[i]
    span = text[first.start : tokens[j].end]
    if first.text == "return":
        value = tokens[i + 1 : j]
        if not value:
            yield _at(file, first, "delete", tokens[j], ";", span)
        elif not _is_zero(value):
            expr = text[value[0].start : value[-1].end]
            yield _at(file, value[0], "return:0", value[-1], "0", expr)
    elif i < j and first.text not in KEYWORDS and not is_type(first):
        yield _at(file, first, "delete", tokens[j], ";", span)


def statement_mutants(file: str, tokens: list[Token], text: str) -> Iterator[Mutant]:
    """Deleted statements and negated conditions, in function bodies only (a struct's or an
    initializer's braces hold no statements)."""
    blocks: list[bool] = []  # per open brace: does it hold statements?
    i = 0
    while i < len(tokens):
        tok, prev = tokens[i], tokens[i - 1] if i else None
        if tok.text == "{":
            after = prev is not None and prev.text in (")", "else", "do", "{", "}", ";", ":")
            blocks.append(after and (prev.text == ")" or bool(blocks and blocks[-1])))
            i += 1
        elif tok.text == "}":
            blocks.pop()
            i += 1
        elif not (blocks and blocks[-1]):
            i += 1
        elif tok.text in ("if", "while", "for", "switch"):
            close = matching(tokens, i + 1)
            if tok.text in ("if", "while") and close > i + 2:
                cond = text[tokens[i + 2].start : tokens[close - 1].end]
                yield _at(file, tokens[i + 2], "negate", tokens[close - 1], f"!({cond})", cond)
            i = close + 1
        elif tok.text in ("else", "do"):
            i += 1
        elif tok.text in ("case", "default"):
            while tokens[i].text != ":":
                i += 1
            i += 1
        else:
            j = _statement_end(tokens, i)
            yield from _statement(file, tokens, i, j, text)
            i = j + 1


def mutants_of(file: str, text: str) -> list[Mutant]:
    """Every mutant of one C file, in the order of the text."""
    tokens = lex(text)
    found = [
        *swap_mutants(file, tokens),
        *constant_mutants(file, tokens),
        *statement_mutants(file, tokens, text),
    ]
    found.sort(key=lambda m: (m.start, m.end, m.operator))
    ids = [m.id for m in found]
    assert len(set(ids)) == len(ids), "two mutants share an id"
    return found


def all_mutants(files: tuple[str, ...]) -> list[Mutant]:
    return [m for f in files for m in mutants_of(f, (REPO / f).read_text())]


def pick(mutants: list[Mutant], limit: int | None, spread: bool) -> list[Mutant]:
    """At most limit mutants per file: the first ones, or (spread) evenly over the file."""
    if limit is None:
        return mutants
    chosen = []
    for f in dict.fromkeys(m.file for m in mutants):
        mine = [m for m in mutants if m.file == f]
        step = max(1, len(mine) // limit) if spread else 1
        chosen += mine[::step][:limit]
    return chosen


def equivalents(path: Path = SURVIVORS_MD) -> dict[str, str]:
    """The mutants SURVIVORS_C.md declares equivalent: {id: reason}, from each table row or list
    item that holds a backquoted id and a reason after it."""
    found = {}
    if not path.exists():
        return found
    for line in path.read_text().splitlines():
        m = re.match(r"\s*(?:[-*]|\|)\s*`([^`]+:\d+:\d+:[^`]+)`\s*[|:—-]*\s*(.*?)\s*\|?\s*$", line)
        if m and m.group(2):  # a table cell writes | as \|
            found[m.group(1).replace("\\|", "|")] = m.group(2).replace("\\|", "|")
    return found


# --- building --------------------------------------------------------------------------------

CC = os.environ.get("CC", "gcc")
CSTD = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
TEST_FLAGS = [*CSTD, "-O1"]  # the C tests, without sanitizers: fast
IMAGE_FLAGS = [*CSTD, "-O2", "-fPIC"]  # the emulation image, as the Makefile builds it
FW_SOURCES = ("firmware/app.c", "firmware/hal.c", "firmware/ring.c", "protocol/c/proto.c")
EMU_SOURCES = tuple(sorted(str(p.relative_to(REPO)) for p in (REPO / "sim_mcu" / "csrc").glob("*.c")))
HEADERS = (*sorted(str(p.relative_to(REPO)) for p in (REPO / "firmware").glob("*.h")), "protocol/c/proto.h")
# Each test program: its own source and the firmware sources it links.
PROGRAMS = {
    "test_firmware": ("firmware/tests/test_firmware.c", FW_SOURCES + EMU_SOURCES),
    "fuzz_firmware": ("firmware/tests/fuzz_firmware.c", FW_SOURCES + EMU_SOURCES),
    "proto_fuzz": ("protocol/c/tests/fuzz.c", ("protocol/c/proto.c",)),
    "proto_tool": ("protocol/c/tests/proto_tool.c", ("protocol/c/proto.c",)),
}
# The C tests of a mutant of each file, cheapest first, with the arguments `make ctest` gives.
C_TESTS = {
    "firmware/app.c": (("test_firmware",), ("fuzz_firmware", "300", "1")),
    "protocol/c/proto.c": (("test_firmware",), ("fuzz_firmware", "300", "1"), ("proto_fuzz", "100000", "1")),
}
C_TIMEOUT_S = 30  # each C test program; they take well under a second
VECTORS_TIMEOUT_S = 90  # tests/test_protocol_c.py against one proto_tool: about 4 s
START_TIMEOUT_S = 30  # the emulator's READY
SUITE_TIMEOUT_S = 150  # the conformance suite: about 8 s


class BuildFailed(Exception):
    pass


def _cc(args: list[str]) -> None:
    res = subprocess.run([CC, *args], cwd=REPO, capture_output=True, text=True)
    if res.returncode != 0:
        raise BuildFailed(res.stderr.strip() or f"{CC} exited with {res.returncode}")


def copy_sources(to: Path) -> None:
    """The firmware's sources and headers, flat, as firmware/tests/variants.py writes them."""
    to.mkdir(parents=True, exist_ok=True)
    for rel in (*FW_SOURCES, *HEADERS):
        shutil.copyfile(REPO / rel, to / Path(rel).name)


def programs(file: str) -> list[str]:
    """The test programs a mutant of file needs: its C tests, and for the codec proto_tool."""
    return [run[0] for run in C_TESTS[file]] + (["proto_tool"] if file == "protocol/c/proto.c" else [])


@dataclass(frozen=True)
class Base:
    """Objects of everything a mutant leaves alone, built once per run: each mutant then
    compiles one file and links."""

    dir: Path

    def obj(self, rel: str, flavour: str) -> Path:
        return self.dir / flavour / (Path(rel).stem + ".o")

    @property
    def src(self) -> Path:
        return self.dir / "src"


def compile_c(src: Path, out: Path, flags: list[str], include: Path) -> Path:
    _cc([*flags, f"-I{include}", "-Isim_mcu/csrc", "-c", "-o", str(out), str(src)])
    return out


def build_base(work: Path) -> Base:
    base = Base(work / "base")
    copy_sources(base.src)
    for flavour, flags in (("test", TEST_FLAGS), ("image", IMAGE_FLAGS)):
        (base.dir / flavour).mkdir(parents=True, exist_ok=True)
        for rel in FW_SOURCES:
            compile_c(base.src / Path(rel).name, base.obj(rel, flavour), flags, base.src)
        for rel in EMU_SOURCES:
            compile_c(REPO / rel, base.obj(rel, flavour), flags, base.src)
    for source, _ in PROGRAMS.values():
        compile_c(REPO / source, base.obj(source, "test"), TEST_FLAGS, base.src)
    return base


def build(base: Base, file: str, out: Path) -> None:
    """out/NAME for each test program and out/firmware.img, with out's copy of file; raises
    BuildFailed."""
    src = out / Path(file).name
    mine = {
        flavour: compile_c(src, out / f"{src.stem}-{flavour}.o", flags, out)
        for flavour, flags in (("test", TEST_FLAGS), ("image", IMAGE_FLAGS))
    }

    def objects(flavour: str, sources: tuple[str, ...]) -> list[str]:
        return [str(mine[flavour] if rel == file else base.obj(rel, flavour)) for rel in sources]

    for name in programs(file):
        source, sources = PROGRAMS[name]
        _cc(
            [
                *TEST_FLAGS,
                "-o",
                str(out / name),
                str(base.obj(source, "test")),
                *objects("test", sources),
                "-lm",
            ]
        )
    _cc(
        [
            *IMAGE_FLAGS,
            "-shared",
            "-o",
            str(out / "firmware.img"),
            *objects("image", FW_SOURCES + EMU_SOURCES),
        ]
    )


# --- running ---------------------------------------------------------------------------------


def run_c_test(out: Path, args: tuple[str, ...]) -> str | None:
    """ "killed" or "timeout" when the test program fails or hangs, None when it passes."""
    try:
        res = subprocess.run(
            [str(out / args[0]), *args[1:]],
            cwd=out,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=C_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return "timeout"
    return None if res.returncode == 0 else "killed"


@cache
def protocol_c_tests():
    """tests/test_protocol_c.py as a module. Its tests take the proto_tool under test as their
    first argument, so they run here against a mutant's, unchanged; under pytest its fixture would
    build and use build/proto_tool. Hypothesis runs derandomized (the same examples for every
    mutant) and without shrinking (a failure is all that matters here)."""
    from hypothesis import HealthCheck, Phase, Verbosity, settings

    settings.register_profile(
        "mutation",
        derandomize=True,
        database=None,
        deadline=None,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=list(HealthCheck),
        verbosity=Verbosity.quiet,
    )
    settings.load_profile("mutation")  # before the import: the tests' @settings inherit it
    spec = importlib.util.spec_from_file_location("test_protocol_c", REPO / "tests" / "test_protocol_c.py")
    module = sys.modules["test_protocol_c"] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_calls(module) -> Iterator[tuple]:
    """(test function, its keyword arguments) for each test and parameter of a module's tests,
    as pytest would collect them (one parametrize argument per test, as there)."""
    for name, fn in vars(module).items():
        if not (name.startswith("test_") and inspect.isfunction(fn)):
            continue
        marks = [m for m in getattr(fn, "pytestmark", []) if m.name == "parametrize"]
        if not marks:
            yield fn, {}
            continue
        (mark,) = marks
        argname, values = mark.args
        for value in values:
            yield fn, {argname: value}


def run_vectors(out: Path) -> tuple[str, str] | None:
    """tests/test_protocol_c.py's tests against out/proto_tool: (status, the failed test) when
    one fails or hangs, None when all pass. The failure goes into out/test_protocol_c.log."""
    module = protocol_c_tests()
    tool = module.ProtoTool(out / "proto_tool")
    proc = tool._proc  # the test's client keeps its process private; a hang needs it killed
    hung = threading.Event()
    timer = threading.Timer(VECTORS_TIMEOUT_S, lambda: (hung.set(), proc.kill()))
    timer.start()
    try:
        for fn, kwargs in test_calls(module):
            fn(tool, **kwargs)
        return None
    except Exception:
        (out / "test_protocol_c.log").write_text(f"{fn.__name__} {kwargs}\n{traceback.format_exc()}")
        return ("timeout" if hung.is_set() else "killed"), f"test_protocol_c: {fn.__name__}"
    finally:
        timer.cancel()
        proc.kill()
        proc.wait()


def stop(proc: subprocess.Popen) -> None:
    """SIGINT (the emulator's clean exit), then SIGKILL if it takes longer than 20 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextmanager
def emulator(slot: Path, out: Path) -> Iterator[tuple[subprocess.Popen, str]]:
    """`python -m sim_mcu` on slot with the lockstep clock, its link out/robot, as
    tests/test_conformance.py starts it, and how it started: "ready", "exited" (a mutant can
    crash it while it boots) or "hung" (no READY in START_TIMEOUT_S). Always stopped."""
    from sim_mcu.with_host import die_with_parent

    cmd = [sys.executable, "-m", "sim_mcu", "--link", str(out / "robot"), "--eeprom", str(out / "eeprom.bin")]
    cmd += ["--clock", "lockstep", "--slot", str(slot)]
    with open(out / "emulator.log", "w") as log:
        proc = subprocess.Popen(
            cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=log, text=True, preexec_fn=die_with_parent
        )
    try:
        readable, _, _ = select.select([proc.stdout], [], [], START_TIMEOUT_S)
        if not readable:
            yield proc, "hung"
        else:
            yield proc, "ready" if proc.stdout.readline().startswith("READY") else "exited"
    finally:
        stop(proc)
        proc.stdout.close()


def suite_checks() -> list[str]:
    """Every check but sample_period, which times the SAMPLEs on the host's clock: on a busy
    machine it measures the machine (tests/test_conformance.py leaves it out for the variants)."""
    from protocol.conformance import NAMES

    return [name for name in NAMES if name != "sample_period"]


def flash(out: Path) -> Path:
    """out/firmware.img written into the flash slot out/slot, as `make variants` does."""
    slot = out / "slot"
    cmd = [sys.executable, "-m", "sim_mcu.flash", str(out / "firmware.img"), "--slot", str(slot)]
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True)
    return slot


def run_suite(out: Path, slot: Path) -> tuple[str, str] | None:
    """The conformance suite against the image in slot on a fresh emulator: (status, stage)
    when a check fails or the emulator or the suite fails or hangs, None when all pass."""
    with emulator(slot, out) as (proc, state):
        if state != "ready":
            return ("timeout" if state == "hung" else "killed"), f"conformance: emulator {state}"
        cmd = [sys.executable, "-m", "protocol.conformance", "--port", str(out / "robot")]
        cmd += ["--reset-pid", str(proc.pid), "--only", ",".join(suite_checks())]
        try:
            res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=SUITE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            return "timeout", "conformance"
    (out / "conformance.log").write_text(res.stdout + res.stderr)
    failed = [line.split()[1] for line in res.stdout.splitlines() if line.startswith("FAIL ")]
    return ("killed", f"conformance: {','.join(failed) or res.returncode}") if res.returncode else None


def confirmed(out: Path, stage: Callable[[], tuple[str, str] | None]) -> tuple[str, str] | None:
    """stage()'s failure if it fails a second time too, else None. The two stages that run in
    Python on the wall clock (the codec tests and the conformance suite) have each failed once
    on an unchanged program, on a machine loaded with other work (for the conformance suite: an
    unanswered lockstep stream follows the wall clock), and such a miss must not count as a kill."""
    first = stage()
    if first is None:
        return None
    again = stage()
    if again is None:
        print(
            f"c.py: note: {out.name}: {first[1]} failed once, then passed: not a kill",
            file=sys.stderr,
            flush=True,
        )
    return again


def evaluate(base: Base, file: str, out: Path) -> tuple[str, str]:
    """(status, the stage that decided it) for the sources in out, file being the changed one:
    "invalid", "killed", "timeout" or "survived"; the cheap C tests first."""
    try:
        build(base, file, out)
    except BuildFailed:
        return "invalid", "build"
    for args in C_TESTS[file]:
        status = run_c_test(out, args)
        if status:
            return status, args[0]
    if file == "protocol/c/proto.c":
        failed = confirmed(out, lambda: run_vectors(out))
        if failed:
            return failed
    slot = flash(out)
    return confirmed(out, lambda: run_suite(out, slot)) or ("survived", "")


def mutant_dir(m: Mutant) -> str:
    """A folder name per mutant: readable, and unique through a hash of the id."""
    return f"{Path(m.file).stem}-{m.line}-{hashlib.sha1(m.id.encode()).hexdigest()[:10]}"


def run_mutant(base: Base, m: Mutant, work: Path) -> tuple[str, str, str]:
    """(id, status, stage); a survivor's folder is kept for a look, the others are removed."""
    out = work / mutant_dir(m)
    if out.exists():
        shutil.rmtree(out)
    copy_sources(out)
    target = out / Path(m.file).name
    target.write_text(m.apply(target.read_text()))
    status, stage = evaluate(base, m.file, out)
    if status != "survived":
        shutil.rmtree(out)
    return m.id, status, stage


def check_baseline(base: Base, work: Path) -> str | None:
    """Why the unchanged sources fail a stage (then no mutant can be judged), or None. The
    codec's stages are all the firmware's and more."""
    out = work / "baseline"
    if out.exists():
        shutil.rmtree(out)
    copy_sources(out)
    status, stage = evaluate(base, "protocol/c/proto.c", out)
    return None if status == "survived" else f"the unchanged sources: {status} by {stage} (see {out})"


def run_all(base: Base, mutants: list[Mutant], work: Path, jobs: int) -> dict[str, tuple[str, str]]:
    """{id: (status, stage)}, printing each as it ends."""
    results = {}
    started = time.monotonic()

    def report(done: int, mid: str, status: str, stage: str) -> None:
        results[mid] = (status, stage)
        print(
            f"{done:4d}/{len(mutants)} {time.monotonic() - started:7.0f} s  {status:9} {stage:15} {mid}",
            flush=True,
        )

    if jobs == 1:
        for done, m in enumerate(mutants, 1):
            report(done, *run_mutant(base, m, work))
        return results
    with ProcessPoolExecutor(jobs) as pool:
        futures = [pool.submit(run_mutant, base, m, work) for m in mutants]
        for done, future in enumerate(futures, 1):
            report(done, *future.result())
    return results


def summary(
    files: list[str], mutants: list[Mutant], results: dict[str, tuple[str, str]], equivalent: dict[str, str]
) -> dict:
    """c.json: counts per file (invalid mutants apart) and the survivors."""
    rows, invalid, survivors = [], {}, []
    for f in files:
        mine = [m for m in mutants if m.file == f]
        counts = dict.fromkeys(("killed", "equivalent", "survived", "timeout"), 0)
        invalid[f] = 0
        for m in mine:
            status = results[m.id][0]
            if status == "invalid":
                invalid[f] += 1
                continue
            if status == "survived" and m.id in equivalent:
                status = "equivalent"
            counts[status] += 1
            if status in ("survived", "equivalent"):
                survivors.append(
                    {
                        "id": m.id,
                        "file": m.file,
                        "line": m.line,
                        "original": m.original,
                        "mutated": m.mutated,
                        "status": status,
                    }
                )
        rows.append({"file": f, "mutants": len(mine) - invalid[f], **counts})
    return {"tool": "c", "goal": GOAL, "files": rows, "invalid": invalid, "survivors": survivors}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python bench/mutation/c.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="folder for c.json")
    ap.add_argument("--jobs", type=int, default=1, help="mutants at once (default 1; each takes a core)")
    ap.add_argument("--only", choices=FILES, help="one of the two files")
    ap.add_argument("--limit", type=int, help="at most this many mutants per file")
    ap.add_argument(
        "--sample", action="store_true", help="with --limit: spread over the file, not the first ones"
    )
    ap.add_argument("--list", action="store_true", help="print the mutants and run nothing")
    ap.add_argument(
        "--mutant", action="append", default=[], metavar="ID", help="run this mutant (repeatable)"
    )
    return ap


def select_mutants(args: argparse.Namespace) -> list[Mutant]:
    mutants = all_mutants((args.only,) if args.only else FILES)
    if not args.mutant:
        return pick(mutants, args.limit, args.sample)
    by_id = {m.id: m for m in mutants}
    unknown = [mid for mid in args.mutant if mid not in by_id]
    if unknown:
        raise SystemExit(f"c.py: no such mutant: {', '.join(unknown)} (--list names them)")
    return [by_id[mid] for mid in args.mutant]


def tidy(work: Path) -> None:
    """Remove a run's folder but for the survivors' sources."""
    shutil.rmtree(work / "base")
    shutil.rmtree(work / "baseline")
    if not any(work.iterdir()):
        work.rmdir()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    mutants = select_mutants(args)
    if args.list:
        for m in mutants:
            print(f"{m.id}\t{m.original!r} -> {m.mutated!r}")
        return 0
    if args.out is None or args.jobs < 1:
        print("c.py: --out DIR is needed (and --jobs at least 1)", file=sys.stderr)
        return 2
    started = time.monotonic()
    # A folder per run, so that runs at the same time do not share objects.
    work = WORK / f"run-{os.getpid()}"
    base = build_base(work)
    failure = check_baseline(base, work)
    if failure:
        print(f"c.py: {failure}", file=sys.stderr)
        return 2
    results = run_all(base, mutants, work, args.jobs)
    tidy(work)
    equivalent = equivalents()
    files = list(dict.fromkeys(m.file for m in mutants))
    result = summary(files, mutants, results, equivalent)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "c.json").write_text(json.dumps(result, indent=1) + "\n")
    for mid in sorted(
        set(equivalent) - {s["id"] for s in result["survivors"] if s["status"] == "equivalent"}
    ):
        if mid in results:
            print(f"note: {mid} is listed as equivalent but was {results[mid][0]}")
    print(f"c.py: {len(mutants)} mutants in {time.monotonic() - started:.0f} s; {args.out / 'c.json'}")
    if work.exists():
        print(f"c.py: the survivors' sources are in {work}")
    return 0


if __name__ == "__main__":
    # Run as a script, this folder comes first on sys.path, where py.py would shadow the `py`
    # module that pytest (imported with tests/test_protocol_c.py) needs.
    sys.path[0] = str(REPO)
    sys.exit(main())
