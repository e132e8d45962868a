"""The emulated robot: the MCU's H-bridges and encoders wired to a plant.

Virtual time belongs to the MCU (its instruction-cycle counter); the plant is stepped over
exactly the interval the MCU just ran, with the motor voltages that were in force, and its
shaft angles go back to the encoder models, quantized to quarter pulses, before the MCU runs
again (with the next chunk, in the same call into the image).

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
        # the encoder positions of the plant's shaft angles, given to the MCU with its next chunk
        self._quarters = self._encoder_quarters()
        self._cycles = mcu.cycles  # the MCU's virtual time, counted here to save a call a chunk
        mcu.set_supply(robot.supply_V)
        self._give_encoders()

    @property
    def t_s(self) -> float:
        """Virtual time since the MCU's last reset."""
        return self._cycles / TCY_HZ

    @property
    def started(self) -> bool:
        return self._started

    def start_scenario(self) -> None:
        """Start the scenario clock now (idempotent)."""
        self._started = True

    def power_cycle(self) -> None:
        """Reset the MCU (virtual time restarts at 0); the plant and its encoders go on."""
        self._give_encoders()  # the shafts moved in the last chunk, before the reset
        self.mcu.reset()
        self._voltages = None
        self._cycles = self.mcu.cycles

    def advance(self, max_cycles: int) -> int:
        """Run the MCU up to max_cycles (less if an event stops it) and the plant alongside;
        returns the MCU's event bits."""
        if self._voltages is None:  # the drive changes only at an EV_DRIVE event
            self._voltages = (self.mcu.motor_voltage(RIGHT), self.mcu.motor_voltage(LEFT))
        u_r, u_l = self._voltages
        q_r, q_l = self._quarters
        cycles, events = self.mcu.step(max_cycles, q_r, q_l)
        self._cycles += cycles
        if not self._started and (u_r != 0.0 or u_l != 0.0):
            self._started = True
        if self._started:
            self.plant.step(cycles / TCY_HZ, u_r, u_l)
            self._quarters = self._encoder_quarters()
        if events & EV_DRIVE:
            self._voltages = None
        return events

    def _encoder_quarters(self) -> tuple[int, int]:
        right, left = self.plant.motor_angles_rad()
        return math.floor(right * self._quarters_per_rad), math.floor(left * self._quarters_per_rad)

    def _give_encoders(self) -> None:
        self.mcu.set_encoder(RIGHT, self._quarters[0])
        self.mcu.set_encoder(LEFT, self._quarters[1])
