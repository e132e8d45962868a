"""The analytic plant's C integration (sim_mcu/plants/csrc/analytic.c) gives the bits of the model's
Python implementation, sim_mcu.plants.analytic.rk4, stepped piece by piece along a Timeline as the plant
was before it moved to C: the lockstep logs pinned by tests/test_lockstep_hash.py depend on it."""

from __future__ import annotations

import math
import random

import pytest

from model.robot import load_robot, load_voltage_V
from model.scenario import Disturbance, Load, PayloadEvent, Push
from sim_mcu.plants.analytic import AnalyticPlant, motor_angles_rad, rk4
from sim_mcu.plants.interface import Timeline, substeps

ROBOT = load_robot()


class ReferencePlant:
    """AnalyticPlant.step in Python: pieces between the timeline's events, substeps, rk4."""

    def __init__(self, pose, disturbance, payload, pushes, max_substep_s, loads=()):
        self.timeline = Timeline(payload, pushes, loads=loads)
        self.x, self.y, self.th = pose
        self.th0 = self.th
        self.s = self.v = self.w = self.t = 0.0
        self.mass = ROBOT.mass_kg + self.timeline.take_payload(0.0)
        self.amp, self.wf = disturbance.amplitude, disturbance.frequency_rad_s
        self.h_max = max_substep_s
        r, big_r = ROBOT.wheel_radius_m, ROBOT.half_axle_m
        self.gains = (ROBOT.torque_gain / r, ROBOT.torque_gain * big_r / r)
        self.damping = (2.0 * ROBOT.damping / r**2, 2.0 * ROBOT.damping * big_r**2 / r**2)

    def step(self, dt_s, u_r, u_l):
        t_end = self.t + dt_s
        for start, stop in self.timeline.pieces(self.t, t_end):
            span = stop - start
            if span > 0.0:
                n = substeps(span, self.h_max)
                force, torque = self.timeline.push(start + 0.5 * span)
                load_r, load_l = self.timeline.load(start + 0.5 * span)
                u_r_net = u_r - load_voltage_V(ROBOT, load_r)
                u_l_net = u_l - load_voltage_V(ROBOT, load_l)
                m = self.mass
                j = ROBOT.inertia_kgm2 - m * ROBOT.com_offset_m**2
                k = (
                    (self.gains[0] * (u_r_net + u_l_net) + force) / m,
                    (self.gains[1] * (u_r_net - u_l_net) + torque) / j,
                    self.damping[0] / m,
                    self.damping[1] / j,
                    self.amp / m,
                    self.amp / j,
                )
                state = (self.x, self.y, self.th, self.s, self.v, self.w)
                state = rk4(state, k, ROBOT.com_offset_m, self.wf, start, span / n, n, bool(k[4] or k[5]))
                self.x, self.y, self.th, self.s, self.v, self.w = state
            self.t = stop
            self.mass += self.timeline.take_payload(stop)

    def state(self):
        return (self.t, self.x, self.y, self.th, self.s, self.v, self.w, self.mass)


def random_case(rng: random.Random) -> dict:
    return {
        "initial_pose": (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3)),
        "disturbance": Disturbance(rng.choice([0.0, 0.1, 0.5]), rng.uniform(0.0, 5.0)),
        "payload": [
            PayloadEvent(rng.uniform(0.0, 1.0), rng.uniform(-1.0, 2.0)) for _ in range(rng.randint(0, 3))
        ],
        "pushes": [
            Push(rng.uniform(0.0, 1.0), rng.uniform(0.0, 0.3), rng.uniform(-50, 50), rng.uniform(-5, 5))
            for _ in range(rng.randint(0, 3))
        ],
    }


def random_loads(rng: random.Random) -> list[Load]:
    """One to three loads, overlapping or not, some to the end of the run."""
    loads = []
    for _ in range(rng.randint(1, 3)):
        t_s = rng.uniform(0.0, 1.0)
        until_s = rng.choice([math.inf, t_s + rng.uniform(1e-4, 0.5)])
        loads.append(Load(t_s, rng.uniform(-2.0, 2.0), rng.choice([0.0, rng.uniform(-2.0, 2.0)]), until_s))
    return loads


