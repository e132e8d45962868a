"""`python -m experiments paper --out DIR` (`make paper`): the paper's results, reproduced side by side.

- Fig. 5 A-C and Table 1: the paper's circle (disturbance, 9 → 10.5 kg at 60 s, 140 s) with the
  proposed controller and the MLP controller of Fierro & Lewis; the same table for the practical
  baselines (PI wheel-speed loop, computed torque with exact parameters) and for the filter
  driven by ec.
- Fig. 6 A-B: the paper's square.
- Figs. 9-10 analogue: the experiment's circle (+2 kg at 95 s, 180 s) on the full stack: the
  firmware in the emulator, the 16 ms loop over the pty, the rigid-body plant with the
  prototype's non-idealities. The errors are the host's (odometry), as on the real robot.
- A robustness sweep: Monte Carlo over mass, inertia, disturbance amplitude and initial offset,
  every controller on the same robots (experiments/batch.py).

Everything but the experiment runs in-process (experiments/simulate.py: the same controller and plant
code, no pty, no firmware). The indices are on the true pose, as in the paper's simulations.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np

from experiments.batch import Fleet, run_batch
from experiments.simulate import simulate
from host.control.gains import Settings, load_settings
from host.control.registry import CONTROLLERS, make_controller
from host.outputs import plot_run, read_log, write_json
from host.progress import Progress
from model.config_file import REPO_ROOT, display_path
from model.robot import RobotParams, load_robot
from model.scenario import Scenario, load_scenario
from sim_mcu.with_host import EmulatorDidNotStart, emulator

# Table 1 of the paper (circle, disturbance on, same gains and initial conditions).
PAPER_TABLE1 = {
    "proposed": {"weights": 3, "units": "2 tanh", "I_x": 0.0239, "I_y": 0.0099},
    "mlp": {"weights": 46, "units": "5 sigmoid", "I_x": 0.0376, "I_y": 0.0290},
}
CORNER_WINDOW_S = 10.0  # the square's errors are compared this long before and after each corner
PEAK_WINDOW_S = 5.0  # a peak of the error is the largest within this either side
PEAK_FLOOR_M = 1e-3  # smaller wiggles are not peaks


def velocity_error_rms(rows: list[dict[str, float]]) -> list[float]:
    """RMS of vc − v [m/s] and ωc − ω [rad/s] (true velocity): how well the dynamic level
    makes the robot follow the kinematic controller."""
    n = len(rows)
    return [
        math.sqrt(sum((r["vc"] - r["v_true"]) ** 2 for r in rows) / n),
        math.sqrt(sum((r["wc"] - r["w_true"]) ** 2 for r in rows) / n),
    ]


def controller_units(name: str, settings: Settings) -> tuple[int, str]:
    """(adapted weights, activation units) as Table 1 counts them."""
    if name.startswith("proposed"):
        return 3, "2 tanh"
    if name == "mlp":
        return settings.mlp.weight_count, f"{settings.mlp.hidden} sigmoid"
    return 0, "none"


def square_corners(result, scenario: Scenario) -> dict[str, list[float]]:
    """Where the square's position error (true pose) peaks: for each corner, the largest error
    within CORNER_WINDOW_S after it and in the CORNER_WINDOW_S before it; and the times of all
    the error's peaks (the largest within ±PEAK_WINDOW_S, above PEAK_FLOOR_M), each with
    whether it falls within CORNER_WINDOW_S after a corner or after the start."""
    ref = scenario.reference
    edge_s = [math.dist(a, b) / ref.speed_m_s for a, b in ref.edges()]
    corners, t = [], 0.0
    while t < scenario.duration_s:
        for span in edge_s:
            t += span
            if t < scenario.duration_s:
                corners.append(t)
    times = np.array([r["t"] for r in result.rows])
    err = np.hypot([r["xr"] - r["x_true"] for r in result.rows], [r["yr"] - r["y_true"] for r in result.rows])
    after = [float(err[(times >= c) & (times < c + CORNER_WINDOW_S)].max()) for c in corners]
    before = [float(err[(times >= c - CORNER_WINDOW_S) & (times < c)].max()) for c in corners]
    half = int(round(PEAK_WINDOW_S / (times[1] - times[0])))
    padded = np.pad(err, half, constant_values=-1.0)
    local_max = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).max(axis=1)
    peaks = [float(times[i]) for i in np.flatnonzero((err == local_max) & (err > PEAK_FLOOR_M))]
    starts = [0.0, *corners]
    at_corner = [any(c <= tp < c + CORNER_WINDOW_S for c in starts) for tp in peaks]
    return {
        "corners_s": corners,
        "peak_after_corner_m": after,
        "max_before_corner_m": before,
        "peaks_s": peaks,
        "peaks_at_corners": at_corner,
    }


def sweep_fleet(robot: RobotParams, scenario: Scenario, n: int, seed: int) -> tuple[Fleet, dict]:
    """n robots drawn at random: mass 6-15 kg, inertia 2.5-7.5 kg m², disturbance amplitude 0-0.3,
    initial offset up to 0.2 m in any direction and ±0.2 rad; the payload event as the scenario."""
    rng = np.random.default_rng(seed)
    mass = rng.uniform(6.0, 15.0, n)
    inertia = rng.uniform(2.5, 7.5, n)
    amplitude = rng.uniform(0.0, 0.3, n)
    radius = 0.2 * np.sqrt(rng.uniform(0.0, 1.0, n))
    angle = rng.uniform(-math.pi, math.pi, n)
    start = scenario.reference_initial_pose
    pose = np.column_stack(
        (
            start.x_m + radius * np.cos(angle),
            start.y_m + radius * np.sin(angle),
            start.theta_rad + rng.uniform(-0.2, 0.2, n),
        )
    )
    payload = tuple((e.t_s, e.added_mass_kg * np.ones(n)) for e in scenario.payload)
    ranges = {
        "mass_kg": [6.0, 15.0],
        "inertia_kgm2": [2.5, 7.5],
        "disturbance_amplitude": [0.0, 0.3],
        "initial_offset_m": [0.0, 0.2],
        "initial_heading_offset_rad": [-0.2, 0.2],
    }
    return Fleet(mass, inertia, amplitude, pose, payload), ranges


def _sweep_one(job: tuple[str, int, int, Scenario]) -> dict[str, list[float]]:
    name, n, seed, scenario = job
    robot = load_robot()
    fleet, _ = sweep_fleet(robot, scenario, n, seed)
    res = run_batch(name, robot, scenario, fleet)
    return {"I_x": res.index_x.tolist(), "I_y": res.index_y.tolist(), "max_error_m": res.max_error_m.tolist()}


def run_sweep(
    names: tuple[str, ...], n: int, scenario: Scenario, on_done: Callable[[str], None] = lambda _: None
) -> dict[str, dict[str, list[float]]]:
    """Every controller on the same n robots over the scenario, one process per core."""
    with ProcessPoolExecutor(max_workers=min(len(names), os.cpu_count() or 1)) as pool:
        futures = {pool.submit(_sweep_one, (name, n, scenario.seed, scenario)): name for name in names}
        results = {}
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            on_done(futures[future])
    return {name: results[name] for name in names}


class PaperError(Exception):
    """A stage of make paper failed; the message says which and why."""


def experiment_full_stack(
    out: Path, duration_s: float, on_time: Callable[[float], None] = lambda _: None
) -> dict:
    """The experiment scenario through the firmware and the pty (lockstep, pymunk plant);
    on_time gets the run's time as the host's log grows."""
    emu_args = ["--clock", "lockstep", "--plant", "pymunk", "--scenario", "experiment"]
    try:
        with emulator(emu_args) as emu, tempfile.TemporaryDirectory(prefix="paper-") as tmp:
            host_err = Path(tmp) / "host.err"
            with host_err.open("w") as err:
                host = subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "host",
                        "run",
                        "--port",
                        str(emu.link),
                        "--trajectory",
                        "experiment",
                    ]
                    + ["--duration", f"{duration_s:g}", "--out", str(out)],
                    cwd=REPO_ROOT,
                    stdout=subprocess.DEVNULL,
                    stderr=err,
                )
                while host.poll() is None:
                    time.sleep(0.5)
                    on_time(_logged_time(out / "log.csv"))
            if host.returncode != 0:
                raise PaperError(f"experiment: the full-stack run failed: {_last_line(host_err)}")
    except EmulatorDidNotStart as exc:
        raise PaperError(f"experiment: {exc}") from None
    return json.loads((out / "summary.json").read_text())


def _last_line(path: Path) -> str:
    lines = path.read_text(errors="replace").strip().splitlines()
    return lines[-1] if lines else "(no message)"


def _logged_time(log: Path) -> float:
    """The run time of the last whole row of a log.csv being written (0 before any)."""
    try:
        with log.open("rb") as f:
            f.seek(max(0, log.stat().st_size - 4096))
            lines = f.read().split(b"\n")[:-1]
        header = log.open().readline().split(",")
        return float(lines[-1].split(b",")[header.index("t")]) if len(lines) > 1 else 0.0
    except (OSError, ValueError, IndexError):
        return 0.0


def _setup(scenario: Scenario) -> dict:
    """What a report needs to say about the scenario a result comes from."""
    d = scenario.disturbance
    return {
        "duration_s": scenario.duration_s,
        "disturbance": f"{d.amplitude:g} sin({d.frequency_rad_s:g} t)" if d.amplitude else "none",
        "payload": [[e.t_s, e.added_mass_kg] for e in scenario.payload],
    }


def _describe(setup: dict, robot_mass_kg: float) -> str:
    parts = [f"disturbance {setup['disturbance']}"]
    mass = robot_mass_kg
    for t_s, added in setup["payload"]:
        parts.append(f"{mass:g} → {mass + added:g} kg at {t_s:g} s")
        mass += added
    parts.append(f"{setup['duration_s']:g} s")
    return ", ".join(parts)


def _rel(ours: float, paper: float) -> float:
    return (ours - paper) / paper


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values)
    return {
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "max": float(a.max()),
        "fraction_below_0.05": float(np.mean(a < 0.05)),
    }


def plot_sweep(sweep: dict[str, dict[str, list[float]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(sweep)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, key, label in ((axes[0], "I_x", "I(xr − x) [m]"), (axes[1], "I_y", "I(yr − y) [m]")):
        ax.boxplot(
            [sweep[n][key] for n in names], whis=(5, 95), showfliers=True, flierprops={"markersize": 2}
        )
        ax.set_xticks(range(1, len(names) + 1), names, rotation=20)
        ax.set(ylabel=label, yscale="log", title=f"{label.split(' [')[0]} over the sweep")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_paper(out: Path, *, sweep_runs: int = 1000, quick: bool = False) -> dict:
    """Everything, into out; returns results.json's content."""
    out.mkdir(parents=True, exist_ok=True)
    robot, settings = load_robot(), load_settings()
    circle, square = load_scenario("circle"), load_scenario("square")
    experiment = load_scenario("experiment")
    if quick:  # a smoke run: shorter everything
        circle = replace(circle, duration_s=30.0, payload=())
        square = replace(square, duration_s=70.0)
        experiment = replace(experiment, duration_s=10.0)
    # Progress in percent, each stage weighted by what it costs on two cores.
    progress = Progress(100.0, "paper")
    results: dict = {
        "quick": quick,
        "machine_cores": os.cpu_count(),
        "circle_setup": _setup(circle),
        "square_setup": _setup(square),
        "experiment_setup": _setup(experiment),
    }
    started = time.monotonic()

    runs = {}
    for i, name in enumerate(CONTROLLERS):
        progress.update(2.0 * i, f"circle: {name}, in-process")
        runs[name] = simulate(make_controller(name, robot, settings), robot, circle)
    plot_run(
        runs["proposed"].rows, out / "fig5_circle_proposed.png", "Fig. 5: circle, proposed", pose="_true"
    )
    plot_run(runs["mlp"].rows, out / "fig5_circle_mlp.png", "circle, MLP controller", pose="_true")
    table = {}
    for name, res in runs.items():
        weights, units = controller_units(name, settings)
        row = {
            "weights": weights,
            "units": units,
            **res.metrics.as_dict(),
            "ec_rms": velocity_error_rms(res.rows),
        }
        if name in PAPER_TABLE1:
            paper = PAPER_TABLE1[name]
            row["paper"] = paper
            row["rel_diff_I_x"] = _rel(row["I_x"], paper["I_x"])
            row["rel_diff_I_y"] = _rel(row["I_y"], paper["I_y"])
        if name == "proposed":
            row["final_weights"] = [runs[name].rows[-1][k] for k in ("U1", "U2", "U3")]
        if name == "mlp":
            row["max_weight_norms"] = {
                k: max(r[k] for r in runs[name].rows) for k in runs[name].rows[0] if k.endswith("_norm")
            }
        table[name] = row
    results["table1"] = {"proposed": table["proposed"], "mlp": table["mlp"]}
    results["baselines"] = {k: v for k, v in table.items() if k not in ("proposed", "mlp")}

    progress.update(10.0, "square: proposed, in-process")
    sq = simulate(make_controller("proposed", robot, settings), robot, square)
    plot_run(sq.rows, out / "fig6_square.png", "Fig. 6: square, proposed", pose="_true", panels="AB")
    results["square"] = {**sq.metrics.as_dict(), **square_corners(sq, square)}

    def on_time(t_s: float) -> None:
        progress.update(
            12.0 + 43.0 * t_s / experiment.duration_s, f"experiment on the full stack: t {t_s:.0f} s"
        )

    on_time(0.0)
    summary = experiment_full_stack(out / "experiment", experiment.duration_s, on_time)
    rows = read_log(out / "experiment" / "log.csv")
    plot_run(rows, out / "fig9_experiment.png", "Figs. 9-10 analogue: experiment, full stack (odometry)")
    ex = [r["xr"] - r["x"] for r in rows]
    ey = [r["yr"] - r["y"] for r in rows]
    results["experiment"] = {
        **summary["tracking"],
        "error_range_m": [min(ex + ey), max(ex + ey)],
        "paper_error_range_m": [-0.12, 0.04],
        "loop": summary["loop"],
    }

    n = 50 if quick else sweep_runs
    finished: list[str] = []

    def on_done(name: str) -> None:
        finished.append(name)
        progress.update(55.0 + 43.0 * len(finished) / len(CONTROLLERS), f"sweep: {name} done")

    progress.update(55.0, f"sweep: {n} robots × {len(CONTROLLERS)} controllers, vectorised")
    sweep = run_sweep(CONTROLLERS, n, circle, on_done)
    _, ranges = sweep_fleet(robot, circle, 1, circle.seed)
    plot_sweep(sweep, out / "sweep.png")
    results["sweep"] = {
        "runs_per_controller": n,
        "ranges": ranges,
        "controllers": {name: {k: _stats(v) for k, v in data.items()} for name, data in sweep.items()},
    }

    progress.update(98.0, "report")
    results["elapsed_s"] = time.monotonic() - started
    write_json(out / "results.json", results)
    (out / "report.md").write_text(report(results, robot), encoding="utf-8")
    progress.update(100.0, "done")
    progress.close()
    return results


