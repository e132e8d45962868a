"""Checks of stopping the motors: the watchdog (streaming or not, under a flood of noise) and STOP."""

from __future__ import annotations

import random
import time

import protocol as p
from protocol.conformance.harness import (
    BOOT_SETTINGS,
    GRACE_S,
    CheckFailed,
    Device,
    expect,
    settings_of,
    stats_delta,
)
from protocol.conformance.session import Stream
from protocol.link import count_delta, tick_delta


def check_watchdog(dev: Device) -> str:
    """With the host silent after a PWM, the motors stop after watchdog_periods (±1, counted in
    the MCU's ticks from the SAMPLE that first reflects the PWM): status bit0, watchdog_trips
    +1 exactly, cleared by the next PWM."""
    dev.settle()
    period, w = 20, 5
    before = dev.stats()
    s = Stream(dev, period, w)
    d = max(1, dev.pwm_max // 4)
    for _ in range(8):
        s.step(d, d)
    arming = s.step(d, d)
    # The SAMPLE that first reflects the arming PWM: the PWM arrived in the period before it.
    got = s.wait(3 * w + 3, until=lambda x: x.applied_seq == arming.sample_seq)
    k_a = got[-1].tick
    expect(got[-1].applied_seq == arming.sample_seq, "the last PWM never took effect")
    got = s.wait(3 * w + 3, until=lambda x: bool(x.status & p.STATUS_WATCHDOG))
    if not got[-1].status & p.STATUS_WATCHDOG:
        s.close()
        raise CheckFailed(f"no watchdog stop within {3 * w + 3} periods of silence (watchdog_periods {w})")
    k_f = got[-1].tick
    periods = tick_delta(k_a, k_f)
    trip_counts = got[-1]
    later = s.wait(w + 2)  # more silence: a disarmed watchdog does not trip again
    still = all(x.status & p.STATUS_WATCHDOG for x in later)
    moved_after = count_delta(trip_counts.count_r, later[-1].count_r)
    cleared = s.observe(0, 0)
    s.close()
    trips = stats_delta(before, dev.stats())["watchdog_trips"]
    measured = (
        f"tripped {periods} periods after the PWM took effect (watchdog_periods {w}), watchdog_trips +{trips}, "
        f"status {cleared:#04x} after the next PWM, right wheel {moved_after:+d} counts in the {w + 2} periods after the trip"
    )
    expect(abs(periods - w) <= 1, measured)
    # The trip must stop the motors: the wheels coast down, as after STOP (check_stop).
    drive = abs(count_delta(got[0].count_r, trip_counts.count_r)) * (w + 2) / max(1, len(got))
    expect(abs(moved_after) * 4 < drive, f"the motors kept running after the trip: {measured}")
    expect(still, f"watchdog bit cleared without a PWM: {measured}")
    expect(trips == 1, f"trip not counted once: {measured}")
    expect(not cleared & p.STATUS_WATCHDOG, f"watchdog bit not cleared by a PWM: {measured}")
    return measured


def check_stop(dev: Device) -> str:
    """STOP stops the motors and disarms the watchdog: no trip in 2·watchdog_periods of
    silence, and the wheels slow to under a quarter of their speed."""
    dev.settle()
    period, w = 20, 4
    before = dev.stats()
    s = Stream(dev, period, w)
    d = max(1, dev.pwm_max // 3)
    for _ in range(15):
        s.step(d, d)
    a = s.current[1]
    s.step(d, d)
    b = s.current[1]
    drive = abs(count_delta(a.count_r, b.count_r)) + abs(count_delta(a.count_l, b.count_l))
    dev.link.stop()  # the answer to the current SAMPLE
    got = s.wait(2 * w + 8)
    tail = got[-2:]
    coast = abs(count_delta(tail[0].count_r, tail[1].count_r)) + abs(
        count_delta(tail[0].count_l, tail[1].count_l)
    )
    tripped = any(x.status & p.STATUS_WATCHDOG for x in got)
    s.close()
    trips = stats_delta(before, dev.stats())["watchdog_trips"]
    measured = f"counts per period {drive} driving, {coast} after {2 * w + 8} periods stopped; watchdog_trips +{trips}"
    expect(not tripped and trips == 0, f"the watchdog tripped after STOP: {measured}")
    expect(drive > 0 and coast * 4 < drive, f"the wheels did not slow down: {measured}")
    return measured


def check_not_streaming(dev: Device) -> str:
    """With streaming off: a PWM is applied (the next SAMPLE's applied_seq names it), it is never
    late, and it arms the watchdog, which trips as it does while streaming."""
    dev.settle()
    # settle() left the boot settings in force: the watchdog times out after w periods of these
    period, w = p.DEFAULT_PERIOD_MS, p.DEFAULT_WATCHDOG_PERIODS
    before = dev.stats()
    dev.link.pwm(123, 0, 0)  # zero duty: the motors stay still, the watchdog is armed all the same
    dev.listen(3 * w * period / 1000.0 + GRACE_S)
    delta = stats_delta(before, dev.stats())
    dev.link.pwm(77, 0, 0)
    s = Stream(dev, period, w)
    first = s.current[1]
    s.close()
    measured = (
        f"after a PWM and {3 * w} silent periods: watchdog_trips +{delta['watchdog_trips']}, "
        f"late_commands +{delta['late_commands']}; a later PWM's seq 77 reported as applied_seq "
        f"{first.applied_seq} by the first SAMPLE"
    )
    expect(delta["late_commands"] == 0, f"a PWM counted late while not streaming: {measured}")
    expect(delta["watchdog_trips"] == 1, f"the watchdog did not trip once while not streaming: {measured}")
    expect(first.applied_seq == 77, f"a PWM sent while not streaming was not applied: {measured}")
    return measured


FLOOD_S = 2.0  # of line time
FLOOD_SEED = 27


def zero_rich_noise(n: int, seed: int = FLOOD_SEED) -> bytes:
    """n bytes of noise, half of them 0x00: each zero ends a candidate frame, the costliest
    byte for a decoder (a frame's end is acted on), so none is dropped cheaply as oversize."""
    rng = random.Random(seed)
    return bytes(0 if rng.random() < 0.5 else rng.randrange(1, 256) for _ in range(n))


def check_flood(dev: Device) -> str:
    """Zero-rich noise at the full line rate for 2 s while the motors run: the watchdog stops
    them watchdog_periods (±1) ticks after the SAMPLE that first reflects the last PWM, SAMPLEs
    go on meanwhile, and afterwards the MCU answers as the same boot (boot_id, settings kept)
    with watchdog_trips +1."""
    dev.settle()
    boot = dev.hello()
    period, w = 20, 5
    before = dev.stats()
    s = Stream(dev, period, w)
    d = max(1, dev.pwm_max // 4)
    for _ in range(6):
        s.step(d, d)
    last_pwm = s.current[0]
    dev.link.pwm(last_pwm, d, d)
    noise = zero_rich_noise(int(FLOOD_S * dev.link.baudrate / 10))  # 8N1: 10 bits a byte
    step = dev.link.baudrate // 100  # 0.1 s of line time a write: a real port paces them
    over = time.monotonic() + FLOOD_S + 1.5  # a lockstep emulator may hold the line 1 s more
    for at in range(0, len(noise), step):
        dev.link.send_raw(noise[at : at + step])
    periods_to_go = int(FLOOD_S * 1000 / period) + 3 * w
    got = [s.current[1]]
    try:
        while tick_delta(got[0].tick, got[-1].tick) < periods_to_go:
            s.current = s.next_sample()
            got.append(s.current[1])
    except CheckFailed as exc:
        dev.listen(max(0.0, over - time.monotonic()))  # the next check must not meet the flood
        dev.link.send_raw(b"\x00")
        raise CheckFailed(f"after {len(got)} SAMPLEs of the flood: {exc}") from None
    dev.link.send_raw(b"\x00")  # ends whatever candidate the noise left open
    s.close()
    after = dev.hello()
    trips = stats_delta(before, dev.stats())
    applied = [x for x in got if x.applied_seq == last_pwm]
    tripped = [x for x in got if x.status & p.STATUS_WATCHDOG]
    expect(bool(applied), f"no SAMPLE reflected the PWM sent before the flood ({len(got)} SAMPLEs)")
    expect(bool(tripped), f"no watchdog stop in {len(got)} SAMPLEs during the flood")
    periods = tick_delta(applied[0].tick, tripped[0].tick)
    drive = abs(count_delta(applied[0].count_r, tripped[0].count_r))
    coast = abs(count_delta(got[-w - 1].count_r, got[-1].count_r))  # the last w periods
    measured = (
        f"{len(got)} SAMPLEs in the flood, tripped {periods} periods after the PWM took effect "
        f"(watchdog_periods {w}), right wheel {drive} counts in the {periods} periods before, "
        f"{coast} in the last {w}, watchdog_trips "
        f"+{trips['watchdog_trips']}, overruns +{trips['overruns']}, boot_id {boot.boot_id} -> {after.boot_id}"
    )
    expect(after.boot_id == boot.boot_id, f"the MCU was reset by the flood: {measured}")
    expect(abs(periods - w) <= 1, f"the watchdog missed its time: {measured}")
    expect(coast * 4 < drive, f"the motors kept running after the trip: {measured}")
    expect(trips["watchdog_trips"] == 1, f"trip not counted once: {measured}")
    expect(settings_of(after) == BOOT_SETTINGS, f"settings not restored after the flood: {measured}")
    return measured
