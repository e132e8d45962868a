"""make bench: speed and timing figures of the emulated robot (nothing here is asserted).

1. the analytic plant alone: wall time per simulated second at 1 ms steps;
2. the emulated MCU and plant without a host: virtual seconds per wall second;
3. lockstep over the pty with a host answering every SAMPLE: real-time factor;
4. realtime over the pty: the spacing of SAMPLEs as the host sees it, and late PWMs.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from simhost import Host, Sim  # noqa: E402

import protocol as p  # noqa: E402
from host.params import load_robot, load_scenario  # noqa: E402
from sim_mcu.flash import flashed_image  # noqa: E402
from sim_mcu.machine import Machine  # noqa: E402
from sim_mcu.mcu import Mcu  # noqa: E402
from sim_mcu.plant import PLANT_KINDS, make_plant  # noqa: E402


def plant_cost(kind: str, seconds: float = 5.0) -> float:
    plant = make_plant(kind, load_robot(), load_scenario("circle"))
    start = time.perf_counter()
    for _ in range(int(seconds * 1000)):
        plant.step(0.001, 8.0, 7.0)
    return (time.perf_counter() - start) / seconds


def machine_speed(seconds: float = 5.0) -> float:
    robot = load_robot()
    mcu = Mcu(flashed_image())
    mcu.reset()
    machine = Machine(mcu, make_plant("analytic", robot, load_scenario("circle")), robot)
    machine.start_scenario()
    start = time.perf_counter()
    while machine.t_s < seconds:
        machine.advance(5000)
    return seconds / (time.perf_counter() - start)


def over_pty(clock: str, samples: int) -> tuple[float, list[float], int]:
    with tempfile.TemporaryDirectory() as tmp:
        sim = Sim(Path(tmp), "--clock", clock)
        host = Host(sim.link)
        host.request(p.Config(16, 6, p.FLAG_STREAM), p.Info)
        arrivals = []
        start = time.perf_counter()
        for _ in range(samples):
            seq, _ = host.wait_for(p.Sample)
            arrivals.append(time.perf_counter())
            host.send(p.Pwm(seq, 300, 280))
        wall = time.perf_counter() - start
        late = host.request(p.GetStats(), p.Stats).late_commands
        host.close()
        sim.close()
    gaps_ms = [(b - a) * 1000 for a, b in zip(arrivals, arrivals[1:], strict=False)]
    return samples * 0.016 / wall, gaps_ms, late


def main() -> None:
    for kind in PLANT_KINDS:
        print(f"plant {kind:9s}: {plant_cost(kind) * 1000:7.1f} ms wall per simulated second (1 ms steps)")
    print(f"MCU + analytic plant, no host: {machine_speed():6.1f} x real time")
    rtf, _, late = over_pty("lockstep", 2000)
    print(f"lockstep over the pty, 2000 samples: {rtf:5.1f} x real time, late PWMs {late}")
    rtf, gaps, late = over_pty("realtime", 500)
    print(
        f"realtime over the pty, 500 samples: {rtf:4.2f} x real time; SAMPLE spacing at the host "
        f"mean {statistics.mean(gaps):.2f} ms, sd {statistics.pstdev(gaps):.2f} ms, "
        f"max {max(gaps):.2f} ms; late PWMs {late}"
    )


if __name__ == "__main__":
    main()
