"""bench/mutation/c.py's mutant generator, on small C snippets: what each operator makes, what it
leaves alone, and that ids are stable. Nothing is built or run here (`make mutation` does that)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation_c", REPO / "bench" / "mutation" / "c.py")
c = sys.modules["mutation_c"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(c)

SNIPPET = """\
/* a comment: a + b < 3 */
#include <stdint.h>
#define LIMIT (2 + 3)
#define STEP(x) \\
    ((x) << 1)

static struct {
    uint8_t buf[4];
    uint16_t n;
} s;

static const char *name = "a - b == 7";

static int16_t f(int16_t a, const uint8_t *p)
{
    uint8_t i;
    int16_t b = (int16_t)-a;

    if (a < 0x0Fu && p != 0) {
        s.n += 1;
    }
    while (s.n) {
        s.n--;
    }
    for (i = 0; i < 2u; i++) {
        s.buf[i] = (uint8_t)(*p & 0xFF);
    }
    switch (a) {
    case 1:
        return;
    default:
        break;
    }
    return b * 2;
}
"""


def mutants(text: str = SNIPPET) -> dict[str, c.Mutant]:
    return {m.id: m for m in c.mutants_of("x.c", text)}


def changed_lines(m: c.Mutant, text: str = SNIPPET) -> list[str]:
    """The lines of the mutated text that differ from the original's."""
    new = m.apply(text).splitlines()
    return [b for a, b in zip(text.splitlines(), new, strict=True) if a != b]


def test_ids_name_file_line_column_and_operator_and_are_stable():
    first, again = mutants(), mutants()
    assert list(first) == list(again)
    lines = SNIPPET.splitlines()
    for mid, m in first.items():
        file, line, col, operator = mid.split(":", 3)
        assert (file, operator) == ("x.c", m.operator)
        assert lines[int(line) - 1][int(col) - 1 :].startswith(m.original.splitlines()[0])


def test_operator_swaps_give_the_expected_text():
    m = mutants()
    assert changed_lines(m["x.c:19:11:swap:<="]) == ["    if (a <= 0x0Fu && p != 0) {"]
    assert changed_lines(m["x.c:19:11:swap:>="]) == ["    if (a >= 0x0Fu && p != 0) {"]
    assert changed_lines(m["x.c:19:19:swap:||"]) == ["    if (a < 0x0Fu || p != 0) {"]
    assert changed_lines(m["x.c:19:24:swap:=="]) == ["    if (a < 0x0Fu && p == 0) {"]
    assert changed_lines(m["x.c:20:13:swap:-="]) == ["        s.n -= 1;"]
    assert changed_lines(m["x.c:23:12:swap:++"]) == ["        s.n++;"]
    assert changed_lines(m["x.c:26:33:swap:|"]) == ["        s.buf[i] = (uint8_t)(*p | 0xFF);"]
    assert changed_lines(m["x.c:34:14:swap:/"]) == ["    return b / 2;"]


def test_unary_operators_and_pointer_declarators_are_not_swapped():
    def swapped(line: int) -> list[str]:
        return [m.original for m in mutants().values() if m.line == line and m.operator.startswith("swap")]

    assert swapped(14) == []  # const uint8_t *p: a declarator
    assert swapped(17) == []  # (int16_t)-a: a cast, then unary minus
    assert swapped(26) == ["&"]  # (*p & 0xFF): the dereference stays


def test_constants_move_by_one_written_the_same_way():
    m = mutants()
    assert m["x.c:19:13:const:+1"].mutated == "0x10u"
    assert m["x.c:19:13:const:-1"].mutated == "0x0Eu"
    assert m["x.c:19:27:const:+1"].mutated == "1"
    assert "x.c:19:27:const:-1" not in m  # 0 only goes up
    assert m["x.c:25:21:const:-1"].mutated == "1u"


def test_deleted_statements_and_return_values():
    m = mutants()
    assert changed_lines(m["x.c:20:9:delete"]) == ["        ;"]
    assert changed_lines(m["x.c:26:9:delete"]) == ["        ;"]
    assert changed_lines(m["x.c:30:9:delete"]) == ["        ;"]  # a bare return
    assert changed_lines(m["x.c:34:12:return:0"]) == ["    return 0;"]
    deleted = {m.line for m in m.values() if m.operator == "delete"}
    assert deleted == {20, 23, 26, 30}  # no declaration, break, struct member or file-scope name


def test_if_and_while_conditions_are_negated_but_not_for_or_switch():
    m = mutants()
    assert changed_lines(m["x.c:19:9:negate"]) == ["    if (!(a < 0x0Fu && p != 0)) {"]
    assert changed_lines(m["x.c:22:12:negate"]) == ["    while (!(s.n)) {"]
    assert {m.line for m in m.values() if m.operator == "negate"} == {19, 22}


def test_comments_strings_preprocessor_lines_and_array_sizes_are_left_alone():
    lines = {m.line for m in mutants().values()}
    assert not lines & {1, 2, 3, 4, 5, 12}  # comment, #include, #defines (a continued one too), string
    assert 8 not in lines  # uint8_t buf[4]


def test_every_mutant_of_the_firmware_changes_only_its_span():
    for file in c.FILES:
        text = (REPO / file).read_text()
        found = c.mutants_of(file, text)
        assert len({m.id for m in found}) == len(found) > 100
        for m in found:
            assert text[m.start : m.end] == m.original != m.mutated
            assert m.apply(text).startswith(text[: m.start])


def test_equivalents_are_read_from_a_table_or_a_list(tmp_path):
    md = tmp_path / "SURVIVORS_C.md"
    md.write_text(
        "| mutant | why no test can tell |\n|---|---|\n"
        "| `firmware/app.c:10:5:delete` | the value is written again before it is read |\n"
        "- `protocol/c/proto.c:3:4:return:0`: PROTO_NONE is 0\n"
        "| `firmware/app.c:11:5:delete` | |\n"
        "| `firmware/app.c:12:5:swap:\\|` | `a \\| b` is `a` here |\n"
    )
    assert c.equivalents(md) == {
        "firmware/app.c:10:5:delete": "the value is written again before it is read",
        "firmware/app.c:12:5:swap:|": "`a | b` is `a` here",
        "protocol/c/proto.c:3:4:return:0": "PROTO_NONE is 0",
    }
