"""`python -m experiments sweep --spec FILE --out DIR` (`make sweep SPEC=FILE`): a sweep described
by a TOML file (sweeps/example.toml shows every key), on the sweep runner.

The spec lists the atlas axes to sweep (each one at a time through the nominal point, as in the
atlas), the controllers (names, or plug-in specs: host/control/plugins.py, a file path relative
to the current folder), how many seeds, the sweep's seed and the engine:
- "batch": the batch engine; a task is one batch pass (every controller at every point of one
  sampling period) for one seed, the seed drawing the lost SAMPLEs;
- "full_stack": the firmware in the emulator and the host over the pty (lockstep); a task is one
  run, for the axes that a file can change (experiments.atlas.full_stack).
Each task's seed comes from the sweep's seed and the task's index. results.json has one row per
(axis, value, controller, seed); a listed value equal to the axis's nominal one is the nominal
point, which the batch engine runs once and reports under each axis that asked for it, with the
value asked for (as axis "nominal", value null, when no axis did).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.atlas import full_stack as atlas_full_stack
from experiments.atlas import points as atlas
from experiments.atlas.report import plot_axis
from experiments.configuration import DEFAULTS, Configuration
from experiments.dask_runner import SweepError, Task, run_sweep, task_seed
from experiments.full_stack import FullStackError
from host.control.gains import PERIOD_MS_RANGE, load_settings
from host.control.plugins import is_spec, resolve
from host.control.registry import CONTROLLERS, make_controller
from model.config_file import ConfigError, TomlTable, display_path, read_toml
from model.robot import load_robot

ENGINES = ("batch", "full_stack")
FULL_STACK_AXES = ("motor_model_error", "gear_ratio", "payload", "sampling_period")


@dataclass(frozen=True)
class SweepSpec:
    engine: str
    controllers: tuple[str, ...]
    axes: dict[str, tuple[float, ...]]
    seeds: int
    seed: int
    duration_s: float
    plant: str


def load_spec(path: Path) -> SweepSpec:
    """Read and check a sweep spec; a ConfigError names the file and the field."""
    top = TomlTable(display_path(path), read_toml(path))
    engine = top.string("engine", choices=ENGINES)
    controllers = tuple(top.data.get("controllers", ()))
    top.used.add("controllers")
    known = (*CONTROLLERS, *atlas.ABLATIONS)
    if not controllers or any(
        not isinstance(c, str) or (c not in known and not is_spec(c)) for c in controllers
    ):
        raise top.error(
            "controllers",
            f"must be a non-empty list of {', '.join(known)} or plug-in specs (module:factory, "
            f"path/to/file.py:factory); got {controllers!r}",
        )
    plugins = [c for c in controllers if c not in known]
    try:  # each plug-in built and checked once, here, so that a bad one runs nothing
        needs_velocity = {
            c for c in plugins if make_controller(c, load_robot(), load_settings()).needs_velocity
        }
    except ValueError as exc:
        raise top.error("controllers", str(exc)) from None
    if engine == "full_stack" and any(
        c in atlas.ABLATIONS or c in ("mlp", "computed-torque") or c in needs_velocity for c in controllers
    ):
        raise top.error(
            "controllers",
            "on the full stack: proposed, proposed-ec, proposed-actuator, pi or a plug-in that needs no "
            "velocity (the others need a velocity or are ablations)",
        )
    controllers = tuple(resolve(c) for c in controllers)  # a file path travels to the workers whole
    table = top.table("axes")
    axes = {}
    for name in list(table.data):
        if name not in atlas.AXES:
            raise table.error(name, f"is not an axis; axes: {', '.join(atlas.AXES)}")
        if engine == "full_stack" and name not in FULL_STACK_AXES:
            raise table.error(name, f"cannot run on the full stack; there: {', '.join(FULL_STACK_AXES)}")
        axes[name] = table.numbers(name, len(table.data[name]) if isinstance(table.data[name], list) else 1)
        lo, hi = PERIOD_MS_RANGE
        if (
            engine == "full_stack"
            and name == "sampling_period"
            and any(not lo <= round(v * 1000) <= hi for v in axes[name])
        ):
            raise table.error(
                name, f"on the full stack must be {lo / 1000:g}..{hi / 1000:g} s (CONFIG's range)"
            )
    if not axes:
        raise top.error("axes", "must list at least one axis")
    plant = top.string("plant", choices=("pymunk", "analytic")) if "plant" in top.data else "pymunk"
    spec = SweepSpec(
        engine=engine,
        controllers=controllers,
        axes=axes,
        seeds=top.integer("seeds", minimum=1, default=1),
        seed=top.integer("seed", minimum=0, default=0),
        duration_s=top.number("duration_s", positive=True, default=140.0),
        plant=plant,
    )
    table.finish()
    top.finish()
    return spec


def _points(spec: SweepSpec) -> list[tuple[str, float]]:
    return [(axis, v) for axis, values in spec.axes.items() for v in values]


def tasks_for(
    spec: SweepSpec, keep_logs: bool = False, config: Configuration = DEFAULTS
) -> tuple[list[Task], list[Any]]:
    """The sweep's tasks and, per task, what it covers (a pass and a seed index, or a run), each
    point starting from config's settings and robot."""
    tasks, covers = [], []
    if spec.engine == "batch":
        points = sorted({atlas.point(**{a: v}) for a, v in _points(spec)} | {atlas.point()})
        for s in range(spec.seeds):
            for p in atlas.passes_for(points, spec.controllers, config.robot()):
                seed = task_seed(spec.seed, len(tasks))
                tasks.append(Task(atlas.pass_task, atlas.pass_params(p, spec.duration_s, seed, config)))
                covers.append((p, s))
    else:
        for s in range(spec.seeds):
            for axis, value in _points(spec):
                for c in spec.controllers:
                    params = {
                        "axis": axis,
                        "value": value,
                        "plant": spec.plant,
                        "duration_s": spec.duration_s,
                    }
                    extra = {"keep_logs": True} if keep_logs else {}
                    params |= {"controller": c, **extra, **config.params(), **atlas.source_params([c])}
                    tasks.append(Task(atlas_full_stack.stack_task, params))
                    covers.append((axis, value, c, s))
    return tasks, covers


