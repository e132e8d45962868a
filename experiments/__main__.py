"""python -m experiments COMMAND: the experiments built on the host and the emulator.

paper   the paper's results reproduced, with the baselines (see experiments/paper.py)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not argparse's usage block
        raise UsageError(f"{self.prog}: {message}")


def _parser() -> argparse.ArgumentParser:
    top = _Parser(prog="python -m experiments", description="The experiments.")
    sub = top.add_subparsers(dest="command", required=True, parser_class=_Parser)
    paper = sub.add_parser("paper", help="reproduce the paper's results and the baselines")
    paper.add_argument(
        "--out", type=Path, default=Path("runs/paper"), help="output folder (default runs/paper)"
    )
    paper.add_argument("--sweep-runs", type=int, default=1000, help="robots per controller in the sweep")
    paper.add_argument("--quick", action="store_true", help="a short smoke run, not the paper's set-up")
    return top


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        if args.sweep_runs < 1:
            raise UsageError(f"--sweep-runs must be at least 1, got {args.sweep_runs}")
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .paper import main as paper_main

    try:
        return paper_main(args.out, args.sweep_runs, args.quick)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
