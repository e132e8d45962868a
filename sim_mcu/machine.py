"""The emulated robot: the MCU's H-bridges and encoders wired to a plant.

Virtual time belongs to the MCU (its instruction-cycle counter); the plant is stepped over
exactly the interval the MCU just ran, with the motor voltages that were in force, and its
shaft angles go back to the encoder models, quantized to quarter pulses.

The scenario clock (the plant's time: disturbance, payload events) starts at the first SAMPLE
the MCU sends, or at the first moment a motor is driven if that comes first. Until then the
robot stands still and nothing is integrated, so how long a host takes to connect and
configure leaves no trace in the run.
"""

from __future__ import annotations

import math

from model.robot import RobotParams

from .mcu import EV_DRIVE, LEFT, RIGHT, TCY_HZ, Mcu
from .plant import Plant


class Machine:
    def __init__(self, mcu: Mcu, plant: Plant, robot: RobotParams) -> None:
        self.mcu = mcu
        self.plant = plant
        self._quarters_per_rad = 4 * robot.encoder_cpr / (2.0 * math.pi)
        self._started = False
        self._voltages: tuple[float, float] | None = None  # motor voltages, until the drive changes
        self._quarters: tuple[int, int] | None = None  # encoder positions last given to the MCU
        mcu.set_supply(robot.supply_V)
        self._sync_encoders()

    @property
    def t_s(self) -> float:
        """Virtual time since the MCU's last reset."""
        return self.mcu.cycles / TCY_HZ

    @property
    def started(self) -> bool:
        return self._started

    def start_scenario(self) -> None:
        """Start the scenario clock now (idempotent)."""
        self._started = True

    def power_cycle(self) -> None:
        """Reset the MCU (virtual time restarts at 0); the plant and its encoders go on."""
        self.mcu.reset()
        self._voltages = None
        self._quarters = None
        self._sync_encoders()

    def advance(self, max_cycles: int) -> int:
        """Run the MCU up to max_cycles (less if an event stops it) and the plant alongside;
        returns the MCU's event bits."""
        if self._voltages is None:  # the drive changes only at an EV_DRIVE event
            self._voltages = (self.mcu.motor_voltage(RIGHT), self.mcu.motor_voltage(LEFT))
        u_r, u_l = self._voltages
        cycles = self.mcu.run(max_cycles)
        if not self._started and (u_r != 0.0 or u_l != 0.0):
            self._started = True
        if self._started:
            self.plant.step(cycles / TCY_HZ, u_r, u_l)
            self._sync_encoders()
        events = self.mcu.take_events()
        if events & EV_DRIVE:
            self._voltages = None
        return events

    def _sync_encoders(self) -> None:
        right, left = self.plant.motor_angles_rad()
        quarters = (math.floor(right * self._quarters_per_rad), math.floor(left * self._quarters_per_rad))
        if quarters != self._quarters:
            self._quarters = quarters
            self.mcu.set_encoder(RIGHT, quarters[0])
            self.mcu.set_encoder(LEFT, quarters[1])
