"""`python -m experiments atlas --out runs/atlas [--quick]` (`make atlas`): runs the atlas's batch
passes, its tuning and its full-stack subset, and writes results.json, the figures and report.md."""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from experiments import atlas, atlas_full_stack
from experiments.atlas_report import draw_figures, write_report
from experiments.full_stack import FullStackError
from host.control.gains import load_settings
from host.progress import Progress
from model.config_file import display_path


def _full_stack_one(job: tuple[str, float, str, float]) -> dict:
    axis, value, plant, duration_s = job
    tracking = atlas_full_stack.run_point(axis, value, plant, duration_s)
    return {"I_x": tracking["I_x"], "I_y": tracking["I_y"]}


def run_atlas(
    out: Path, *, quick: bool = False, workers: int | None = None, duration_s: float | None = None
) -> dict:
    """Everything the atlas measures, into out; returns results.json's content. duration_s
    overrides the runs' length (default 140 s, 10 s with quick)."""
    out.mkdir(parents=True, exist_ok=True)
    duration = duration_s or (atlas.QUICK_DURATION_S if quick else None)
    axes, maps, passes = atlas.plan(quick)
    tuning = atlas.tuning_passes(load_settings())
    points = atlas_full_stack.QUICK_POINTS if quick else atlas_full_stack.POINTS
    stack_jobs = [(a, v, plant, duration or 140.0) for a, v in points for plant in atlas_full_stack.PLANTS]
    every = [*passes, *(p for _, p in tuning)]
    progress = Progress(len(every) + len(stack_jobs), "atlas")
    done = 0
    started = time.perf_counter()
    workers = workers or os.cpu_count() or 1
    outcomes: list = [None] * len(every)
    stack: list = [None] * len(stack_jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(atlas.run_pass, p, duration): ("batch", i) for i, p in enumerate(every)}
        futures |= {pool.submit(_full_stack_one, job): ("stack", i) for i, job in enumerate(stack_jobs)}
        for future in as_completed(futures):
            kind, i = futures[future]
            (outcomes if kind == "batch" else stack)[i] = future.result()
            done += 1
            progress.update(done, f"{kind} {done}/{len(futures)}")
    progress.close()
    results = atlas.assemble(axes, maps, passes, outcomes[: len(passes)])
    results["best"] = atlas.assemble_best(tuning, outcomes[len(passes) :])
    results["full_stack"] = _full_stack_rows(results, stack_jobs, stack)
    results["setup"] = {
        "scenario": atlas.SCENARIO,
        "duration_s": duration or 140.0,
        "quick": quick,
        "controllers": list(atlas.ATLAS_CONTROLLERS),
        "tuning": {
            "points": list(atlas.BEST_POINTS),
            "factors": list(atlas.TUNING_FACTORS),
            "gains": atlas.TUNED_GAINS,
        },
    }
    (out / "results.json").write_text(json.dumps(results, indent=1, allow_nan=False) + "\n")
    draw_figures(results, out)
    (out / "report.md").write_text(write_report(results, time.perf_counter() - started))
    return results


def _full_stack_rows(results: dict, jobs: list, outcomes: list) -> list[dict]:
    """Each full-stack run beside the batch engine at the same point, both on the odometry (the
    host knows no other pose), with their relative difference."""
    rows = []
    for (axis, value, plant, _), got in zip(jobs, outcomes, strict=True):
        entry = results["axes"][axis]
        i = entry["values"].index(value) if value in entry["values"] else None
        batch = entry["proposed"]
        bx = batch["I_x_odometry"][i] if i is not None else None
        by = batch["I_y_odometry"][i] if i is not None else None
        rows.append(
            {
                "axis": axis,
                "value": value,
                "controller": "proposed",
                "plant": plant,
                "I_x": got["I_x"],
                "I_y": got["I_y"],
                "batch_I_x": bx,
                "batch_I_y": by,
                "difference_x": None if bx is None else got["I_x"] / bx - 1.0,
                "difference_y": None if by is None else got["I_y"] / by - 1.0,
            }
        )
    return rows


def main(out: Path, quick: bool) -> int:
    try:
        results = run_atlas(out, quick=quick)
    except FullStackError as exc:
        print(f"\natlas: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"\natlas: error: {exc.filename or out}: {exc.strerror}", file=sys.stderr)
        return 2
    nominal = results["nominal"]["proposed"]
    print(f"nominal (proposed): I_x {nominal['I_x']:.4f} I_y {nominal['I_y']:.4f}")
    print(f"report: {display_path(out)}/report.md, results.json and the figures")
    return 0
