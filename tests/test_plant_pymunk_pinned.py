"""The rigid-body plant's trajectories, bit for bit, across its code paths.

Each case drives a PymunkPlant through an uneven pattern of step lengths (like the emulator's
chunks) and voltages that start, reverse, stop and saturate, so that every branch of the substep
runs: slipping and gripping tyres, stuck and sliding drives, open and closed gears, massless free
wheels, the caster, floor patches, pushes, payload events, the disturbance and a timed obstacle
that the robot runs into. The SHA-256 of every state after every step is pinned here.

A change meant to alter the plant's behaviour updates them in the same commit and says why.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import pytest

from model.robot import load_robot
from model.scenario import Box, Disturbance, FloorPatch, PayloadEvent, Push
from sim_mcu.plants.pymunk import PymunkPlant, load_pymunk_config

ROBOT = load_robot()
CONFIG = load_pymunk_config()
SPANS_S = (1e-3, 3.7e-4, 6.3e-4, 1e-3, 2.1e-3, 1e-3, 8e-5)
SUPPLY_V = ROBOT.supply_V
# (seconds, u_r_V, u_l_V): start, turn, reverse, stop, saturate, spin
VOLTAGES = (
    (0.6, 6.0, 6.0),
    (0.4, 9.0, 3.0),
    (0.3, -6.0, -6.0),
    (0.3, 0.0, 0.0),
    (0.4, SUPPLY_V, SUPPLY_V),
    (0.3, 0.5, -0.5),
    (0.4, -SUPPLY_V, SUPPLY_V),
    (0.3, 2.0, 2.5),
)


def _world(config) -> dict:
    return dict(
        config=config,
        initial_pose=(0.1, -0.2, 0.3),
        disturbance=Disturbance(0.4, 3.0),
        payload=[PayloadEvent(0.9, 1.5), PayloadEvent(2.2, -0.5)],
        pushes=[Push(0.5, 0.3, 2.0, 0.1), Push(1.7, 0.05, -30.0, 3.0)],
        patches=[FloorPatch((-1.0, -1.0), (0.35, 1.0), 0.15, from_s=0.2, until_s=2.5)],
        obstacles=[Box((0.47, -0.2), (0.04, 1.6), 0.0, from_s=0.4)],
    )


CASES = {
    "default": _world(CONFIG),
    "ideal": _world(replace(CONFIG, ideal=True)),
    "backlash, massless wheels": _world(CONFIG.only("backlash")),
    "backlash, inertia, friction": _world(CONFIG.only("backlash", "inertia", "friction")),
    "tyre": _world(CONFIG.only("tyre")),
    "mass and caster": _world(CONFIG.only("mass", "caster", "tyre")),
    "dead zone and saturation": _world(CONFIG.only("dead_zone", "saturation", "inertia")),
    "no tyre slip": _world(CONFIG.only("mass", "inertia", "backlash", "friction", "caster")),
    "quarter-ms substeps": {**_world(CONFIG), "max_substep_s": 2.5e-4},
    "frictionless floor": {**_world(CONFIG), "floor_mu": 0.0},
}

SHA256 = {
    "backlash, inertia, friction": "16519d8639bfd894b83f545af64f247b25be9e6b777ff7f4123244254a995a32",
    "backlash, massless wheels": "bc55782f93ed3f5a03a8d22c89bfcf14baa40e64d44b24f3474774c6a9b71b78",
    "frictionless floor": "4cf19ae98f52a666717e8db3a90d8e639c19b0a462e5032a3b3128682757cd7a",
    "dead zone and saturation": "077eb56632206da163137f41f270f4258b97c307c5adc592bd726e46730ea121",
    "default": "f8b0fc9b2c0d3812dba152b687808e63373bc759aee61bc5cd87bd6e5229d817",
    "ideal": "99b996e715ea930f5f9283bbcf5aa7af9772750a853a4f30b3f449e6e8ef90c2",
    "mass and caster": "66a018cc63b1fde437847f22eb9a57c4b733ecf04c70623296cbb5c0661b4573",
    "no tyre slip": "8ba54346e78aedfc978568f817576369b6348e141aedb6f78158f9a95c3453f9",
    "quarter-ms substeps": "bf3f2fca099ac79486c087829e5c7d5584e57c1dad07060b9fe8cafb09552e4d",
    "tyre": "8da3d2b447022a8ded9a5cc58048483f6d237b14ec1abba242ee96b89456d28c",
}


def trajectory_sha256(plant: PymunkPlant) -> str:
    digest = hashlib.sha256()
    i = 0
    for seconds, u_r, u_l in VOLTAGES:
        end = plant.t_s + seconds
        while plant.t_s < end:
            plant.step(SPANS_S[i % len(SPANS_S)], u_r, u_l)
            i += 1
            state = (
                plant.t_s,
                plant.mass_kg,
                plant.pose(),
                plant.velocity(),
                plant.motor_angles_rad(),
                plant.wheel_angles_rad(),
                plant.gear_gap_rad(),
                plant.slip_m_s(),
                plant.caster_angle_rad,
            )
            digest.update(repr(state).encode())
    return digest.hexdigest()


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_plant_follows_its_pinned_trajectory(case):
    assert trajectory_sha256(PymunkPlant(ROBOT, **CASES[case])) == SHA256[case]
