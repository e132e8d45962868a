"""`python -m host run`: the paper's controller on the robot at the end of a serial port.

Prints a live progress bar, then a summary table; writes log.csv (as it goes), summary.json and
plot.png into the output folder. Exit codes: 0 done, 1 the link died or the MCU failed during
the run (everything up to then is saved), 2 bad input or a device that cannot be set up
(nothing was run), 130 Ctrl-C and 143 SIGTERM or SIGHUP (the motors are stopped and everything is
saved).
"""

from __future__ import annotations

import datetime as dt
import math
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

import protocol as p
from host.control.gains import load_settings
from host.control.registry import make_controller
from model.config_file import REPO_ROOT, ConfigError, display_path
from model.robot import load_robot
from model.scenario import load_scenario
from protocol.link import LinkError, RobotLink

from .outputs import RunLog, plot_run, write_json
from .progress import Progress
from .run import CONFIG_TIMEOUT_S, LINK_FIELDS, ControlLoop, LinkDead, asked, hello
from .session import ControlSession

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


class Terminated(Exception):
    """SIGTERM or SIGHUP arrived: handled as Ctrl-C is."""


def _terminate(signum: int, _frame: object) -> None:
    for sig in (signal.SIGTERM, signal.SIGHUP):  # once: a second one must not cut the saving short
        signal.signal(sig, signal.SIG_IGN)
    raise Terminated(signal.Signals(signum).name)


@dataclass(frozen=True)
class RunArgs:
    port: str
    trajectory: str
    duration_s: float | None
    controller: str
    scenario: str | None
    config: Path
    robot: Path
    out: Path | None
    baud: int


def default_out(trajectory: str, controller: str) -> Path:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return REPO_ROOT / "runs" / f"{stamp}-{trajectory}-{controller}"


