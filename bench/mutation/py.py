"""make mutation's Python half: mutmut over the codec and the control laws, scored per file.

    python bench/mutation/py.py --out runs/mutation [--max-children 2] [--resume]

Runs `mutmut run` (configured in pyproject.toml's [tool.mutmut]: which files, which tests) from a
fresh mutants/ directory (--resume keeps mutmut's cache of earlier verdicts), reads every
mutant's status from `mutmut results --all true`, and writes OUT/py.json in the schema that
bench/mutation/table.py prints. A mutant no test covers counts as survived. A survivor that
bench/mutation/SURVIVORS_PY.md lists under "## Equivalent", as a line
"- `mutant name` `code`: reason", counts as equivalent when `code` is in the mutated line that
`mutmut show` prints for it (mutant names are numbered within a function, so an edit of the
function can give the name to another mutant); an entry whose mutant was killed, that names no
mutant of this run or whose code no longer matches is reported and ignored.
Exit 0 when the results were written (table.py judges the goal), 1 when mutmut failed.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MUTMUT = Path(sys.executable).with_name("mutmut")
SURVIVORS_MD = Path(__file__).with_name("SURVIVORS_PY.md")
GOAL = 0.85
MAX_CHILDREN = 2  # the machine's 2 cores are shared with other work

# The files mutated and the group each one's score is totalled in; pyproject.toml's only_mutate
# names the same files.
FILES = {
    "protocol/codec.py": "codec",
    "protocol/messages.py": "codec",
    "protocol/link.py": "codec",
    "host/control/kinematic.py": "laws",
    "host/control/neuron.py": "laws",
    "host/control/actuator.py": "laws",
    "host/control/odometry.py": "laws",
    "host/control/baselines.py": "laws",
    "host/control/mlp.py": "laws",
    "host/control/neuron_actuator.py": "laws",
}
GROUP_NAMES = {"codec": "total: codec (protocol/*)", "laws": "total: laws (host/control/*)"}
KILLED = {"killed", "caught by type check"}
# mutmut's "segfault" is exit -9/-11: the worker was killed, which its CPU-time limit does too.
TIMEOUT = {"timeout", "segfault"}
_RESULT_LINE = re.compile(r"^\s*(\S+__mutmut_\d+): (.+)$")
_ENTRY_LINE = re.compile(r"^- `([^`]+)` `([^`]+)`: (.*\S)\s*$")


def module_file(mutant: str) -> str:
    """The source file of a mutant name such as protocol.codec.xǁDecoderǁfeed__mutmut_3."""
    dotted = mutant.rsplit("__mutmut_", 1)[0]
    for path in FILES:
        module = path.removesuffix(".py").replace("/", ".")
        if dotted.startswith(module + "."):
            return path
    raise ValueError(f"mutant {mutant!r} is in none of {sorted(FILES)}")


def parse_results(text: str) -> dict[str, str]:
    """{mutant name: status} from `mutmut results --all true`."""
    statuses = {}
    for line in text.splitlines():
        match = _RESULT_LINE.match(line)
        if match:
            statuses[match.group(1)] = match.group(2).strip()
    return statuses


def parse_equivalent(text: str) -> dict[str, str]:
    """{mutant name: its code} from the "- `name` `code`: reason" lines of SURVIVORS_PY.md's
    "## Equivalent" section (its other sections explain survivors that are not equivalent)."""
    found, inside = {}, False
    for line in text.splitlines():
        if line.startswith("## "):
            inside = line.strip() == "## Equivalent"
        elif inside and (match := _ENTRY_LINE.match(line)):
            found[match.group(1)] = match.group(2)
    return found


def shows(name: str, code: str) -> bool:
    """Whether `mutmut show name` has code in one of its mutated (+) lines."""
    diff = subprocess.run([str(MUTMUT), "show", name], cwd=REPO, capture_output=True, text=True).stdout
    return any(
        line.startswith("+") and not line.startswith("+++") and code in line for line in diff.splitlines()
    )


def tally(
    statuses: dict[str, str], equivalent: dict[str, str], confirm=shows
) -> tuple[list[dict], list[dict], list[str]]:
    """(rows per file then per group, survivors, notes on SURVIVORS_PY.md entries that do not apply);
    confirm(name, code) tells whether an entry still names the mutant it was written for."""
    empty = {"mutants": 0, "killed": 0, "equivalent": 0, "survived": 0, "timeout": 0}
    rows = {path: {"file": path, **empty} for path in FILES}
    survivors, notes = [], []
    for name, status in sorted(statuses.items()):
        row = rows[module_file(name)]
        row["mutants"] += 1
        if status in KILLED:
            row["killed"] += 1
        elif status in TIMEOUT:
            row["timeout"] += 1
        elif name in equivalent and confirm(name, equivalent[name]):
            row["equivalent"] += 1
            survivors.append({"id": name, "file": row["file"], "status": "equivalent"})
        else:  # survived, no tests, suspicious, not checked, ...
            if name in equivalent:
                notes.append(f"SURVIVORS_PY.md: {name} is not `{equivalent[name]}` any more")
            row["survived"] += 1
            survivors.append({"id": name, "file": row["file"], "status": status})
    for name in sorted(equivalent):
        if name not in statuses:
            notes.append(f"SURVIVORS_PY.md: {name} is not a mutant of this run")
        elif statuses[name] in KILLED | TIMEOUT:
            notes.append(f"SURVIVORS_PY.md: {name} is listed as equivalent but was {statuses[name]}")
    totals = {group: {"file": label, **empty} for group, label in GROUP_NAMES.items()}
    for path, row in rows.items():
        for key in empty:
            totals[FILES[path]][key] += row[key]
    return [*rows.values(), *totals.values()], survivors, notes


def run_mutmut(max_children: int, resume: bool) -> int:
    if not resume:
        shutil.rmtree(REPO / "mutants", ignore_errors=True)
    cmd = [str(MUTMUT), "run", "--max-children", str(max_children)]
    print("$", " ".join(cmd[1:]), flush=True)
    # mutmut redraws a progress line hundreds of times; keep its output out of the terminal.
    log = REPO / "mutants.log"
    with log.open("w") as out:
        code = subprocess.run(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT).returncode
    (REPO / "mutants").mkdir(exist_ok=True)
    shutil.move(log, REPO / "mutants" / "run.log")
    return code


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for py.json")
    parser.add_argument("--max-children", type=int, default=MAX_CHILDREN, help="mutmut workers (at most 2)")
    parser.add_argument("--resume", action="store_true", help="keep mutants/ and mutmut's earlier verdicts")
    parser.add_argument("--no-run", action="store_true", help="only collect the results of the last run")
    args = parser.parse_args(argv)
    if not 1 <= args.max_children <= MAX_CHILDREN:
        parser.error(f"--max-children must be 1..{MAX_CHILDREN}, got {args.max_children}")

    start = time.monotonic()
    if not args.no_run:
        code = run_mutmut(args.max_children, args.resume)
        if code != 0:
            print(f"mutmut run failed with exit code {code}; see mutants/run.log", file=sys.stderr)
            return 1
    listing = subprocess.run(
        [str(MUTMUT), "results", "--all", "true"], cwd=REPO, capture_output=True, text=True, check=False
    )
    statuses = parse_results(listing.stdout)
    if listing.returncode != 0 or not statuses:
        print(f"mutmut results gave no mutants:\n{listing.stdout}{listing.stderr}", file=sys.stderr)
        return 1
    equivalent = parse_equivalent(SURVIVORS_MD.read_text()) if SURVIVORS_MD.exists() else {}
    rows, survivors, notes = tally(statuses, equivalent)
    result = {"tool": "py", "goal": GOAL, "files": rows, "survivors": survivors}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "py.json").write_text(json.dumps(result, indent=1, ensure_ascii=False) + "\n")
    for note in notes:
        print(note)
    left = [s for s in survivors if s["status"] != "equivalent"]
    print(
        f"py: {len(statuses)} mutants, {len(left)} left alive, {len(survivors) - len(left)} equivalent, "
        f"{time.monotonic() - start:.0f} s; {args.out / 'py.json'}"
    )
    for s in left:
        print(f"  {s['status']:10} {s['id']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