def _nominal_rows(spec: SweepSpec) -> list[tuple[str, float | None]]:
    """(axis, value) for the nominal point: one for each axis whose listed values include its
    nominal one, as it was asked for; ("nominal", None) when none does (the reference run)."""
    asked = [(a, atlas.AXES[a].nominal) for a, values in spec.axes.items() if atlas.AXES[a].nominal in values]
    return asked or [("nominal", None)]


def run_spec_sweep(
    spec_path: Path,
    out: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    keep_logs: Path | None = None,
    config: Configuration = DEFAULTS,
) -> dict:
    spec = load_spec(spec_path)
    out.mkdir(parents=True, exist_ok=True)
    tasks, covers = tasks_for(spec, keep_logs is not None, config)
    outcome = run_sweep(
        tasks, out, label="sweep", scheduler=scheduler, workers=workers, resume=resume, keep_logs=keep_logs
    )
    rows = []
    for result, cover in zip(outcome.results, covers, strict=True):
        if spec.engine == "batch":
            p, s = cover
            for c in p.controllers:
                for pt, m in zip(
                    p.points, (result or {}).get(c, [atlas.empty_metrics()] * len(p.points)), strict=True
                ):
                    d = dict(pt)
                    if p.period_s != atlas.NOMINAL_PERIOD_S:
                        d["sampling_period"] = p.period_s
                    for axis, value in d.items() or _nominal_rows(spec):
                        rows.append({"axis": axis, "value": value, "controller": c, "seed": s, **m})
        else:
            axis, value, c, s = cover
            rows.append(
                {
                    "axis": axis,
                    "value": value,
                    "controller": c,
                    "seed": s,
                    **(result or {"I_x": None, "I_y": None}),
                }
            )
    rows.sort(key=lambda r: (r["axis"], r["value"], r["controller"], r["seed"]))
    results = {
        "setup": {
            **spec.__dict__,
            "axes": {k: list(v) for k, v in spec.axes.items()},
            "controllers": list(spec.controllers),
            "configuration": config.record(),
        },
        "rows": rows,
        "failed_tasks": outcome.failed,
    }
    (out / "results.json").write_text(json.dumps(results, indent=1, allow_nan=False) + "\n")
    (out / "report.md").write_text(_report(results, out, spec_path))
    print(
        f"sweep: {outcome.ran} of {len(tasks)} tasks run; {len(rows)} rows in {display_path(out)}/results.json, "
        "report.md and a figure per axis"
    )
    return results


def _mean(values: list) -> float | None:
    known = [v for v in values if v is not None]
    return sum(known) / len(known) if known else None


def _report(results: dict, out: Path, spec_path: Path) -> str:
    """report.md: per axis, each controller's indices at each value (the mean over the seeds) and
    axis_<name>.png, drawn as the atlas draws its axes."""
    setup, rows = results["setup"], results["rows"]
    lines = [
        "# Sweep",
        "",
        f"`make sweep SPEC={display_path(spec_path)}`: engine {setup['engine']}, {setup['seeds']} seed(s), "
        f"{setup['duration_s']:g} s runs on the paper's circle; I_x / I_y in m, the mean over the seeds.",
        "",
    ]
    for axis, values in setup["axes"].items():
        values = sorted(set(values))
        entry: dict[str, Any] = {"values": values, "nominal": atlas.AXES[axis].nominal}
        for c in setup["controllers"]:
            at = [
                [r for r in rows if r["axis"] == axis and r["value"] == v and r["controller"] == c]
                for v in values
            ]
            entry[c] = {
                "I_x": [_mean([r["I_x"] for r in rs]) for rs in at],
                "I_y": [_mean([r["I_y"] for r in rs]) for rs in at],
                "diverged": [any(r.get("diverged") for r in rs) for rs in at],
            }
        plot_axis({"setup": setup, "axes": {axis: entry}}, axis, out / f"axis_{axis}.png")
        lines += [
            f"## {axis} ({atlas.AXES[axis].label})",
            "",
            "| value | " + " | ".join(setup["controllers"]) + " |",
        ]
        lines.append("|---|" + "---|" * len(setup["controllers"]))
        for i, v in enumerate(values):
            cells = []
            for c in setup["controllers"]:
                x, y = entry[c]["I_x"][i], entry[c]["I_y"][i]
                cells.append("n/a" if x is None or y is None else f"{x:.4g} / {y:.4g}")
            lines.append(f"| {v:g} | " + " | ".join(cells) + " |")
        lines += ["", f"![{axis}](axis_{axis}.png)", ""]
    return "\n".join(lines)


def main(
    spec: Path,
    out: Path,
    scheduler: str | None,
    workers: int | None,
    resume: bool,
    keep_logs: Path | None,
    config: Configuration = DEFAULTS,
) -> int:
    try:
        run_spec_sweep(
            spec, out, scheduler=scheduler, workers=workers, resume=resume, keep_logs=keep_logs, config=config
        )
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (SweepError, FullStackError) as exc:
        print(f"\nsweep: error: {exc}", file=sys.stderr)
        return 1
    return 0
