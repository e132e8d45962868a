"""The conformance suite (protocol/conformance/) against the emulator: the real firmware
passes every check in both clocks, and each deliberately broken firmware variant
(firmware/tests/variants.py, built by `make variants`) fails the check meant to catch it."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from simhost import REPO, Host, Sim

import protocol as p
from protocol.conformance import NAMES
from protocol.conformance.harness import BOOT_SETTINGS, Device
from protocol.conformance.session import Stream
from protocol.conformance.watchdog import zero_rich_noise
from protocol.link import DEFAULT_BAUD, LinkTimeout, count_delta

_spec = importlib.util.spec_from_file_location("variants", REPO / "firmware" / "tests" / "variants.py")
variants = sys.modules["variants"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(variants)
VARIANT_DIR = REPO / "build" / "variants"


# The variants run all at once on a lockstep clock, where an unanswered stream follows the wall
# clock: on a busy machine the period it measures is the machine's, not the variant's, and no
# variant targets timing. The real firmware runs it alone.
VARIANT_CHECKS = [name for name in NAMES if name != "sample_period"]
# The flood (2 s of line time) runs only against the variants it targets.
SLOW_CHECKS = {"flood"}


def variant_checks(v: variants.Variant) -> list[str]:
    return [n for n in VARIANT_CHECKS if n not in SLOW_CHECKS or n in v.caught_by or n in v.also]


def run_suite(
    tmp: Path, clock: str, slot: Path | None = None, only: list[str] | None = None
) -> tuple[int, dict[str, str], str]:
    """Run the suite against a fresh emulator; returns (exit code, {check: PASS|FAIL|SKIP}, output)."""
    tmp.mkdir(parents=True, exist_ok=True)
    sim = Sim(tmp, "--clock", clock, *(["--slot", str(slot)] if slot else []))
    try:
        res = subprocess.run(
            [
                sys.executable,
                "-m",
                "protocol.conformance",
                "--port",
                str(sim.link),
                "--reset-pid",
                str(sim.proc.pid),
                *(["--only", ",".join(only)] if only else []),
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=180,
        )
    finally:
        sim.close()
    results = {}
    for line in res.stdout.splitlines():
        word, _, rest = line.partition(" ")
        if word in ("PASS", "FAIL", "SKIP"):
            results[rest.split()[0]] = word
    return res.returncode, results, res.stdout + res.stderr


@pytest.fixture(scope="module")
def variant_runs(tmp_path_factory):
    """Every variant under the suite, in parallel (lockstep clock), once per test session."""
    slots = {v.name: VARIANT_DIR / v.name / "slot" for v in variants.VARIANTS}
    if not all((s / "firmware.json").is_file() for s in slots.values()):
        subprocess.run(["make", "-s", "variants"], cwd=REPO, check=True, capture_output=True)
    tmp = tmp_path_factory.mktemp("variants")
    with ThreadPoolExecutor(len(slots)) as pool:
        futures = {
            v.name: pool.submit(run_suite, tmp / v.name, "lockstep", slots[v.name], variant_checks(v))
            for v in variants.VARIANTS
        }
        return {name: f.result() for name, f in futures.items()}


@pytest.mark.parametrize("clock", ["realtime", "lockstep"])
def test_the_real_firmware_passes_every_check(tmp_path, clock):
    code, results, out = run_suite(tmp_path, clock)
    assert code == 0, out
    assert results == dict.fromkeys(NAMES, "PASS"), out
    assert out.rstrip().endswith(f"conformance: {len(NAMES)} passed, 0 failed, 0 skipped")


@pytest.mark.parametrize("variant", variants.VARIANTS, ids=lambda v: v.name)
def test_a_broken_firmware_fails_the_check_that_targets_it(variant_runs, variant):
    code, results, out = variant_runs[variant.name]
    failed = {name for name, status in results.items() if status == "FAIL"}
    assert code == 1, out
    assert set(variant.caught_by) <= failed, out
    assert failed <= set(variant.caught_by) | set(variant.also), out
    assert results["hello"] == "PASS" and len(results) == len(variant_checks(variant)), out


def test_every_variant_patch_still_applies(tmp_path):
    for v in variants.VARIANTS:
        variants.generate(v, tmp_path / v.name)
        assert v.caught_by and set(v.caught_by + v.also) <= set(NAMES)


def test_without_a_reset_hook_the_boot_id_check_is_skipped_and_the_suite_passes(tmp_path):
    sim = Sim(tmp_path, "--clock", "lockstep")
    res = subprocess.run(
        [sys.executable, "-m", "protocol.conformance", "--port", str(sim.link), "--only", "boot_id_on_reset"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    sim.close()
    assert res.returncode == 0, res.stdout
    assert "SKIP boot_id_on_reset" in res.stdout and res.stdout.rstrip().endswith(
        "1 passed, 0 failed, 1 skipped"
    )


def test_a_firmware_that_hangs_is_reset_by_the_wdt_and_the_host_configures_it_again(tmp_path):
    """The `hang` variant hangs once 500 bytes were lost: 0.3 s of noise hangs it while its
    motors run. The WDT resets it, the host sees a new boot_id and a SAMPLE that names the WDT
    as the reset's cause, configures it again, and drives it on."""
    slot = VARIANT_DIR / "hang" / "slot"
    if not (slot / "firmware.json").is_file():
        subprocess.run(["make", "-s", "variants"], cwd=REPO, check=True, capture_output=True)
    sim = Sim(tmp_path, "--clock", "realtime", "--slot", str(slot))
    try:
        host = Host(sim.link)
        before = host.hello()
        host.configure(20, 50)
        seq, _ = host.wait_for(p.Sample)
        host.pwm(seq, 400, 400)
        host.send_raw(zero_rich_noise(3456))  # 0.3 s at 115200 baud
        time.sleep(0.5)
        host.send_raw(b"\x00")
        host.drain(0.1)
        # A reset that cut a SAMPLE short leaves its bytes in the host's decoder, where they
        # spoil the next frame: the first INFO may be lost, as on a real line. Ask again.
        after = None
        for _ in range(3):
            try:
                after = host.hello(0.5)
                break
            except LinkTimeout:
                pass
        assert after is not None, "no INFO after the WDT reset"
        assert after.boot_id != before.boot_id
        assert (after.period_ms, after.watchdog_periods, after.flags) == BOOT_SETTINGS
        host.configure(20, 50)
        seq, first = host.wait_for(p.Sample)
        assert p.reset_cause(first.status) == "watchdog timer"
        host.pwm(seq, 400, 400)
        samples = [m for _, m in host.drain(0.3) if isinstance(m, p.Sample)]
        assert samples and samples[-1].applied_seq == seq
        assert count_delta(first.count_r, samples[-1].count_r) > 50  # driven again
        host.stop()
    finally:
        sim.close()


def test_a_pwm_after_a_backlog_of_samples_is_observed_within_periods(tmp_path):
    """A checker held up (a loaded machine) while an unanswered lockstep stream followed the wall
    clock finds SAMPLEs queued. A PWM to the oldest is never reflected before they are all read,
    so observe answers the newest: the PWM is seen within periods, however long the hold-up."""
    sim = Sim(tmp_path, "--clock", "lockstep")
    try:
        with Device.open(str(sim.link), DEFAULT_BAUD) as dev:
            dev.settle()
            s = Stream(dev, 20, 50)
            s.step()
            s.wait(3)  # unanswered: after 1 s the emulator follows the wall clock
            time.sleep(0.3)  # held up: 15 more SAMPLEs queue
            status = s.observe(0, 0)
            s.close()
    finally:
        sim.close()
    assert not status & p.STATUS_LATE
