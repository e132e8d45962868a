"""make mutation's table: the scores that bench/mutation/c.py and py.py wrote, side by side.

    python bench/mutation/table.py runs/mutation

Each tool writes DIR/<tool>.json: {"tool": str, "goal": float (a fraction), "files": [{"file":
str, "mutants": int, "killed": int, "equivalent": int, "survived": int, "timeout": int}, ...]}.
A timeout counts as killed (the mutant hung a test). The score is killed / (mutants - equivalent):
an equivalent mutant, one no test can tell from the original, is listed with its reason in
bench/mutation/SURVIVORS_C.md or SURVIVORS_PY.md. Exit 1 when a file misses its tool's goal.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

TOOLS = ("c", "py")


def score(row: dict) -> float:
    """Killed (timeouts included) over the mutants that are not equivalent."""
    live = row["mutants"] - row["equivalent"]
    return (row["killed"] + row["timeout"]) / live if live else 1.0


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python bench/mutation/table.py DIR", file=sys.stderr)
        return 2
    out = Path(argv[0])
    header = f"{'file':34} {'mutants':>7} {'killed':>6} {'timeout':>7} {'equiv.':>6} {'survived':>8} {'score':>6} {'goal':>5}"
    print(header)
    print("-" * len(header))
    missed = []
    for tool in TOOLS:
        path = out / f"{tool}.json"
        if not path.exists():
            print(f"{tool}: no results ({path} missing)")
            missed.append(tool)
            continue
        result = json.loads(path.read_text())
        for row in result["files"]:
            s = score(row)
            ok = s >= result["goal"]
            if not ok:
                missed.append(row["file"])
            print(
                f"{row['file']:34} {row['mutants']:7d} {row['killed']:6d} {row['timeout']:7d} "
                f"{row['equivalent']:6d} {row['survived']:8d} {100 * s:5.1f}% {100 * result['goal']:4.0f}%"
                + ("" if ok else "  missed")
            )
    if missed:
        print(f"below the goal: {', '.join(missed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
