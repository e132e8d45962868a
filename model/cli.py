"""Command-line parsing for every entry point: a mistake is one clear line, never argparse's
usage block or a traceback."""

from __future__ import annotations

import argparse


class UsageError(Exception):
    """A bad command line; the message says what is wrong. Entry points print it and exit 2."""


class OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise UsageError(f"{self.prog}: {message}")


# `--set section.key=value`, repeatable: one value of a config file replaced (model/config_file.py)
SET_OPTION = {
    "action": "append",
    "default": [],
    "metavar": "SECTION.KEY=VALUE",
    "help": "replace one value of the settings or robot file, e.g. proposed.kv=2.5 (repeatable)",
}
# `--believe section.key=value`, repeatable: a robot-file value only the controllers are given
BELIEVE_OPTION = {
    "action": "append",
    "default": [],
    "metavar": "SECTION.KEY=VALUE",
    "help": "replace one value of the robot file for the controllers only, the plant keeps its own, "
    "e.g. motor.kt_Nm_per_A=0.05 (repeatable)",
}
