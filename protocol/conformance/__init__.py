"""The protocol v1 conformance suite: checks whatever is on a serial port against SPEC.md.

It talks to the device (a real board, the emulator's pty in either clock, a fault-injecting
proxy) through ``protocol.link.RobotLink`` and knows nothing else about it. Several checks drive
the motors (up to full duty for one period): put a real robot on blocks. The device is left
with streaming off, motors stopped and the default settings. CONFORMANCE.md lists the checks.
"""

from __future__ import annotations

from collections.abc import Callable

from protocol.conformance import errors, handshake, streaming, watchdog
from protocol.conformance.harness import Device

# In the order they run: the cheap handshake first (nothing else runs if HELLO fails), the
# flood next to last (a firmware that hangs under it takes every later check with it), the
# reset last, since it throws away what the device counted.
CHECKS: list[Callable[[Device], str]] = [
    handshake.check_hello,
    handshake.check_config_echo,
    handshake.check_config_bad_values,
    errors.check_err_bad_crc,
    errors.check_err_bad_cobs,
    errors.check_err_oversize,
    errors.check_err_too_short,
    errors.check_err_wrong_length,
    errors.check_err_unknown_type,
    errors.check_resync,
    streaming.check_tick_and_seq,
    streaming.check_sample_period,
    streaming.check_pwm_direction,
    streaming.check_clamp,
    streaming.check_late,
    watchdog.check_watchdog,
    watchdog.check_stop,
    errors.check_rx_error_status,
    watchdog.check_not_streaming,
    watchdog.check_flood,
    handshake.check_boot_id_on_reset,
]
NAMES = [c.__name__.removeprefix("check_") for c in CHECKS]
