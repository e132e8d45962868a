"""The rigid-body plant's C substep (sim_mcu/plants/csrc/pymunk.c) beyond its pinned trajectories: its
math.hypot and its linear solve, a missing library, and errors raised between its pieces."""

from __future__ import annotations

import ctypes
import math
import random

import numpy as np
import pytest

from model.robot import load_robot
from model.scenario import PayloadEvent
from sim_mcu.plants.pymunk import PymunkPlant, load_pymunk_config, native

ROBOT = load_robot()
# A payload that leaves 0.01 kg with the centre of mass far ahead: I − m0·x0²·(m0/m − 1) < 0.
FATAL_PAYLOAD = PayloadEvent(0.05, 0.01 - ROBOT.mass_kg)


def test_its_hypot_is_pythons_to_the_bit():
    hypot = native.library().pp_hypot
    rng = random.Random(16)
    pairs = [(0.0, 0.0), (-0.0, 3.0), (math.inf, math.nan), (math.nan, 1.0), (5e-324, 1e-310), (1e308, 1e308)]
    for _ in range(100_000):
        scale = 10.0 ** rng.uniform(-12, 12)
        pairs.append((rng.uniform(-1, 1) * scale, rng.uniform(-1, 1) * scale * 10.0 ** rng.uniform(-8, 8)))
    for _ in range(20_000):  # below 2^-1024 CPython 3.11 takes another path, which a robot at rest meets
        scale = 2.0 ** rng.uniform(-1075, -1000)
        pairs.append((rng.uniform(-1, 1) * scale, rng.uniform(-1, 1) * scale * 2.0 ** rng.uniform(-30, 3)))
    mismatched = [
        (x, y)
        for x, y in pairs
        if not (hypot(x, y) == math.hypot(x, y) or (math.isnan(hypot(x, y)) and math.isnan(math.hypot(x, y))))
    ]
    assert mismatched == []
    # libm's hypot is not Python's: the two differ on some of these, so the test tells them apart
    libm = ctypes.CDLL("libm.so.6").hypot
    libm.argtypes, libm.restype = [ctypes.c_double, ctypes.c_double], ctypes.c_double
    assert any(libm(x, y) != math.hypot(x, y) for x, y in pairs[6:])


@pytest.mark.parametrize("seed", range(5))
def test_its_solve_pivots_and_solves_five_unknowns(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(5, 5))
    a[np.arange(5), np.arange(5)] = 0.0  # every diagonal pivot would divide by 0
    a[0, 1:] = 0.0  # and the first unknown's factors are 0 in one row
    a[0, 0] = rng.normal()
    b = rng.normal(size=5)
    rows = ((ctypes.c_double * 6) * 5)(*[(ctypes.c_double * 6)(*a[i], b[i]) for i in range(5)])
    x = (ctypes.c_double * 5)()
    native.library().pp_solve5(rows, x)
    assert np.allclose(list(x), np.linalg.solve(a, b), rtol=1e-12, atol=1e-12)


def test_a_plant_without_its_library_names_the_file_and_the_command(monkeypatch, tmp_path):
    native.library.cache_clear()
    monkeypatch.setattr(native, "LIBRARY", tmp_path / "plant_pymunk.so")
    try:
        with pytest.raises(
            FileNotFoundError, match=r"plant_pymunk\.so is missing: build it with `make firmware`"
        ):
            PymunkPlant(ROBOT)
    finally:
        native.library.cache_clear()


def test_an_error_between_pieces_is_raised_by_step_and_the_plant_stays_where_it_was():
    plant = PymunkPlant(ROBOT, load_pymunk_config(), payload=[FATAL_PAYLOAD])
    plant.step(0.04, 6.0, 6.0)
    with pytest.raises(ValueError, match="moment of inertia non-positive"):
        plant.step(0.02, 6.0, 6.0)
    assert plant.t_s == pytest.approx(0.05)  # stopped at the event


def test_a_payload_that_would_tip_the_robot_over_is_an_error_at_its_time():
    # the centre of gravity m0·x0/m moves past the caster's contact (0.17 m) when m < 2.1 kg
    plant = PymunkPlant(ROBOT, load_pymunk_config(), payload=[PayloadEvent(0.05, 2.0 - ROBOT.mass_kg)])
    with pytest.raises(ValueError, match="centre of gravity 0.18 m ahead of the axle, beyond the caster"):
        plant.step(0.1, 6.0, 6.0)


def test_a_state_gone_to_nan_is_an_error_not_a_silent_nan():
    plant = PymunkPlant(ROBOT, load_pymunk_config())
    plant.step(0.01, 6.0, 6.0)
    plant._c.w[0] = math.nan
    with pytest.raises(ValueError, match=r"state is not finite at t = 0\.020000 s"):
        plant.step(0.01, 6.0, 6.0)


def test_an_error_between_pieces_comes_out_of_the_emulators_chunk_loop():
    from sim_mcu.flash import flashed_image
    from sim_mcu.machine import Machine
    from sim_mcu.mcu import Mcu

    mcu = Mcu(flashed_image())
    mcu.reset()
    plant = PymunkPlant(ROBOT, load_pymunk_config(), payload=[FATAL_PAYLOAD])
    machine = Machine(mcu, plant, ROBOT)
    machine.start_scenario()
    with pytest.raises(ValueError, match="moment of inertia non-positive"):
        machine.run(200, 5000)
    assert plant.t_s == pytest.approx(0.05)