@pytest.mark.parametrize(
    "seed, loaded", [(seed, False) for seed in range(8)] + [(8, True), (9, True), (10, True)]
)
def test_the_c_plant_gives_the_bits_of_the_python_model(seed, loaded):
    rng = random.Random(seed)
    case = random_case(rng)
    if loaded:
        case["loads"] = random_loads(rng)
    plant = AnalyticPlant(ROBOT, **case)
    reference = ReferencePlant(
        case["initial_pose"],
        case["disturbance"],
        case["payload"],
        case["pushes"],
        plant.max_substep_s,
        case.get("loads", ()),
    )
    for _ in range(1500):
        # the emulator's chunk spans (1 ms, cut short at a byte or a drive change), and longer
        dt = rng.choice([0.001, 0.000088, 0.0002, 0.016, rng.uniform(0.0, 0.003)])
        u = (rng.uniform(-12, 12), rng.uniform(-12, 12))
        plant.step(dt, *u)
        reference.step(dt, *u)
        assert plant.state() == reference.state()
    assert plant.motor_angles_rad() == motor_angles_rad(ROBOT, reference.s, reference.th, reference.th0)
    assert plant.t_s > 1.0  # past every event


def test_a_1_ms_step_late_in_a_run_takes_one_substep_as_early():
    """t_end − t rounds to 1 ms + 4.8e-15 s at t = 100 s: still one substep of it, not two."""
    plant = AnalyticPlant(ROBOT)
    plant._c.t_s = 100.0
    plant.step(0.001, 5.0, 5.0)
    span = (100.0 + 0.001) - 100.0
    k = (ROBOT.torque_gain / ROBOT.wheel_radius_m * 10.0 / ROBOT.mass_kg, 0.0)
    k += (2.0 * ROBOT.damping / ROBOT.wheel_radius_m**2 / ROBOT.mass_kg, 0.0, 0.0, 0.0)
    one = rk4((0.0,) * 6, k, ROBOT.com_offset_m, 0.0, 100.0, span, 1, False)
    two = rk4((0.0,) * 6, k, ROBOT.com_offset_m, 0.0, 100.0, span / 2, 2, False)
    assert one[4] != two[4]
    assert plant.velocity()[0] == one[4]


def test_a_plant_without_its_library_names_the_file_and_the_command(monkeypatch, tmp_path):
    from sim_mcu.plants import analytic as plant_analytic

    plant_analytic._library.cache_clear()
    monkeypatch.setattr(plant_analytic, "LIBRARY", tmp_path / "plant_analytic.so")
    try:
        with pytest.raises(
            FileNotFoundError, match=r"plant_analytic\.so is missing: build it with `make firmware`"
        ):
            AnalyticPlant(ROBOT)
    finally:
        plant_analytic._library.cache_clear()


def test_a_diverged_plant_stops_the_emulator_with_a_clear_error():
    """A NaN shaft angle would be undefined behaviour as an encoder count: the chunk loop stops."""
    from sim_mcu.flash import flashed_image
    from sim_mcu.machine import Machine
    from sim_mcu.mcu import Mcu

    mcu = Mcu(flashed_image())
    mcu.reset()
    plant = AnalyticPlant(ROBOT)
    machine = Machine(mcu, plant, ROBOT)
    machine.start_scenario()
    plant._c.s_m = math.nan
    with pytest.raises(ValueError, match="motor angles are not finite"):
        machine.run(4, 5000)


def test_a_python_plants_error_comes_out_of_the_chunk_loop_and_the_loop_goes_on():
    """A Python plant is stepped through a ctypes callback; what it raises is raised again by
    Machine.run, and the next run steps it again."""
    from sim_mcu.flash import flashed_image
    from sim_mcu.machine import Machine
    from sim_mcu.mcu import Mcu

    class Flaky:
        t_s = 0.0
        calls = 0

        def step(self, dt_s, u_r_V, u_l_V):
            self.calls += 1
            if self.calls == 3:
                raise KeyError("third step")

        def motor_angles_rad(self):
            return (0.0, 0.0)

    mcu = Mcu(flashed_image())
    mcu.reset()
    plant = Flaky()
    machine = Machine(mcu, plant, ROBOT)
    machine.start_scenario()
    with pytest.raises(KeyError, match="third step"):
        machine.run(10, 5000)
    assert plant.calls == 3
    assert machine.run(4, 5000)[0] == 4
    assert plant.calls == 7
