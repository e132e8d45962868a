"""The settings and robot files an experiment runs with (--config, --robot), the `--set`
overrides over them and the `--believe` overrides of the robot that only the controllers are
given: checked once on the command line, then carried by every task as plain values, so that a
worker (a local process, a Dask worker, the full stack's host and emulator) loads exactly what
the command line asked for."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host.control.gains import (
    DEFAULT_SETTINGS,
    Settings,
    believed_overrides,
    load_settings,
    split_overrides,
)
from model.config_file import Override, display_path, parse_overrides
from model.robot import DEFAULT_ROBOT, RobotParams, load_robot


@dataclass(frozen=True)
class Configuration:
    settings_file: str | None = None  # absolute path; None: config/controller.toml
    robot_file: str | None = None  # absolute path; None: config/robot.toml
    overrides: tuple[str, ...] = ()  # `section.key=value`, in the order given
    believe: tuple[str, ...] = ()  # robot `section.key=value` for the controllers, over overrides

    @classmethod
    def from_command_line(
        cls,
        config: Path | None,
        robot: Path | None,
        overrides: list[str] | tuple[str, ...] = (),
        believe: list[str] | tuple[str, ...] = (),
    ) -> Configuration:
        """The command line's choice, read once to check it: raises ConfigError naming the file
        and field, or the override."""
        found = cls(
            str(config.resolve()) if config else None,
            str(robot.resolve()) if robot else None,
            tuple(o.text for o in parse_overrides(overrides)),
            tuple(o.text for o in believed_overrides(believe)),
        )
        found.settings()
        found.robot()
        found.believed_robot()
        return found

    @classmethod
    def from_params(cls, params: dict[str, Any] | None) -> Configuration:
        """A task's "config" parameter back (None: the defaults)."""
        if not params:
            return cls()
        believe = tuple(params.get("believe", ()))
        return cls(params["settings_file"], params["robot_file"], tuple(params["overrides"]), believe)

    @property
    def is_default(self) -> bool:
        return self == Configuration()

    def params(self) -> dict[str, Any]:
        """What a task carries: nothing for the defaults, and no "believe" without one, so that
        their tasks stay as they were (and --resume keeps them)."""
        if self.is_default:
            return {}
        as_json = {"settings_file": self.settings_file, "robot_file": self.robot_file}
        as_json |= {"overrides": list(self.overrides)}
        return {"config": as_json | ({"believe": list(self.believe)} if self.believe else {})}

    def _split(self) -> tuple[tuple[Override, ...], tuple[Override, ...]]:
        return split_overrides(self.overrides)

    def settings(self) -> Settings:
        return load_settings(self.settings_file or DEFAULT_SETTINGS, self._split()[0])

    def robot(self) -> RobotParams:
        """The true robot: the plant's."""
        return load_robot(self.robot_file or DEFAULT_ROBOT, self._split()[1])

    def believed_robot(self) -> RobotParams:
        """The robot the controllers are given: the true one with the --believe overrides."""
        robot_set = self._split()[1] + believed_overrides(self.believe)
        return load_robot(self.robot_file or DEFAULT_ROBOT, robot_set)

    @property
    def settings_path(self) -> Path:
        return Path(self.settings_file) if self.settings_file else DEFAULT_SETTINGS

    @property
    def robot_path(self) -> Path:
        return Path(self.robot_file) if self.robot_file else DEFAULT_ROBOT

    def host_args(self, *, files: bool = True, skip: tuple[str, ...] = ()) -> list[str]:
        """`python -m host run`'s --config and --robot (unless not files), --set and --believe
        for this configuration; skip, keys whose overrides are left out (a run's own files set
        them)."""
        args = ["--config", str(self.settings_path), "--robot", str(self.robot_path)] if files else []
        settings_set, robot_set = self._split()
        return args + _set_args(settings_set + robot_set + believed_overrides(self.believe), skip)

    def emulator_args(self, *, files: bool = True, skip: tuple[str, ...] = ()) -> list[str]:
        """`python -m sim_mcu`'s --robot (unless not files) and --set (the robot file's
        overrides only)."""
        args = ["--robot", str(self.robot_path)] if files else []
        return args + _set_args(self._split()[1], skip)

    def record(self) -> dict[str, Any]:
        """As results.json records it."""
        return {
            "settings": display_path(self.settings_path),
            "robot": display_path(self.robot_path),
            "overrides": list(self.overrides),
            "believe": list(self.believe),
        }


def _set_args(overrides: tuple[Override, ...], skip: tuple[str, ...]) -> list[str]:
    return [a for o in overrides if o.keys[-1] not in skip for a in (o.option, o.text)]


DEFAULTS = Configuration()  # config/controller.toml and config/robot.toml, no overrides