def report(r: dict, robot: RobotParams) -> str:
    t1 = r["table1"]
    lines = [
        "# The paper's results, reproduced",
        "",
        "Made by `make paper` (`python -m experiments paper`)"
        + (" with --quick: shortened runs, not the paper's set-up." if r["quick"] else "."),
        f"{r['machine_cores']} cores, {r['elapsed_s']:.0f} s.",
        "",
        f"## Table 1: the paper's circle ({_describe(r['circle_setup'], robot.mass_kg)})",
        "",
        "In-process, analytic plant (23), 16 ms sampling, encoder quantization, duties of ±1023 steps;",
        "indices on the true pose.",
        "",
        "| | proposed (ours) | proposed (paper) | MLP (ours) | MLP (paper) |",
        "|---|---|---|---|---|",
        f"| adapted weights | {t1['proposed']['weights']} | 3 | {t1['mlp']['weights']} | 46 |",
        f"| activation units | {t1['proposed']['units']} | 2 tanh | {t1['mlp']['units']} | 5 sigmoid |",
    ]
    for key, label in (("I_x", "I(xr − x)"), ("I_y", "I(yr − y)")):
        p, m = t1["proposed"], t1["mlp"]
        lines.append(
            f"| {label} | {p[key]:.4f} ({_pct(p['rel_diff_' + key])}) | {p['paper'][key]} | "
            f"{m[key]:.4f} ({_pct(m['rel_diff_' + key])}) | {m['paper'][key]} |"
        )
    better = t1["mlp"]["I_x"] > t1["proposed"]["I_x"] and t1["mlp"]["I_y"] > t1["proposed"]["I_y"]
    lines += [
        "",
        f"The MLP is {'worse' if better else 'not worse'} than the proposed controller here "
        f"({'as' if better else 'unlike'} the paper's Table 1). The MLP's weight count is "
        f"{t1['mlp']['weights']}, not 46: see `host/control/mlp.py` for why.",
        "",
        "![Fig. 5](fig5_circle_proposed.png)",
        "",
        "## Practical baselines on the same circle",
        "",
        "All of them follow the same kinematic controller (26); on this robot the back-EMF",
        "damping through the 147:1 gear settles the velocity in 2.8 ms, so every dynamic level",
        "that compensates the back-EMF tracks vc closely, and the indices are set by the",
        "kinematic loop working off the initial offset. The dynamic levels differ in the",
        "velocity error (last two columns).",
        "",
        "| controller | I(xr − x) | I(yr − y) | max error [m] | effort [V RMS] | vc − v RMS [mm/s] | ωc − ω RMS [mrad/s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, row in {"proposed": t1["proposed"], "mlp": t1["mlp"], **r["baselines"]}.items():
        ev, ew = row["ec_rms"]
        lines.append(
            f"| {name} | {row['I_x']:.4f} | {row['I_y']:.4f} | {row['max_position_error_m']:.4f} | "
            f"{row['effort_rms_V']:.2f} | {ev * 1e3:.3f} | {ew * 1e3:.3f} |"
        )
    sq = r["square"]
    outside = [t for t, at in zip(sq["peaks_s"], sq["peaks_at_corners"], strict=True) if not at]
    where = (
        f"every peak of the position error comes within {CORNER_WINDOW_S:g} s after a corner (or the start)"
        if not outside
        else f"the position error also peaks away from the corners, at {', '.join(f'{t:.1f} s' for t in outside)}"
    )
    lines += [
        "",
        f"## Fig. 6: the square ({_describe(r['square_setup'], robot.mass_kg)})",
        "",
        f"I(xr − x) = {sq['I_x']:.4f}, I(yr − y) = {sq['I_y']:.4f}; {where}. Largest error within "
        f"{CORNER_WINDOW_S:g} s of each corner:",
        "",
        "| corner at | before it [m] | after it [m] |",
        "|---|---|---|",
    ]
    for c, b, a in zip(sq["corners_s"], sq["max_before_corner_m"], sq["peak_after_corner_m"], strict=True):
        lines.append(f"| {c:g} s | {b:.4f} | {a:.4f} |")
    lines += [
        "",
        "![Fig. 6](fig6_square.png)",
        "",
        "## Figs. 9-10 analogue: the experiment on the full stack",
        "",
    ]
    ex = r["experiment"]
    lines += [
        "Firmware in the emulated PIC, 16 ms loop over the pty (lockstep), rigid-body plant with",
        f"backlash, dead zone, slip, saturation and the caster; {_describe(r['experiment_setup'], robot.mass_kg)};",
        "errors from odometry, as the paper's prototype measured them.",
        "",
        f"I(xr − x) = {ex['I_x']:.4f}, I(yr − y) = {ex['I_y']:.4f}, max position error "
        f"{ex['max_position_error_m']:.4f} m; the errors stay within {ex['error_range_m'][0]:.3f} … "
        f"{ex['error_range_m'][1]:.3f} m (the paper's prototype: −0.12 … 0.04 m). Lost samples "
        f"{ex['loop']['lost_samples']}.",
        "",
        "![Figs. 9-10](fig9_experiment.png)",
        "",
        f"## Robustness sweep ({r['sweep']['runs_per_controller']} robots, the same for every controller)",
        "",
        f"Circle ({_describe(r['circle_setup'], robot.mass_kg)}); "
        + ", ".join(f"{k} {v[0]:g}…{v[1]:g}" for k, v in r["sweep"]["ranges"].items())
        + ".",
        "",
        "| controller | I(xr − x) median | p90 | max | I(yr − y) median | p90 | max |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, st in r["sweep"]["controllers"].items():
        ix, iy = st["I_x"], st["I_y"]
        lines.append(
            f"| {name} | {ix['median']:.4f} | {ix['p90']:.4f} | {ix['max']:.4f} | "
            f"{iy['median']:.4f} | {iy['p90']:.4f} | {iy['max']:.4f} |"
        )
    lines += ["", "![sweep](sweep.png)", ""]
    return "\n".join(lines)


def _pct(x: float) -> str:
    return f"{x * 100:+.0f} %"


def main(out: Path, sweep_runs: int, quick: bool) -> int:
    try:
        results = run_paper(out, sweep_runs=sweep_runs, quick=quick)
    except PaperError as exc:
        print(f"\npaper: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"\npaper: error: {exc.filename or out}: {exc.strerror}", file=sys.stderr)
        return 2
    t1 = results["table1"]
    print(
        f"Table 1: proposed I_x {t1['proposed']['I_x']:.4f} I_y {t1['proposed']['I_y']:.4f} "
        f"(paper 0.0239, 0.0099); MLP I_x {t1['mlp']['I_x']:.4f} I_y {t1['mlp']['I_y']:.4f} "
        f"(paper 0.0376, 0.0290)"
    )
    print(f"report: {display_path(out)}/report.md, results.json and the figures")
    return 0
