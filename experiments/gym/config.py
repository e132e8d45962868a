"""The tracking environment's task file (config/gym.toml): the ranges of the conditions each reset
draws, and the reward's weights. Errors are ConfigErrors naming the file and the field."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from model.config_file import REPO_ROOT, TomlTable, display_path, read_toml

DEFAULT_TASK = REPO_ROOT / "config" / "gym.toml"

# The atlas's axes a reset draws, in the order they are drawn; the nominal value of each.
CONDITIONS = {"motor_model_error": 1.0, "payload": 1.0, "gear_ratio": 147.0, "coulomb_friction": 0.0}


@dataclass(frozen=True)
class Task:
    """ranges: condition -> (low, high); the reward's weights (config/gym.toml [reward])."""

    ranges: dict[str, tuple[float, float]]
    position_scale_m: float
    voltage_weight: float
    source: str = ""

    def nominal(self) -> Task:
        """The same task on the paper's robot: every range collapsed to its nominal value."""
        return Task({k: (v, v) for k, v in CONDITIONS.items()}, self.position_scale_m, self.voltage_weight)


def load_task(path: str | Path = DEFAULT_TASK) -> Task:
    path = Path(path)
    top = TomlTable(display_path(path), read_toml(path))
    cond = top.table("conditions", tuple(CONDITIONS))
    ranges = {}
    for name in CONDITIONS:
        low, high = cond.numbers(name, 2, nonnegative=True)
        if low > high:
            raise cond.error(name, f"must be [low, high] with low <= high, got {[low, high]}")
        if name != "coulomb_friction" and low <= 0.0:
            raise cond.error(name, f"must be a range of positive numbers, got {[low, high]}")
        ranges[name] = (low, high)
    reward = top.table("reward", ("position_scale_m", "voltage_weight"))
    task = Task(
        ranges,
        reward.number("position_scale_m", positive=True),
        reward.number("voltage_weight", nonnegative=True),
        top.file,
    )
    for table in (cond, reward, top):
        table.finish()
    return task
