"""The rigid-body plant: a pymunk 2D robot with the prototype's non-idealities.

The paper's experiment (Section 6) ran on a robot with gear backlash, wheel slippage, actuator dead
zone and saturation and a caster that distorts turns; the analytic plant (analytic.py) has
none of them, this one has all, each switchable in config/pymunk.toml (values and the reasons for
them are there). One module per job: config (the file and its checks), space (the pymunk world),
native (the C substep's library and state, csrc/pymunk.c: tyres, caster, drive trains and
the contact solve) and plant (PymunkPlant: constants, events, read-outs).
"""

from sim_mcu.plants.pymunk.config import DEFAULT_CONFIG, NON_IDEALITIES, PymunkConfig, load_pymunk_config
from sim_mcu.plants.pymunk.plant import PymunkPlant

__all__ = ["DEFAULT_CONFIG", "NON_IDEALITIES", "PymunkConfig", "PymunkPlant", "load_pymunk_config"]
