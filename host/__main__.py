"""python -m host COMMAND: the host side of the robot.

run     the controller on the robot at the end of a serial port (see host/run_command.py)
replay  a recorded run (run.mcap) again: offline through the controller, or to a device
export  log.csv rebuilt from a recorded run

The experiments (`make paper`) are `python -m experiments`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from host.control.gains import DEFAULT_SETTINGS
from host.control.registry import CONTROLLERS
from host.recording.live import DEFAULT_ADDRESS, parse_address
from model.cli import BELIEVE_OPTION, SET_OPTION, OneLineParser, UsageError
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
    run.add_argument(
        "--controller",
        default="proposed",
        help=f"one of {', '.join(CONTROLLERS)}, or a plug-in: module:factory, path/to/file.py[:factory] (default make_controller)",
    )
    run.add_argument(
        "--scenario",
        help="initial pose from this scenario (default: the trajectory's); the emulator reads it too",
    )
    run.add_argument(
        "--config", type=Path, default=DEFAULT_SETTINGS, help="controller settings (config/controller.toml)"
    )
    run.add_argument("--robot", type=Path, default=DEFAULT_ROBOT, help="robot parameters (config/robot.toml)")
    run.add_argument("--set", **SET_OPTION)
    run.add_argument("--believe", **BELIEVE_OPTION)
    run.add_argument("--out", type=Path, help="output folder (default runs/DATE-TIME-TRAJECTORY-CONTROLLER)")
    run.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    run.add_argument("--no-record", action="store_true", help="do not write run.mcap")
    run.add_argument(
        "--live",
        nargs="?",
        const=DEFAULT_ADDRESS,
        metavar="HOST:PORT",
        help=f"serve the run live to Foxglove over WebSocket (default {DEFAULT_ADDRESS}; 0 as port: any free one)",
    )
    replay = sub.add_parser(
        "replay",
        help="re-run the controller on a recorded run and compare its commands, or send them to a device",
    )
    replay.add_argument("mcap", type=Path, metavar="RUN.mcap")
    replay.add_argument(
        "--controller", help=f"another controller: one of {', '.join(CONTROLLERS)}, or a plug-in spec"
    )
    replay.add_argument("--config", type=Path, help="other controller settings (default: the recorded ones)")
    replay.add_argument("--set", **SET_OPTION)
    replay.add_argument(
        "--out",
        type=Path,
        help="folder for the replay's log.csv (default with --controller or --config: runs/replay-RUN-CONTROLLER)",
    )
    replay.add_argument(
        "--to-device", metavar="PORT", help="send the recorded host -> MCU bytes to this port"
    )
    replay.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    export = sub.add_parser("export", help="rebuild log.csv from a recorded run")
    export.add_argument("mcap", type=Path, metavar="RUN.mcap")
    export.add_argument("--csv", type=Path, required=True, metavar="OUT", help="the log.csv to write")
    return top


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        if args.command == "run":
            if args.duration is not None and not args.duration > 0:
                raise UsageError(f"--duration must be a positive number of seconds, got {args.duration}")
            if args.live is not None:
                try:
                    args.live = parse_address(args.live)
                except ValueError as exc:
                    raise UsageError(str(exc)) from None
        if (
            args.command == "replay"
            and args.to_device
            and (args.controller or args.config or args.out or args.set)
        ):
            raise UsageError(
                "--to-device sends the recorded bytes as they are: no --controller, --config, --set or --out"
            )
        if args.command in ("run", "replay") and not 300 <= args.baud <= 4_000_000:
            raise UsageError(f"--baud must be 300..4000000, got {args.baud}")
    except UsageError as exc:
        given = sys.argv[1:] if argv is None else argv
        command = given[0] if given and given[0] in ("run", "replay", "export") else None
        print(f"host{' ' + command if command else ''}: error: {exc}", file=sys.stderr)
        return 2
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "export":
        from host.recording.export import export_csv

        return export_csv(args.mcap, args.csv)
    if args.command == "replay" and args.to_device:
        from host.recording.replay_device import to_device

        return to_device(args.mcap, args.to_device, args.baud)
    if args.command == "replay":
        from host.recording.replay import ReplayArgs, replay

        return replay(ReplayArgs(args.mcap, args.controller, args.config, args.out, tuple(args.set)))
    from host.run_command import RunArgs, run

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
            record=not args.no_record,
            live=args.live,
            overrides=tuple(args.set),
            believe=tuple(args.believe),
        )
    )


if __name__ == "__main__":
    sys.exit(main())
