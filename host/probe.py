"""python -m host.probe --port PORT: talk to the robot's MCU and drive it open loop.

Says HELLO, prints the MCU's INFO, streams for --seconds answering every SAMPLE with the
fixed duties given, then STOPs and prints what was measured: samples, lost and late frames,
the mean wheel speeds from the encoder counts, and the MCU's STATS. Works on any port
pyserial opens: the emulator's pty, /dev/ttyUSB0, loop:// ...
"""

from __future__ import annotations

import argparse
import sys

import protocol as p
from host.control.odometry import wheel_increment_rad
from model.config_file import ConfigError
from model.robot import load_robot
from protocol.link import DEFAULT_BAUD, LinkError, RobotLink, count_delta, tick_delta


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.probe", description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", required=True, help="serial port or pyserial URL, e.g. /tmp/robot")
    ap.add_argument("--baud", type=int, default=DEFAULT_BAUD)
    ap.add_argument("--duty", type=int, nargs=2, default=(300, 300), metavar=("RIGHT", "LEFT"))
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--period-ms", type=int, default=16)
    args = ap.parse_args(argv)
    for duty in args.duty:
        if not -32768 <= duty <= 32767:
            ap.error(f"--duty must be -32768..32767 (the MCU clamps to its pwm_max), got {duty}")
    if not 1 <= args.period_ms <= 100:
        ap.error(f"--period-ms must be 1..100, got {args.period_ms}")
    if not args.seconds > 0:
        ap.error(f"--seconds must be positive, got {args.seconds}")
    try:
        robot = load_robot()
        with RobotLink(args.port, args.baud) as link:
            info = link.hello()
            print(f"INFO  {info}")
            try:
                measured = drive(link, args)
            finally:
                link.stop()  # whatever happened, the motors stop
            link.configure(args.period_ms, 6, stream=False)
            stats = link.stats()
    except (LinkError, ConfigError) as exc:
        print(f"probe: error: {exc}", file=sys.stderr)
        return 2
    first, last, n, travel = measured
    span_s = tick_delta(first.tick, last.tick) * args.period_ms / 1000.0
    for side, counts, duty in (("right", travel[0], args.duty[0]), ("left", travel[1], args.duty[1])):
        turned = wheel_increment_rad(counts, info.encoder_cpr, robot.gear_ratio)
        speed = turned / span_s if span_s > 0 else 0.0
        print(
            f"wheel {side:5s}: {speed:+.3f} rad/s = {speed * robot.wheel_radius_m:+.4f} m/s at duty {duty:+d}"
        )
    print(
        f"samples {n} over {span_s:.3f} s, lost frames {link.decoder.stats.lost_frames}, "
        f"receive errors {link.decoder.stats.errors}"
    )
    print(f"STATS {stats}")
    return 0


def drive(link: RobotLink, args: argparse.Namespace) -> tuple[p.Sample, p.Sample, int, list[int]]:
    """Stream for args.seconds answering each SAMPLE with args.duty; returns the first and last
    SAMPLE, their number and the counts travelled per wheel."""
    link.configure(args.period_ms, 6, stream=True)
    seq, first = link.next_sample()
    last, n = first, 1
    travel = [0, 0]  # counts, summed per sample: a 16-bit count wraps within seconds
    while n * args.period_ms / 1000.0 < args.seconds:
        link.pwm(seq, *args.duty)
        seq, sample = link.next_sample()
        travel[0] += count_delta(last.count_r, sample.count_r)
        travel[1] += count_delta(last.count_l, sample.count_l)
        last, n = sample, n + 1
    return first, last, n, travel


if __name__ == "__main__":
    sys.exit(main())
