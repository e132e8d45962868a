"""python -m experiments COMMAND: the experiments built on the host and the emulator.

paper     the paper's results reproduced, with the baselines (see experiments/paper/run.py)
atlas     where each controller breaks, axis by axis (see experiments/atlas/points.py)
sweep     a sweep from a TOML spec on the sweep runner (see experiments/spec_sweep.py)
figures   every figure of a finished `paper` or `atlas` folder redrawn from its files
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from experiments.cluster_security import scheduler_settings
from experiments.configuration import DEFAULTS, Configuration
from model.cli import BELIEVE_OPTION, SET_OPTION, OneLineParser, UsageError
from model.config_file import ConfigError


def _cluster_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scheduler",
        help="a running Dask scheduler, tls://HOST:8786 or tcp://HOST:8786 (default: a local cluster)",
    )
    for flag, what in (("ca", "the cluster's CA"), ("cert", "the client's certificate"), ("key", "its key")):
        p.add_argument(
            f"--tls-{flag}",
            type=Path,
            help=f"{what}, PEM, for a tls:// scheduler (default: Dask's distributed.comm.tls config)",
        )


def _parser() -> argparse.ArgumentParser:
    top = OneLineParser(prog="python -m experiments", description="The experiments.")
    sub = top.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    paper = sub.add_parser("paper", help="reproduce the paper's results and the baselines")
    paper.add_argument(
        "--out", type=Path, default=Path("runs/paper"), help="output folder (default runs/paper)"
    )
    paper.add_argument("--sweep-runs", type=int, default=1000, help="robots per controller in the sweep")
    paper.add_argument("--quick", action="store_true", help="a short smoke run, not the paper's set-up")
    paper.add_argument(
        "--controller",
        action="append",
        default=[],
        metavar="SPEC",
        help="a plug-in controller (module:factory, path/to/file.py:factory) run beside the baselines; repeatable",
    )
    atlas = sub.add_parser("atlas", help="where each controller breaks: the robustness atlas")
    atlas.add_argument(
        "--out", type=Path, default=Path("runs/atlas"), help="output folder (default runs/atlas)"
    )
    atlas.add_argument("--quick", action="store_true", help="3 values per axis, 10 s runs: a smoke run")
    atlas.add_argument(
        "--controllers",
        help="comma-separated atlas controllers or plug-in specs to run (default: all, ablations included)",
    )
    atlas.add_argument(
        "--axes",
        help="comma-separated axes to run, at full length unless --quick (default: all, and the maps)",
    )
    sweep = sub.add_parser("sweep", help="a sweep described by a TOML spec (sweeps/example.toml)")
    sweep.add_argument("--spec", type=Path, required=True, help="the sweep's TOML file")
    sweep.add_argument(
        "--out", type=Path, default=Path("runs/sweep"), help="output folder (default runs/sweep)"
    )
    for p in (paper, atlas, sweep):  # each runs on the sweep runner
        _cluster_options(p)
    for p in (atlas, sweep):
        p.add_argument(
            "--workers", type=int, help="worker processes of the local cluster (default: one per core)"
        )
        p.add_argument("--resume", action="store_true", help="keep the tasks already done in --out")
        p.add_argument(
            "--keep-logs", type=Path, help="bring each full-stack run's log.csv back into this folder"
        )
    for p in (paper, atlas, sweep):  # every point starts from these settings and robot
        p.add_argument("--config", type=Path, help="controller settings (default config/controller.toml)")
        p.add_argument("--robot", type=Path, help="robot parameters (default config/robot.toml)")
        p.add_argument("--set", **SET_OPTION)
        p.add_argument("--believe", **BELIEVE_OPTION)
    figures = sub.add_parser("figures", help="redraw the figures of a paper or atlas folder, running nothing")
    figures.add_argument(
        "--from",
        dest="folder",
        type=Path,
        default=Path("runs/paper"),
        help="an output folder of `paper` or `atlas` (default runs/paper)",
    )
    return top


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        if getattr(args, "workers", None) is not None and args.workers < 1:
            raise UsageError(f"--workers must be at least 1, got {args.workers}")
        if args.command == "paper" and args.sweep_runs < 1:
            raise UsageError(f"--sweep-runs must be at least 1, got {args.sweep_runs}")
        link = {}
        if args.command != "figures":
            link = scheduler_settings(args.scheduler, args.tls_ca, args.tls_cert, args.tls_key)
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    config = DEFAULTS
    if args.command in ("paper", "atlas", "sweep"):
        try:
            config = Configuration.from_command_line(args.config, args.robot, args.set, args.believe)
        except ConfigError as exc:
            print(f"{args.command}: error: {exc}", file=sys.stderr)
            return 2
    try:
        with _dask_config(link):
            return _run(args, config)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _dask_config(settings: dict) -> contextlib.AbstractContextManager:
    """Dask's config holding the scheduler link's settings while the experiment runs."""
    if not settings:
        return contextlib.nullcontext()
    import dask

    return dask.config.set(settings)


def _run(args: argparse.Namespace, config: Configuration) -> int:
    if args.command == "atlas":
        from experiments.atlas.run import main as atlas_main

        return atlas_main(
            args.out,
            args.quick,
            args.scheduler,
            args.workers,
            args.resume,
            args.keep_logs,
            args.controllers,
            args.axes,
            config,
        )
    if args.command == "sweep":
        from experiments.spec_sweep import main as sweep_main

        return sweep_main(
            args.spec, args.out, args.scheduler, args.workers, args.resume, args.keep_logs, config
        )
    if args.command == "figures":
        from experiments.paper.figures import main as figures_main

        return figures_main(args.folder)
    from experiments.paper.run import main as paper_main

    return paper_main(args.out, args.sweep_runs, args.quick, args.scheduler, config, tuple(args.controller))


if __name__ == "__main__":
    sys.exit(main())
