"""python -m host COMMAND: the host side of the robot.

run     the controller on the robot at the end of a serial port (see host/run_command.py)

The experiments (`make paper`) are `python -m experiments`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from host.control.gains import DEFAULT_SETTINGS
from host.control.registry import CONTROLLERS
from model.cli import OneLineParser, UsageError
from model.robot import DEFAULT_ROBOT
from model.scenario import available_scenarios
from protocol.link import DEFAULT_BAUD


def _parser() -> argparse.ArgumentParser:
    top = OneLineParser(prog="python -m host", description="The host side of the robot.")
    sub = top.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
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
    return top


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        if args.command == "run":
            if args.duration is not None and not args.duration > 0:
                raise UsageError(f"--duration must be a positive number of seconds, got {args.duration}")
            if not 300 <= args.baud <= 4_000_000:
                raise UsageError(f"--baud must be 300..4000000, got {args.baud}")
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _dispatch(args: argparse.Namespace) -> int:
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
