"""When an atlas point breaks, how a controller scores, and the scorecard (points.csv), all from
the metrics of model.metrics that every run carries.

A point breaks (our rule; each broken point says why):
- "diverged": model.metrics.Divergence;
- "steady-state error": its steady-state RMS position error is outside the settling band and
  over SS_FACTOR times the same controller's at the trajectory's nominal point, or outside the
  band where that nominal is outside it too (so that a controller holding 0.01 mm is not broken
  at 0.03 mm, and one that does not hold the band breaks at nominal already);
- "heading error": the same for the steady-state heading error and HEADING_BAND_RAD;
- "saturation": a wheel at the supply voltage in more than SATURATION_LIMIT of the steady-state
  window's samples (a feasible steady state needs none; 2 % leaves room for isolated samples);
- "oscillation": a sustained tone in the wheel-speed error (model.metrics).
A run too short to reach the steady-state window is judged on divergence alone. The paper's
rule (an index over twice nominal) is kept beside it as breaking_point_indices.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from model.metrics import HEADING_BAND_RAD, SETTLE_BAND_M

SS_FACTOR = 2.0  # the paper's own factor for its indices
SATURATION_LIMIT = 0.02

REASONS = ("diverged", "steady-state error", "heading error", "saturation", "oscillation")


def _over(value, nominal, band: float) -> bool:
    """Outside the band, and either over SS_FACTOR times nominal or with a nominal outside it too."""
    if value is None or value <= band:
        return False
    return nominal is None or nominal > band or value > SS_FACTOR * nominal


def broke_because(m: dict, nominal: dict) -> list[str]:
    """Why the run with metrics m breaks, given the same controller's nominal run on the same
    trajectory (nominal); [] when it holds. A missing run (a failed task) is diverged."""
    if m.get("I_x") is None or m.get("diverged"):
        return ["diverged"]
    reasons = []
    if _over(m.get("ss_rms_m"), nominal.get("ss_rms_m"), SETTLE_BAND_M):
        reasons.append("steady-state error")
    if _over(m.get("ss_heading_rms_rad"), nominal.get("ss_heading_rms_rad"), HEADING_BAND_RAD):
        reasons.append("heading error")
    if (m.get("saturation_frac") or 0.0) > SATURATION_LIMIT:
        reasons.append("saturation")
    if m.get("oscillation"):
        reasons.append("oscillation")
    return reasons


def breaking_points(values: list[float], nominal_value: float, reasons: list[list[str]]) -> dict:
    """On each side of nominal the first value, going outward, where the point breaks, and why
    (None, [] where none does); a broken nominal point is both sides' breaking point."""
    centre = values.index(nominal_value)
    out: dict = {}
    for side, order in (("low", range(centre, -1, -1)), ("high", range(centre, len(values)))):
        k = next((k for k in order if reasons[k]), None)
        out[side] = None if k is None else values[k]
        out[f"{side}_because"] = [] if k is None else reasons[k]
    return out


def holds_share(entry: dict, controller: str) -> float:
    """The share of an axis's values at which the controller holds."""
    broken = entry[controller]["broke_because"]
    return sum(not r for r in broken) / len(broken)


def ss_ratio(entry: dict, controller: str, controllers: tuple[str, ...]) -> float | None:
    """The geometric mean, over the axis's values where the controller holds, of its steady-state
    error over the smallest of the controllers that hold there (1: always the best); None where
    it holds nowhere or the runs did not reach steady state."""
    logs = []
    for k in range(len(entry["values"])):
        mine = entry[controller]["ss_rms_m"][k]
        if entry[controller]["broke_because"][k] or not mine:
            continue
        best = min(
            (entry[c]["ss_rms_m"][k] or math.inf) for c in controllers if not entry[c]["broke_because"][k]
        )
        logs.append(math.log(mine / best))
    return math.exp(sum(logs) / len(logs)) if logs else None


def scores(trajectories: dict, controllers: tuple[str, ...]) -> dict:
    """Per controller: the share of the points it holds on each trajectory's axes, their mean,
    the geometric mean of ss_ratio over the axes, and the ranking: by the mean share held, then
    by the steady-state ratio (smaller first)."""
    held: dict[str, dict[str, float]] = {}
    ratios: dict[str, list[float]] = {c: [] for c in controllers}
    for trajectory, result in trajectories.items():
        for axis, entry in result["axes"].items():
            held[f"{trajectory}/{axis}"] = {c: holds_share(entry, c) for c in controllers}
            for c in controllers:
                ratio = ss_ratio(entry, c, controllers)
                if ratio is not None:
                    ratios[c].append(ratio)
    mean = {c: sum(h[c] for h in held.values()) / len(held) if held else 0.0 for c in controllers}
    ss = {c: math.exp(sum(map(math.log, r)) / len(r)) if r else None for c, r in ratios.items()}
    ranking = sorted(controllers, key=lambda c: (-mean[c], ss[c] if ss[c] is not None else math.inf))
    return {"held": held, "mean": mean, "ss_ratio": ss, "ranking": ranking}


POINT_COLUMNS = (
    "controller", "trajectory", "axis", "value", "I_x", "I_y", "settling_s", "peak_error_m", "ss_rms_m",
    "ss_heading_rms_rad", "effort_rms_V", "saturation_frac", "oscillation", "diverged", "broke_because",
    "oscillation_amplitude_m_s", "oscillation_hz", "payload_recovery_s", "load_recovery_s", "max_error",
    "effort", "saturated", "index_doubled",
)  # fmt: skip


def point_rows(trajectories: dict, controllers: tuple[str, ...]) -> list[dict]:
    """One row per run of the axes (the nominal run on each axis of its trajectory), as
    POINT_COLUMNS."""
    rows = []
    for trajectory, result in trajectories.items():
        for axis, entry in result["axes"].items():
            for c in controllers:
                cols = entry[c]
                for k, value in enumerate(entry["values"]):
                    row = {"controller": c, "trajectory": trajectory, "axis": axis, "value": value}
                    for key in POINT_COLUMNS[4:]:
                        if key == "broke_because":
                            row[key] = "+".join(cols["broke_because"][k])
                        elif key == "index_doubled":
                            row[key] = int(cols["index_doubled"][k])
                        else:
                            x = cols[key][k]
                            row[key] = int(x) if isinstance(x, bool) else ("" if x is None else x)
                    rows.append(row)
    return rows


def write_points(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=POINT_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def worst_point(trajectories: dict, controller: str) -> dict:
    """The controller's worst run: the one broken for the most reasons, then the one with the
    largest steady-state error (the largest one where it holds everywhere)."""

    def badness(item):
        _, _, k, cols = item
        ss = cols["ss_rms_m"][k]
        return (len(cols["broke_because"][k]), -math.inf if ss is None else ss)

    items = [
        (trajectory, axis, k, entry[controller])
        for trajectory, result in trajectories.items()
        for axis, entry in result["axes"].items()
        for k in range(len(entry["values"]))
    ]
    trajectory, axis, k, cols = max(items, key=badness)
    value = trajectories[trajectory]["axes"][axis]["values"][k]
    return {"trajectory": trajectory, "axis": axis, "value": value, "broke_because": cols["broke_because"][k]}
