"""Every controller the host can run, by name: the paper's controller with either filter input,
its extension that learns the actuator too, its MLP baseline and the two practical baselines, built from the settings' gains;
and any other by a plug-in spec (host/control/plugins.py)."""

from __future__ import annotations

from host.control.baselines import ComputedTorqueController, PIController
from host.control.gains import Settings
from host.control.interface import Controller
from host.control.mlp import MLPController
from host.control.neuron import NeuronController
from host.control.neuron_actuator import ActuatorNeuronController
from host.control.plugins import entry_point_names, is_spec, load_controller
from model.config_file import did_you_mean
from model.robot import RobotParams

CONTROLLERS = ("proposed", "proposed-ec", "proposed-actuator", "mlp", "pi", "computed-torque")


def make_controller(
    name: str, robot: RobotParams, settings: Settings, *, true_mass_kg=None, true_inertia_kgm2=None
) -> Controller:
    """The controller called name for this robot with the settings' gains. The MLP and
    computed-torque controllers need Measurement.velocity (simulations only); computed torque,
    the ideal reference, knows the true m and I (robot's, or per robot true_mass_kg and
    true_inertia_kgm2). name may also be a plug-in spec (module:factory, file.py:factory or an
    entry point's name; host/control/plugins.py), built by its factory and checked. Raises
    ValueError listing the known names when name is none of them (plugins.PluginError, a
    ValueError, for a plug-in that fails)."""
    kin = settings.kinematic
    if name == "proposed":
        return NeuronController(robot, kin, settings.proposed, filter_input="vc")
    if name == "proposed-ec":
        return NeuronController(robot, kin, settings.proposed, filter_input="ec")
    if name == "proposed-actuator":
        return ActuatorNeuronController(robot, kin, settings.proposed_actuator)
    if name == "mlp":
        return MLPController(robot, kin, settings.mlp)
    if name == "pi":
        return PIController(robot, kin, settings.pi)
    if name == "computed-torque":
        return ComputedTorqueController(robot, kin, settings.computed_torque, true_mass_kg, true_inertia_kgm2)
    if is_spec(name):
        return load_controller(name, robot, settings)
    known = (*CONTROLLERS, *entry_point_names())
    raise ValueError(
        f"unknown controller {name!r}{did_you_mean(name, known)} (known controllers: {', '.join(known)}; "
        "or a plug-in module:factory or path/to/file.py:factory)"
    )
