"""Checks of what the device says about itself and its settings: HELLO, CONFIG and a reset."""

from __future__ import annotations

import time
from dataclasses import asdict

import protocol as p
from protocol.conformance.harness import (
    BOOT_SETTINGS,
    GRACE_S,
    CheckFailed,
    Device,
    Skipped,
    expect,
    settings_of,
)

OTHER_SETTINGS = (20, 4, 0)  # valid, not the boot ones: a silent return to those shows


def slashed(settings: tuple[int, ...]) -> str:
    """Settings as the report prints them: 16/6/0."""
    return "/".join(map(str, settings))


def check_hello(dev: Device) -> str:
    """HELLO gets INFO with sane fields; a second HELLO gets the same INFO."""
    dev.listen(GRACE_S)
    a = dev.hello()
    b = dev.hello()
    dev.info = a
    expect(a.proto_version == p.PROTO_VERSION, f"proto_version {a.proto_version}, expected 1")
    expect(0 < a.pwm_max <= 0x7FFF, f"pwm_max {a.pwm_max} is not a positive i16 duty")
    expect(a.encoder_cpr > 0, f"encoder_cpr {a.encoder_cpr}")
    lo, hi = p.PERIOD_MS_MIN, p.PERIOD_MS_MAX
    expect(lo <= a.period_ms <= hi, f"period_ms {a.period_ms} outside {lo}..{hi}")
    expect(a.watchdog_periods >= 1, "watchdog_periods 0")
    expect(not a.flags & 0xFE, f"reserved flags set: {a.flags:#04x}")
    expect(a == b, f"a second HELLO changed something: {a} then {b}")
    return (
        f"proto {a.proto_version}, fw_version {a.fw_version:#06x}, boot_id {a.boot_id}, "
        f"pwm_max {a.pwm_max}, encoder_cpr {a.encoder_cpr}, settings {slashed(settings_of(a))}"
    )


def check_config_echo(dev: Device) -> str:
    """Valid CONFIGs, the shortest and longest period among them, are applied and echoed in INFO,
    and a HELLO after one reports it too; the other INFO fields stay."""
    dev.settle()
    echoed = []
    for cfg in ((20, 4, 0), (p.PERIOD_MS_MIN, 1, 0), (p.PERIOD_MS_MAX, 255, 0), (50, 6, 1)):
        info, _ = dev.request(p.Config(*cfg), (p.Info, p.Nack))
        expect(isinstance(info, p.Info), f"CONFIG {cfg} refused: {info}")
        got = settings_of(info)
        expect(got == cfg, f"CONFIG {cfg} echoed as {got}")
        if not cfg[2]:  # not streaming: HELLO reports the settings and keeps them
            kept = settings_of(dev.hello())
            expect(kept == cfg, f"a HELLO after CONFIG {cfg} reports {kept}")
        fixed = (info.proto_version, info.fw_version, info.boot_id, info.pwm_max, info.encoder_cpr)
        ref = dev.info
        expect(
            fixed == (ref.proto_version, ref.fw_version, ref.boot_id, ref.pwm_max, ref.encoder_cpr),
            f"CONFIG {cfg} changed fixed INFO fields: {info}",
        )
        echoed.append(slashed(got))
    dev.settle()
    return "echoed " + ", ".join(echoed)


def check_config_bad_values(dev: Device) -> str:
    """Out-of-range CONFIGs, a period just below the shortest among them, get NACK(0x02, 2) and
    change nothing (nor start streaming)."""
    dev.settle()
    dev.request(p.Config(*OTHER_SETTINGS), (p.Info,))
    bad = [
        (0, 4, 0),
        (1, 4, 0),
        (p.PERIOD_MS_MIN - 1, 4, 0),
        (p.PERIOD_MS_MAX + 1, 4, 0),
        (255, 4, 0),
        (20, 0, 0),
        (20, 4, 0x02),
        (20, 4, 0x80),
        (0, 0, 0x03),
        (20, 4, 0x81),
    ]
    for cfg in bad:
        got, _ = dev.request(p.Config(*cfg), (p.Nack, p.Info))
        expect(isinstance(got, p.Nack), f"CONFIG {cfg} was accepted: {got}")
        expect(
            (got.rejected_type, got.reason) == (0x02, p.NACK_BAD_VALUE),
            f"CONFIG {cfg}: NACK {got.rejected_type:#04x}/{got.reason}",
        )
    now = settings_of(dev.hello())
    samples = [m for _, m in dev.link.drain(0.2) if isinstance(m, p.Sample)]
    dev.settle()
    expect(now == OTHER_SETTINGS, f"settings changed to {now} by refused CONFIGs")
    expect(not samples, f"a refused CONFIG started streaming ({len(samples)} SAMPLEs)")
    return f"{len(bad)}/{len(bad)} NACK 0x02/{p.NACK_BAD_VALUE}, settings unchanged {slashed(OTHER_SETTINGS)}"


def check_boot_id_on_reset(dev: Device) -> str:
    """After a reset: a new boot_id, default settings, counters at 0."""
    if dev.reset is None:
        raise Skipped("no reset hook (give --reset-cmd CMD or --reset-pid PID)")
    dev.settle()
    dev.request(p.Config(*OTHER_SETTINGS), (p.Info,))
    before = dev.hello()
    dev.reset()
    end, info = time.monotonic() + 10.0, None
    time.sleep(0.2)
    while info is None:
        try:
            info = dev.hello()
        except CheckFailed:
            if time.monotonic() > end:
                raise CheckFailed("no INFO within 10 s of the reset") from None
    stats = dev.stats()
    errors = {k: v for k, v in asdict(stats).items() if k != "rx_frames"}
    dev.info = info
    dev.settle()
    measured = (
        f"boot_id {before.boot_id} -> {info.boot_id}, settings {slashed(settings_of(info))}, "
        f"rx_frames {stats.rx_frames}, other counters {sum(errors.values())}"
    )
    expect(info.boot_id != before.boot_id, f"boot_id unchanged: {measured}")
    expect(settings_of(info) == BOOT_SETTINGS, f"settings not reset: {measured}")
    expect(not any(errors.values()) and stats.rx_frames <= 4, f"counters not reset: {measured}")
    return measured
