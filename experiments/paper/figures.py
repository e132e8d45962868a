"""The paper's figures, drawn from a `make paper` output folder: its run logs and results.json."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from host.outputs import plot_run, read_log
from model.config_file import display_path

RESULTS = "results.json"
SWEEP_PNG = "sweep.png"


@dataclass(frozen=True)
class RunFigure:
    """Fig. 5 A-C (or A-B) of one run, from its log."""

    png: str
    run: str  # the run's folder in the output folder
    title: str
    pose: str = ""  # column suffix: "" = the host's odometry, "_true" = a simulation's true pose
    panels: str = "ABC"


RUN_FIGURES = (
    RunFigure("fig5_circle_proposed.png", "circle_proposed", "Fig. 5: circle, proposed", "_true"),
    RunFigure("fig5_circle_mlp.png", "circle_mlp", "circle, MLP controller", "_true"),
    RunFigure("fig6_square.png", "square", "Fig. 6: square, proposed", "_true", "AB"),
    RunFigure("fig9_experiment.png", "experiment", "Figs. 9-10 analogue: experiment, full stack (odometry)"),
)


class FiguresError(Exception):
    """An input of the figures is missing or unreadable; the message says which."""


def log_path(out: Path, run: str) -> Path:
    return out / run / "log.csv"


def plot_sweep(sweep: dict[str, dict[str, list[float]]], path: Path) -> None:
    """Box plots of each controller's I_x and I_y over the sweep's robots (whiskers 5-95 %)."""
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


def _inputs(out: Path) -> dict[str, dict[str, list[float]]]:
    """Checks that every input is there before any figure is drawn (a failure leaves the old
    figures in place); returns the sweep's per-robot indices from results.json."""
    if not out.is_dir():
        raise FiguresError(f"{display_path(out)}: no such folder; `make paper` or `make atlas` writes it")
    needed = [RESULTS, *(log_path(Path(), f.run).as_posix() for f in RUN_FIGURES)]
    missing = [name for name in needed if not (out / name).is_file()]
    if missing:
        raise FiguresError(f"{display_path(out)}: missing {', '.join(missing)}; rerun `make paper`")
    shown = display_path(out / RESULTS)
    try:
        results = json.loads((out / RESULTS).read_text(encoding="utf-8"))
    except ValueError as exc:
        raise FiguresError(f"{shown}: not JSON ({exc})") from None
    try:
        return results["sweep"]["robots"]
    except (KeyError, TypeError):
        raise FiguresError(f"{shown}: no sweep.robots (the per-robot indices); rerun `make paper`") from None


def draw_figures(out: Path) -> list[Path]:
    """Every figure of the output folder out, redrawn from its files; returns their paths."""
    sweep = _inputs(out)
    for fig in RUN_FIGURES:
        plot_run(read_log(log_path(out, fig.run)), out / fig.png, fig.title, pose=fig.pose, panels=fig.panels)
    plot_sweep(sweep, out / SWEEP_PNG)
    return [*(out / fig.png for fig in RUN_FIGURES), out / SWEEP_PNG]


def _atlas_results(out: Path) -> dict | None:
    """results.json of an atlas folder (it has axes and maps), else None."""
    try:
        data = json.loads((out / RESULTS).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and {"axes", "maps", "setup"} <= set(data) else None


def main(out: Path) -> int:
    """Redraw the figures of a `paper` or an `atlas` output folder."""
    try:
        atlas = _atlas_results(out)
        if atlas is not None:
            from experiments.atlas.report import draw_figures as draw_atlas

            drawn = draw_atlas(atlas, out)
        else:
            drawn = draw_figures(out)
    except FiguresError as exc:
        print(f"figures: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"figures: error: {exc.filename or out}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"figures: {', '.join(p.name for p in drawn)} redrawn in {display_path(out)}")
    return 0
