"""Fault injection (sim_mcu/faults.py) and what it must not break: the decoders count what
is lost, nothing crashes, and the firmware's watchdog stops the motors when the host dies."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from simhost import REPO, Host, Sim

import protocol as p
from protocol.link import LinkError, count_delta
from sim_mcu.faults import DelayLine, FaultModel, FaultRates

STREAM = bytes(range(256)) * 400  # 102,400 bytes


def test_faults_are_a_function_of_the_seed_and_the_bytes_only():
    rates = FaultRates(drop=0.01, corrupt=0.01, duplicate=0.01)
    whole = FaultModel(rates, 7, "to-mcu").apply(STREAM)
    chunked = FaultModel(rates, 7, "to-mcu")
    pieces = b"".join(chunked.apply(STREAM[i : i + 13]) for i in range(0, len(STREAM), 13))
    assert pieces == whole
    assert FaultModel(rates, 8, "to-mcu").apply(STREAM) != whole
    assert FaultModel(rates, 7, "to-host").apply(STREAM) != whole


def test_fault_rates_are_as_configured():
    model = FaultModel(FaultRates(drop=0.01, corrupt=0.02, duplicate=0.03), 1, "to-host")
    out = model.apply(STREAM)
    n = len(STREAM)
    # Fixed seed: these counts are exact for this input, the bounds only say what they mean.
    assert 0.008 * n < model.dropped < 0.012 * n
    assert 0.017 * n < model.corrupted < 0.023 * n
    assert 0.026 * n < model.duplicated < 0.034 * n
    assert len(out) == n - model.dropped + model.duplicated


def test_no_fault_rates_pass_bytes_unchanged():
    assert FaultModel(FaultRates(), 1, "to-mcu").apply(STREAM) == STREAM


def test_a_corrupted_byte_always_differs():
    model = FaultModel(FaultRates(corrupt=1.0), 3, "to-mcu")
    assert all(a != b for a, b in zip(model.apply(STREAM), STREAM, strict=True))


def test_delay_line_releases_in_order_after_the_delay():
    line = DelayLine(10.0, 50.0, 1, "to-host")
    for i in range(20):
        line.push(bytes([i]), now=i * 0.001)
    assert line.pop_due(0.0099) == b""
    out = line.pop_due(1.0)
    assert out == bytes(range(20))


def test_bad_rates_are_refused_with_one_line(tmp_path):
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim_mcu.faults",
            "--upstream",
            "loop://",
            "--link",
            str(tmp_path / "x"),
            "--drop",
            "2",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert res.returncode == 2 and "drop rate must be 0..1" in res.stderr and "Traceback" not in res.stderr


class Proxy:
    def __init__(self, upstream, link, *args: str) -> None:
        cmd = [
            sys.executable,
            "-m",
            "sim_mcu.faults",
            "--upstream",
            str(upstream),
            "--link",
            str(link),
            *args,
        ]
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ready = self.proc.stdout.readline()
        assert self.ready.startswith("READY"), self.proc.stderr.read()
        self.link = link

    def close(self) -> tuple[int, str]:
        self.proc.send_signal(signal.SIGINT)
        out, _ = self.proc.communicate(timeout=20)
        return self.proc.returncode, out


def test_under_one_percent_faults_the_decoders_count_losses_and_nothing_crashes(tmp_path):
    sim = Sim(tmp_path)
    proxy = Proxy(sim.link, tmp_path / "faulty", "--drop", "0.01", "--corrupt", "0.01", "--duplicate", "0.01",
                  "--delay-ms", "1", "--jitter-ms", "2", "--seed", "11")  # fmt: skip
    host = Host(proxy.link)
    for _ in range(20):  # a CONFIG or its INFO may be hit: try again
        try:
            host.request(p.Config(16, 6, p.FLAG_STREAM), p.Info, timeout_s=0.3)
            break
        except LinkError:
            pass
    ticks = []
    while len(ticks) < 200:
        try:
            seq, sample = host.receive(p.Sample, 1.0)
        except LinkError:
            break
        ticks.append(sample.tick)
        host.pwm(seq, 200, 200)
    host.stop()
    mcu_stats = None
    for _ in range(20):
        try:
            host.send(p.Config(16, 6, 0))
            mcu_stats = host.request(p.GetStats(), p.Stats, timeout_s=0.3)
            break
        except LinkError:
            pass
    host.close()
    proxy_code, proxy_out = proxy.close()
    sim_code, sim_out = sim.close()
    assert proxy_code == 0 and "faults: to-mcu:" in proxy_out
    assert sim_code == 0 and "sim_mcu: virtual" in sim_out
    assert len(ticks) >= 100 and mcu_stats is not None
    missed = sum((b - a - 1) % 65536 for a, b in zip(ticks, ticks[1:], strict=False))
    host_counted = host.decoder.stats
    assert host_counted.errors > 0 and host_counted.lost_frames >= missed > 0
    assert mcu_stats.crc_errors + mcu_stats.framing_errors + mcu_stats.bad_length + mcu_stats.unknown_type > 0


def watch_after_silence(host: Host, periods: int) -> list[p.Sample]:
    return [host.receive(p.Sample, 3.0)[1] for _ in range(periods)]


def test_the_watchdog_stops_the_motors_when_the_host_stops_answering(tmp_path):
    w = 6
    sim = Sim(tmp_path, "--clock", "lockstep")
    host = Host(sim.link)
    host.request(p.Config(16, w, p.FLAG_STREAM), p.Info)
    for _ in range(30):
        seq, sample = host.receive(p.Sample, 3.0)
        host.pwm(seq, 400, 400)
    driving = count_delta(sample.count_r, host.receive(p.Sample, 3.0)[1].count_r)
    last_answered = sample.tick
    after = watch_after_silence(host, 40)  # a lockstep emulator follows the wall clock after 1 s
    host.stop()
    stats = host.request(p.GetStats(), p.Stats)
    host.close()
    sim.close()
    tripped = [s for s in after if s.status & p.STATUS_WATCHDOG]
    # The PWM answering tick k arrives before tick k + 1; the trip comes w periods later.
    assert tripped and tripped[0].tick - last_answered == w + 1
    assert all(s.status & p.STATUS_WATCHDOG for s in after[after.index(tripped[0]) :])
    coasting = count_delta(after[-2].count_r, after[-1].count_r)
    assert driving > 100 and abs(coasting) * 20 < driving
    assert stats.watchdog_trips == 1


HOST_THAT_DIES = """
import sys
import protocol as p
from protocol.link import RobotLink
link = RobotLink(sys.argv[1])
link.configure(16, 6, stream=True)
while True:
    seq, s = link.receive(p.Sample, 3.0)
    link.pwm(seq, 400, -400)
    print(s.tick, s.count_r, flush=True)
