"""python -m host COMMAND: the host side of the robot.

run     the controller on the robot at the end of a serial port (see host/run_command.py)
paper   the paper's results reproduced, with the baselines (see host/paper.py)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .controllers import CONTROLLERS
from .gains import DEFAULT_SETTINGS
from .link import DEFAULT_BAUD
from .params import DEFAULT_ROBOT, available_scenarios


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not argparse's usage block
        raise UsageError(f"{self.prog}: {message}")


def _parser() -> argparse.ArgumentParser:
    top = _Parser(prog="python -m host", description="The host side of the robot.")
    sub = top.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="run the controller over a serial port")
    run.add_argument(
        "--port", required=True, help="serial port or pyserial URL: a pty, /dev/ttyUSB0, socket://..."
    )
    run.add_argument(
        "--trajectory",
        default="circle",
        help=f"the reference of scenarios/NAME.toml (or a .toml path): {', '.join(available_scenarios())}",
    )
    run.add_argument("--duration", type=float, help="seconds (default: the scenario's duration_s)")
    run.add_argument("--controller", default="proposed", help=f"one of {', '.join(CONTROLLERS)}")
    run.add_argument(
        "--scenario",
        help="initial pose from this scenario (default: the trajectory's); the emulator reads it too",
    )
    run.add_argument(
        "--config", type=Path, default=DEFAULT_SETTINGS, help="controller settings (config/controller.toml)"
    )
    run.add_argument("--robot", type=Path, default=DEFAULT_ROBOT, help="robot parameters (config/robot.toml)")
    run.add_argument("--out", type=Path, help="output folder (default runs/DATE-TIME-TRAJECTORY-CONTROLLER)")
    run.add_argument("--baud", type=int, default=DEFAULT_BAUD)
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
        if args.command == "run":
            if args.duration is not None and not args.duration > 0:
                raise UsageError(f"--duration must be a positive number of seconds, got {args.duration}")
            if not 300 <= args.baud <= 4_000_000:
                raise UsageError(f"--baud must be 300..4000000, got {args.baud}")
        if args.command == "paper" and args.sweep_runs < 1:
            raise UsageError(f"--sweep-runs must be at least 1, got {args.sweep_runs}")
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "paper":
        from .paper import main as paper_main

        return paper_main(args.out, args.sweep_runs, args.quick)
    from .run_command import RunArgs, run

    return run(
        RunArgs(
            port=args.port,
            trajectory=args.trajectory,
            duration_s=args.duration,
            controller=args.controller,
            scenario=args.scenario,
            config=args.config,
            robot=args.robot,
            out=args.out,
            baud=args.baud,
        )
    )


if __name__ == "__main__":
    sys.exit(main())