def run(args: RunArgs) -> int:
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _terminate)
    try:
        settings = load_settings(args.config)
        robot = load_robot(args.robot)
        trajectory = load_scenario(args.trajectory, what="trajectory")
        scenario = load_scenario(args.scenario) if args.scenario else trajectory
        controller = make_controller(args.controller, robot, settings)
    except (ConfigError, ValueError) as exc:
        print(f"host run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if controller.needs_velocity:
        print(
            f"host run: error: controller {args.controller!r} needs a velocity measurement, which the "
            "robot does not send; it runs in simulations only (make paper)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    duration = args.duration_s if args.duration_s is not None else scenario.duration_s
    try:
        link = RobotLink(args.port, args.baud)
    except LinkError as exc:
        print(f"host run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    with link:
        try:
            info = hello(link)
        except LinkError as exc:
            print(f"host run: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        out = args.out or default_out(args.trajectory, args.controller)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"host run: error: --out {out}: {exc.strerror}", file=sys.stderr)
            return EXIT_USAGE
        session = ControlSession(
            controller,
            robot,
            trajectory.reference,
            scenario.robot_initial_pose.as_tuple(),
            info.encoder_cpr,
            info.pwm_max,
        )
        return _run_session(link, session, settings, duration, out, args, scenario.name, trajectory.name)


def _run_session(link, session, settings, duration, out, args, scenario_name, trajectory_name) -> int:
    log = RunLog(out / "log.csv", (*LINK_FIELDS, *session.fields))
    rows: list[dict[str, float]] = []
    events: list[str] = []
    progress = Progress(duration, f"{trajectory_name}/{session.controller.name}")

    def on_row(row: dict[str, float]) -> None:
        log.write(row)
        rows.append(row)
        progress.update(row["t"], lambda: health(row))

    def health(row: dict[str, float]) -> str:
        err = math.hypot(row["xr"] - row["x"], row["yr"] - row["y"])
        st = loop.stats
        return (
            f"t {row['t']:6.1f}/{duration:g} s  |e| {err:.4f} m  lost {st.lost_samples}  "
            f"late {st.late_flags}  reboots {len(st.reboots)}"
        )

    def on_event(message: str) -> None:
        events.append(message)
        progress.stream.write(f"\nhost run: {message}\n")

    loop = ControlLoop(link, session, settings.loop, on_row, on_event)
    outcome, code = "completed", EXIT_OK
    try:
        loop.run(duration)
    except KeyboardInterrupt:
        outcome, code = "interrupted (Ctrl-C)", EXIT_INTERRUPTED
    except Terminated as exc:
        outcome, code = f"terminated ({exc})", EXIT_TERMINATED
    except LinkDead as exc:
        outcome, code = f"failed: {exc}", EXIT_FAILED
    except LinkError as exc:  # the MCU could not be set up: nothing ran
        outcome, code = f"failed: {exc}", EXIT_USAGE
    except BaseException:
        _finish(link, dead=True)  # a bug in here: the motors still stop, the log stays
        raise
    finally:
        progress.close()
        log.close()
    if code in (EXIT_FAILED, EXIT_USAGE):  # at once: the saving and the plot take a while
        print(f"host run: error: {outcome.removeprefix('failed: ')}", file=sys.stderr, flush=True)
    mcu_stats = _finish(link, code == EXIT_FAILED)
    summary = {
        "outcome": outcome,
        "port": args.port,
        "trajectory": trajectory_name,
        "scenario": scenario_name,
        "controller": session.controller.name,
        "duration_s": session.t_s,
        "requested_duration_s": duration,
        "tracking": session.metrics.as_dict(),
        "loop": loop.stats.summary(),
        "link": {
            "decoder": {**vars(link.decoder.stats), "errors": link.decoder.stats.errors},
            "skipped_samples": link.skipped_samples,
            "mcu_stats": vars(mcu_stats) if mcu_stats is not None else None,
            "info": vars(loop.info) if loop.info is not None else None,
        },
        "events": events,
        "config": {"settings": settings.source, "robot": session.robot.source},
    }
    write_json(out / "summary.json", summary)
    print(summary_table(summary), flush=True)
    plotted = False
    if rows:
        try:
            plot_run(rows, out / "plot.png", f"{trajectory_name}, {session.controller.name}: {outcome}")
            plotted = True
        except (KeyboardInterrupt, Terminated):
            print("host run: the plot was skipped (interrupted)", file=sys.stderr)
    print(f"outputs: {display_path(out)}/ (log.csv, summary.json{', plot.png' if plotted else ''})")
    return code


def _finish(link: RobotLink, dead: bool) -> p.Stats | None:
    """STOP the motors and fetch the MCU's STATS; a dead link gets one STOP attempt only."""
    try:
        link.stop()
        if dead:
            return None
        asked(lambda timeout_s: link.configure(stream=False, timeout_s=timeout_s), CONFIG_TIMEOUT_S)
        return asked(lambda timeout_s: link.request(p.GetStats(), p.Stats, timeout_s), CONFIG_TIMEOUT_S)
    except LinkError:
        return None


def summary_table(s: dict) -> str:
    tr, lp, ln = s["tracking"], s["loop"], s["link"]

    def ms(d: dict) -> str:
        return f"p50 {d['p50']:.2f}  p99 {d['p99']:.2f}  max {d['max']:.2f} ms"

    dec = ln["decoder"]
    lines = [
        f"run: {s['trajectory']} with {s['controller']}, {s['duration_s']:.2f} s, {s['outcome']}",
        f"  I(xr-x)                {tr['I_x']:.4f} m",
        f"  I(yr-y)                {tr['I_y']:.4f} m",
        f"  max position error     {tr['max_position_error_m']:.4f} m",
        f"  control effort         {tr['effort_rms_V']:.2f} V RMS",
        f"  samples                {tr['samples']}",
        f"  SAMPLE inter-arrival   {ms(lp['inter_arrival_ms'])}",
        f"  response latency       {ms(lp['latency_ms'])}",
        f"  missed samples         {lp['lost_samples']} lost (tick gaps), {ln['skipped_samples']} read late and skipped, reboots {lp['reboots']}",
        f"  SAMPLE flags           late {lp['late_flags']}, watchdog {lp['watchdog_flags']}, clamped {lp['clamped_flags']}",
        f"  host receive           {dec['rx_frames']} frames, {dec['errors']} errors, {dec['lost_frames']} lost (seq)",
    ]
    mcu = ln["mcu_stats"]
    if mcu is not None:
        lines.append(
            f"  MCU STATS              rx {mcu['rx_frames']}, crc {mcu['crc_errors']}, framing "
            f"{mcu['framing_errors']}, overruns {mcu['overruns']}, late {mcu['late_commands']}, "
            f"watchdog trips {mcu['watchdog_trips']}"
        )
    return "\n".join(lines)
