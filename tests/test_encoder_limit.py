"""The firmware's plausibility limit (firmware/hal.h, HAL_PULSES_PER_TICK_MAX) is derived from
config/robot.toml as firmware/README.md states: the no-load pulses of a 500 us tick, 25 % more,
rounded up to 2^k - 1. The interrupt's assembly (firmware/pic/isr.asm) uses the same value."""

from __future__ import annotations

import math
import re

from simhost import REPO

from model.robot import DEFAULT_ROBOT, load_robot

TICK_S = 0.0005  # HAL_TICKS_PER_MS = 2
MARGIN = 1.25


def _define(path, name: str) -> int:
    found = re.search(rf"^(?:#define\s+{name}|{name}\s+equ)\s+(\d+)u?\b", path.read_text(), re.MULTILINE)
    assert found, f"{name} not in {path}"
    return int(found.group(1))


def test_the_limit_is_the_no_load_count_of_a_tick_with_its_margin_rounded_to_a_mask():
    robot = load_robot(DEFAULT_ROBOT)
    no_load_pulses = robot.supply_V / robot.kb_V_s_per_rad / (2 * math.pi) * robot.encoder_cpr * TICK_S
    limit = 2 ** math.ceil(math.log2(MARGIN * no_load_pulses + 1)) - 1
    assert round(no_load_pulses, 1) == 20.8
    assert _define(REPO / "firmware" / "hal.h", "HAL_PULSES_PER_TICK_MAX") == limit == 31
    assert _define(REPO / "firmware" / "pic" / "isr.asm", "PULSES_MAX") == limit
