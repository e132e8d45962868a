"""The controllers the host can run, by name."""

from __future__ import annotations

from .controller import Controller
from .gains import Settings
from .neuron import NeuronController
from .params import RobotParams

CONTROLLERS = ("proposed", "proposed-ec")


def make_controller(name: str, robot: RobotParams, settings: Settings) -> Controller:
    """Raises ValueError listing the known names when name is not one of them."""
    if name == "proposed":
        return NeuronController(robot, settings.kinematic, settings.proposed, filter_input="vc")
    if name == "proposed-ec":
        return NeuronController(robot, settings.kinematic, settings.proposed, filter_input="ec")
    raise ValueError(f"unknown controller {name!r}; known controllers: {', '.join(CONTROLLERS)}")