"""


@pytest.mark.parametrize("faulty", [False, True], ids=["direct", "through-1%-faults"])
def test_the_watchdog_stops_the_motors_when_the_host_process_is_killed(tmp_path, faulty):
    sim = Sim(tmp_path)
    proxy = None
    link = sim.link
    if faulty:
        proxy = Proxy(sim.link, tmp_path / "faulty", "--drop", "0.01", "--corrupt", "0.01", "--seed", "5")
        link = proxy.link
    dying = subprocess.Popen([sys.executable, "-c", HOST_THAT_DIES, str(link)], cwd=REPO, stdout=subprocess.PIPE,
                             text=True)  # fmt: skip
    lines = [dying.stdout.readline() for _ in range(40)]
    dying.kill()
    dying.wait()
    assert all(lines), "the host did not drive"
    time.sleep(0.5)
    host = Host(link)
    samples = []
    while len(samples) < 15:
        try:
            samples.append(host.receive(p.Sample, 2.0)[1])
        except LinkError:
            break
    host.stop()
    host.close()
    if proxy:
        assert proxy.close()[0] == 0
    assert sim.close()[0] == 0
    assert len(samples) >= 5
    assert all(s.status & p.STATUS_WATCHDOG for s in samples)
    assert abs(count_delta(samples[0].count_r, samples[-1].count_r)) < 10
