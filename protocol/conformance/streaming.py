"""Checks while streaming: tick and seq numbering, the SAMPLE period, and how PWMs are applied."""

from __future__ import annotations

import statistics
import time

import protocol as p
from protocol.conformance.harness import CheckFailed, Device, expect, stats_delta
from protocol.conformance.session import Stream
from protocol.link import count_delta, tick_delta


def check_tick_and_seq(dev: Device) -> str:
    """While streaming, tick +1 per SAMPLE, seq +1 per frame of any type (a STATS in between),
    and a new streaming session goes on from the last tick."""
    dev.settle()
    s = Stream(dev)
    for i in range(25):
        s.step()
        if i == 10:
            dev.link.send(p.GetStats())  # its STATS takes a seq between two SAMPLEs
    s.step()
    s.close()
    ticks = s.ticks()
    seqs = [seq for seq, _ in s.frames]
    expect(any(isinstance(m, p.Stats) for _, m in s.frames), "no STATS while streaming")
    tick_steps = {tick_delta(a, b) for a, b in zip(ticks, ticks[1:], strict=False)}
    expect(tick_steps == {1}, f"tick steps {sorted(tick_steps)} (ticks {ticks[:4]}...), expected 1")
    seq_steps = {(b - a) % 256 for a, b in zip(seqs, seqs[1:], strict=False)}
    expect(seq_steps == {1}, f"seq steps {sorted(seq_steps)}, expected 1 across every frame")
    last = ticks[-1]
    s2 = Stream(dev)
    s2.step()
    s2.close()
    first = s2.ticks()[0]
    expect(first == (last + 1) % 65536, f"streaming again started at tick {first}, expected {last + 1}")
    return (
        f"{len(ticks)} SAMPLEs, ticks {ticks[0]}..{ticks[-1]} consecutive, seq +1 over "
        f"{len(seqs)} frames (a STATS included), next session from tick {first}"
    )


def check_sample_period(dev: Device) -> str:
    """SAMPLEs come every period_ms: the median slope of host arrival time against tick is
    within 2 % of period_ms. Jitter (host scheduling included) is reported, not judged."""
    dev.settle()
    s = Stream(dev)  # never answered: no PWM, so the watchdog stays disarmed
    period = s.period_ms
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0 or len(s.samples) < 40:
        s.current = s.next_sample()
        if time.monotonic() - t0 > 6.0:
            break
    s.close()
    tick0 = s.samples[0][1].tick
    pts = [(tick_delta(tick0, x.tick), t) for _, x, t in s.samples]
    n = len(pts)
    expect(n >= 20, f"only {n} SAMPLEs in {time.monotonic() - t0:.1f} s")
    # Median of the slopes over pairs h SAMPLEs apart: the arrival delays of the two ends
    # cancel in the median, and a stalled first SAMPLE, a burst after a scheduling hiccup or a
    # clock slip spoils only the pairs that span it.
    h = max(5, n // 8)
    slopes = [(pts[i + h][1] - pts[i][1]) / max(1, pts[i + h][0] - pts[i][0]) for i in range(n - h)]
    est_s = statistics.median(slopes)
    offset = statistics.median(t - k * est_s for k, t in pts)
    dev_ms = sorted(abs(t - k * est_s - offset) * 1000.0 for k, t in pts)
    p95 = dev_ms[int(0.95 * (n - 1))]
    err = (est_s * 1000.0 - period) / period
    measured = (
        f"period {est_s * 1000.0:.3f} ms ({err * 100:+.2f} % of {period}), "
        f"jitter p95 {p95:.1f} ms, max {dev_ms[-1]:.1f} ms, over {n} SAMPLEs"
    )
    expect(abs(err) <= 0.02, measured)
    return measured


def check_pwm_direction(dev: Device) -> str:
    """PWM takes effect: each wheel's counts move the way its duty says, right and left apart."""
    dev.settle()
    d = max(1, dev.pwm_max // 3)
    s = Stream(dev)
    moves = []
    for dr, dl in ((d, -d), (-d, d)):
        for _ in range(20):
            s.step(dr, dl)
        a = s.current[1]
        for _ in range(10):
            s.step(dr, dl)
        b = s.current[1]
        moves.append((dr, dl, count_delta(a.count_r, b.count_r), count_delta(a.count_l, b.count_l)))
    s.close()
    text = "; ".join(
        f"duty {dr:+d}/{dl:+d}: counts {cr:+d}/{cl:+d} in 10 periods" for dr, dl, cr, cl in moves
    )
    for dr, dl, cr, cl in moves:
        expect(cr * dr > 0 and cl * dl > 0, f"counts moved against the duty: {text}")
    return text


def check_clamp(dev: Device) -> str:
    """A duty beyond ±pwm_max sets status bit1 (clamped); one within range, ±pwm_max itself
    included, clears it."""
    dev.settle()
    m = dev.pwm_max
    s = Stream(dev)
    seen = []
    for dr, dl, want in (
        (0, 0, False),
        (m + 1, 0, True),
        (0, 0, False),
        (0, -m - 1, True),
        (m, -m, False),
        (0x7FFF, -0x8000, True),
        (0, 0, False),
    ):
        status = s.observe(dr, dl)
        seen.append(f"{dr:+d}/{dl:+d}:{'C' if status & p.STATUS_CLAMPED else '-'}")
        if bool(status & p.STATUS_CLAMPED) != want:
            s.close()
            raise CheckFailed(
                f"duty {dr:+d}/{dl:+d} (pwm_max {m}): clamped bit {'not ' * want}set; {' '.join(seen)}"
            )
    s.close()
    return "clamped bit after " + " ".join(seen)


def check_late(dev: Device) -> str:
    """A PWM naming another SAMPLE's seq is applied but late: status bit2, late_commands +1;
    the next PWM on time clears the bit. Every PWM the suite sent is judged exactly (on time or
    late) from applied_seq, so late_commands must move by exactly the late ones."""
    dev.settle()
    before = dev.stats()
    s = Stream(dev)
    s.step()
    seq = s.current[0]
    late_status = s.observe(0, 0, sample_seq=(seq + 128) % 256)
    cleared = s.observe(0, 0)
    s.step()
    s.close()
    after = dev.stats()
    counted = stats_delta(before, after)["late_commands"]
    expected = sum(st.late for st in s.steps)
    measured = f"status {late_status:#04x} after the late PWM, {cleared:#04x} after the next; late_commands +{counted} (expected +{expected} of {len(s.steps)} PWMs)"
    expect(late_status & p.STATUS_LATE, f"late bit not set: {measured}")
    expect(not cleared & p.STATUS_LATE, f"late bit not cleared by an on-time PWM: {measured}")
    expect(counted == expected, f"late_commands counted wrong: {measured}")
    return measured
