"""The atlas's full-stack subset: points of the motor-model, gear-ratio, payload and
sampling-period axes rerun through the firmware in the emulator and the host over the pty, for
the paper's controller and for proposed-actuator.

A point changes what it changes through the same files a user would edit: the host's robot file
(what the controller believes), the emulator's robot file (the true robot) and the host's
controller settings (the period). Both run in lockstep, so every run is exact and repeatable.
Each point runs on the pymunk plant (the prototype's non-idealities) and on the analytic plant
(the batch engine's model), so a difference from the batch splits into the engine's share and
the plant's.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

from experiments.configuration import DEFAULTS, Configuration
from experiments.full_stack import host_on_emulator
from model.robot import RobotParams

# (axis, value): at least 12 points across the motor-model, drive-damping, mass and timing axes
POINTS = (
    ("motor_model_error", 0.5),
    ("motor_model_error", 0.7),
    ("motor_model_error", 1.3),
    ("motor_model_error", 1.5),
    ("gear_ratio", 50.0),
    ("gear_ratio", 100.0),
    ("gear_ratio", 200.0),
    ("payload", 0.5),
    ("payload", 2.0),
    ("payload", 4.0),
    ("sampling_period", 0.008),
    ("sampling_period", 0.032),
    ("sampling_period", 0.064),
)
QUICK_POINTS = (("motor_model_error", 0.5), ("sampling_period", 0.064))
PLANTS = ("pymunk", "analytic")
CONTROLLERS = ("proposed", "proposed-actuator")  # the paper's, and the one that learns the actuator


def with_values(text: str, values: dict[str, float | int]) -> str:
    """A TOML file's text with `key = value` set for each key, each of which must appear once."""
    for key, value in values.items():
        pattern = re.compile(rf"^{re.escape(key)}\s*=\s*[^#\n]*?(\s*#.*)?$", re.MULTILINE)
        text, count = pattern.subn(lambda m, k=key, v=value: f"{k} = {v!r}{m.group(1) or ''}", text)
        if count != 1:
            raise ValueError(f"key {key!r} appears {count} times, expected once")
    return text


def point_values(axis: str, value: float, robot: RobotParams) -> tuple[dict, dict, dict]:
    """(the true robot's, the believed robot's, the settings') values a point sets, over robot."""
    true, believed, settings = {}, {}, {}
    if axis == "motor_model_error":
        believed = {"kt_Nm_per_A": robot.kt_Nm_per_A * value, "kb_V_s_per_rad": robot.kb_V_s_per_rad * value}
    elif axis == "gear_ratio":
        true = believed = {"gear_ratio": value}
    elif axis == "payload":
        true = {"mass_kg": robot.mass_kg * value, "inertia_kgm2": robot.inertia_kgm2 * value}
    elif axis == "sampling_period":
        settings = {"period_ms": round(value * 1000)}
    else:
        raise ValueError(f"the full stack does not run the {axis} axis")
    return true, believed, settings


def point_files(
    axis: str, value: float, folder: Path, config: Configuration = DEFAULTS
) -> tuple[Path, Path, Path]:
    """(the emulator's robot file, the host's robot file, the host's settings) for a point: the
    configuration's files with the point's values (its --set and --believe overrides apply over
    them)."""
    true, believed, settings = _point_keys(axis, value, config)
    text = config.robot_path.read_text()
    paths = (folder / "true.toml", folder / "believed.toml", folder / "controller.toml")
    paths[0].write_text(with_values(text, true))
    paths[1].write_text(with_values(text, believed))
    paths[2].write_text(with_values(config.settings_path.read_text(), settings))
    return paths


def _point_keys(axis: str, value: float, config: Configuration) -> tuple[dict, dict, dict]:
    """point_values with the believed robot's values scaled where the point scales them (a
    believed KT times the motor-model error), as the batch engine does."""
    true, _, settings = point_values(axis, value, config.robot())
    return true, point_values(axis, value, config.believed_robot())[1], settings


def run_point(
    axis: str,
    value: float,
    plant: str,
    duration_s: float,
    controller: str = "proposed",
    config: Configuration = DEFAULTS,
) -> tuple[dict, dict[str, str]]:
    """The host's tracking summary (its indices are on the odometry, all the host has) of one
    point on the full stack, and the run's outputs (log.csv, summary.json) as text."""
    with tempfile.TemporaryDirectory(prefix="atlas-") as tmp:
        folder = Path(tmp)
        true, believed, settings = point_files(axis, value, folder, config)
        keys = _point_keys(axis, value, config)
        emu = ["--clock", "lockstep", "--plant", plant, "--scenario", "circle"]
        emu += ["--robot", str(true), *config.emulator_args(files=False, skip=tuple(keys[0]))]
        host = ["--trajectory", "circle", "--scenario", "circle", "--controller", controller]
        host += ["--duration", f"{duration_s:g}", "--robot", str(believed), "--config", str(settings)]
        host += config.host_args(files=False, skip=(*keys[1], *keys[2]))
        summary = host_on_emulator(folder / "out", emu, host, f"atlas {axis}={value:g} ({plant})")
        files = {name: (folder / "out" / name).read_text() for name in ("log.csv", "summary.json")}
    return summary["tracking"], files


def stack_task(
    axis: str,
    value: float,
    plant: str,
    duration_s: float,
    controller: str = "proposed",
    keep_logs: bool = False,
    config: dict | None = None,
    sources: dict | None = None,
) -> dict:
    """run_point's indices: the full-stack task of the sweep runner. With keep_logs the run's
    outputs travel back too, under "files" (the runner writes them out and keeps them apart);
    sources, a plug-in's digest, only tells tasks apart."""
    tracking, files = run_point(axis, value, plant, duration_s, controller, Configuration.from_params(config))
    result = {"I_x": tracking["I_x"], "I_y": tracking["I_y"]}
    return result | {"files": files} if keep_logs else result
