"""Every controller the host can run, by name: the paper's controller with either filter input,
its MLP baseline and the two practical baselines, built from the settings' gains."""

from __future__ import annotations

from .baselines import ComputedTorqueController, PIController
from .controller import Controller
from .gains import Settings
from .mlp import MLPController
from .neuron import NeuronController
from .params import RobotParams

CONTROLLERS = ("proposed", "proposed-ec", "mlp", "pi", "computed-torque")


def make_controller(name: str, robot: RobotParams, settings: Settings) -> Controller:
    """The controller called name for this robot with the settings' gains. The MLP and
    computed-torque controllers need Measurement.velocity (simulations only). Raises ValueError
    listing the known names when name is not one of them."""
    kin = settings.kinematic
    if name == "proposed":
        return NeuronController(robot, kin, settings.proposed, filter_input="vc")
    if name == "proposed-ec":
        return NeuronController(robot, kin, settings.proposed, filter_input="ec")
    if name == "mlp":
        return MLPController(robot, kin, settings.mlp)
    if name == "pi":
        return PIController(robot, kin, settings.pi)
    if name == "computed-torque":
        return ComputedTorqueController(robot, kin, settings.computed_torque)
    raise ValueError(f"unknown controller {name!r}; known controllers: {', '.join(CONTROLLERS)}")
