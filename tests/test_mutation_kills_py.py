"""Behaviour that the mutation run (bench/mutation/py.py, mutmut) found no in-process test pinned
down: the codec's counters and size limits, the link client over pyserial's loop:// (whatever
the host writes comes back to it, so a frame sent raw plays the MCU's answer), and the control
laws against the paper's equations (/work/shared/paper.md) written out here by hand."""

from __future__ import annotations

import math
import os
import re
import struct
import time
from dataclasses import replace

import numpy as np
import pytest
import serial
from cobs import cobs

import protocol as p
from host.control.baselines import (
    ComputedTorqueController,
    ComputedTorqueGains,
    PIController,
    PiGains,
    pi_voltages,
)
from host.control.interface import Measurement
from host.control.kinematic import KinematicGains, kinematic_control, kinematic_rate, tracking_error
from host.control.mlp import (
    MLPController,
    MlpGains,
    generalised_torque,
    hidden_layer,
    initial_weights,
    network_input,
    tune,
)
from host.control.neuron import NeuronController, NeuronGains
from model.robot import load_robot
from model.scenario import load_scenario
from model.trajectory import RefPoint, reference_at
from protocol.codec import Decoder, crc16, encode
from protocol.link import (
    LinkError,
    LinkPortError,
    LinkRefused,
    LinkTimeout,
    RobotLink,
    count_delta,
    tick_delta,
)
from protocol.messages import _layout, field_names

ROBOT = load_robot()
GAINS = KinematicGains()
R_WHEEL, R_HALF = ROBOT.wheel_radius_m, ROBOT.half_axle_m
B_BAR = np.array([[1.0, 1.0], [R_HALF, -R_HALF]]) / R_WHEEL  # (13)
X_MAT = np.array([[1.0, R_HALF], [1.0, -R_HALF]]) / R_WHEEL  # (22)
EMF = ROBOT.gear_ratio**2 * ROBOT.kt_Nm_per_A * ROBOT.kb_V_s_per_rad / ROBOT.ra_ohm  # N² KT Kb / Ra
TO_VOLTS = ROBOT.ra_ohm / (ROBOT.gear_ratio * ROBOT.kt_Nm_per_A)  # Ra / (N KT)
INFO = p.Info(1, 0x0102, 0xBEEF, 16, 6, 1, 1000, 600)


def _wire(payload: bytes) -> bytes:
    return cobs.encode(payload) + b"\x00"


def _with_crc(head: bytes) -> bytes:
    return head + struct.pack("<H", crc16(head))


def _volts(tau) -> tuple[float, float]:
    """u = (Ra/(N KT)) B̄⁻¹ τ, the inverse motor model of (31)."""
    u = TO_VOLTS * np.linalg.solve(B_BAR, np.asarray(tau, dtype=float))
    return float(u[0]), float(u[1])


def _back_emf(v) -> np.ndarray:
    """(N² KT Kb/Ra) B̄ X v."""
    return EMF * B_BAR @ X_MAT @ np.asarray(v, dtype=float)


# --- codec --------------------------------------------------------------------------------------


def test_encoder_refuses_what_is_not_a_protocol_message():
    with pytest.raises(ValueError, match="not a protocol message: 'PWM'"):
        encode("PWM", 0)


def test_default_decoder_is_the_hosts():
    decoder = Decoder()
    assert decoder.rejected == []
    assert decoder.feed(encode(p.Sample(1, 2, 3, 4, 5), 7)) == [(7, p.Sample(1, 2, 3, 4, 5))]
    assert decoder.feed(encode(p.Pwm(1, 2, 3), 8)) == []  # a →MCU type is unknown to the host
    assert decoder.stats.unknown_type == 1


def test_decoder_counts_every_dropped_frame_not_just_the_first_of_each_kind():
    bad_cobs = b"\x05\x01\x00"  # the code byte points past the end of the candidate
    too_short = _wire(_with_crc(b"\x82"))  # a 3-byte payload
    bad_crc = _wire(b"\x82\x00" + bytes(8) + b"\x00\x00")
    unknown = _wire(_with_crc(b"\x7f\x01"))
    bad_length = _wire(_with_crc(b"\x82\x01\x00"))  # SAMPLE with a 1-byte body
    decoder = Decoder("host")
    for frame in (bad_cobs, too_short, bad_crc, unknown, bad_length) * 2:
        assert decoder.feed(frame) == []
    s = decoder.stats
    assert (s.framing_errors, s.crc_errors, s.unknown_type, s.bad_length) == (4, 2, 2, 2)
    assert s.rx_frames == 0


def test_a_32_byte_payload_passes_the_length_check_and_a_33_byte_one_does_not():
    """SPEC §2: payloads of 4..32 bytes; the 32-byte one here fails only its body length."""
    decoder = Decoder("host")
    longest = _wire(_with_crc(bytes([0x82, 5]) + b"\x01" * 28))
    assert len(longest) == 32 + 2
    assert decoder.feed(longest) == []
    assert (decoder.stats.bad_length, decoder.stats.framing_errors) == (1, 0)
    assert decoder.rejected == [p.Rejected(0x82, 5, 1)]
    decoder.feed(_wire(_with_crc(bytes([0x82, 6]) + b"\x01" * 29)))
    assert (decoder.stats.bad_length, decoder.stats.framing_errors) == (1, 1)


def test_layout_helper_builds_the_little_endian_body_of_its_type():
    cls, layout = _layout(0x03, p.Pwm, "PWM", True, "Bhh")
    assert cls is p.Pwm
    assert (layout.code, layout.name, layout.to_mcu) == (0x03, "PWM", True)
    assert layout.body.size == 5
    assert layout.body.pack(7, 0x0102, -2) == bytes([7, 0x02, 0x01, 0xFE, 0xFF])


def test_field_names_are_in_wire_order():
    assert field_names(p.Pwm) == ["sample_seq", "duty_r", "duty_l"]
    assert field_names(p.Info) == [
        "proto_version",
        "fw_version",
        "boot_id",
        "period_ms",
        "watchdog_periods",
        "flags",
        "pwm_max",
        "encoder_cpr",
    ]
    assert field_names(p.Hello) == []


# --- link: count and tick arithmetic ------------------------------------------------------------


def test_count_delta_is_the_signed_16_bit_difference():
    assert count_delta(65000, 464) == 1000
    assert count_delta(464, 65000) == -1000
    assert count_delta(0, 0x7FFF) == 0x7FFF
    assert count_delta(0, 0x8000) == -0x8000


def test_tick_delta_wraps_at_65536():
    assert tick_delta(65535, 0) == 1
    assert tick_delta(5, 5) == 0
    assert tick_delta(1, 0) == 65535


# --- link: the client over loop:// ---------------------------------------------------------------


@pytest.fixture
def link():
    with RobotLink("loop://", record=True) as lnk:
        yield lnk


def _device_says(lnk: RobotLink, msg, seq: int = 0) -> None:
    """On loop:// the bytes the host writes come back to it: this frame arrives from "the MCU"."""
    lnk.send_raw(encode(msg, seq))


def _sent(lnk: RobotLink) -> bytes:
    """Every byte on the wire so far (loop://: what the host wrote, in order)."""
    lnk.drain(0.03)
    return bytes(lnk.received)


def test_link_opens_with_one_flush_byte_and_nothing_known(link):
    assert link.poll(p.Sample) is None
    assert bytes(link.received) == b"\x00"
    assert link.info is None and link.nacks == [] and link.skipped_samples == 0


class _Counting:
    """A port wrapper that counts the bytes through it each way and passes everything on."""

    def __init__(self, port) -> None:
        self.port, self.read_bytes, self.written_bytes = port, 0, 0

    @property
    def in_waiting(self) -> int:
        return self.port.in_waiting

    def read(self, size: int = 1) -> bytes:
        data = self.port.read(size)
        self.read_bytes += len(data)
        return data

    def write(self, data: bytes):
        self.written_bytes += len(data)
        return self.port.write(data)

    def close(self) -> None:
        self.port.close()


def test_link_sends_and_receives_through_a_wrapped_port(link):
    counting = link.wrap_port(_Counting)
    frame = encode(INFO, 0)
    _device_says(link, INFO)
    assert link.receive(p.Info, 1.0) == (0, INFO)
    assert counting.written_bytes == len(frame)
    assert counting.read_bytes == 1 + len(frame)  # the flush byte was written before, read after
    assert bytes(link.received) == b"\x00" + frame  # the flush byte came before the wrap


def test_link_keeps_no_bytes_unless_asked():
    with RobotLink("loop://") as lnk:
        _device_says(lnk, INFO)
        assert lnk.receive(p.Info, 1.0) == (0, INFO)
        assert lnk.received is None


def test_link_numbers_its_frames_from_0_modulo_256(link):
    seqs = [link.send(p.Stop()) for _ in range(257)]
    assert seqs == [*range(256), 0]
    assert _sent(link) == b"\x00" + b"".join(encode(p.Stop(), s) for s in seqs)


def test_pwm_and_stop_put_their_frames_on_the_wire(link):
    link.pwm(9, 1000, -1000)
    link.stop()
    assert _sent(link) == b"\x00" + encode(p.Pwm(9, 1000, -1000), 0) + encode(p.Stop(), 1)
    # the host's own →MCU frames, looped back, are not frames for the host
    assert link.decoder.stats.unknown_type == 2 and link.drain(0.0) == []


def test_record_keeps_every_byte_read(link):
    _device_says(link, INFO)
    link.poll(p.Sample)
    _device_says(link, p.Nack(2, 2), 1)
    link.poll(p.Sample)
    assert bytes(link.received) == b"\x00" + encode(INFO, 0) + encode(p.Nack(2, 2), 1)
    assert link.nacks == [p.Nack(2, 2)]


def test_receive_takes_the_oldest_frame_of_its_kind_and_leaves_the_others(link):
    s1, s2 = p.Sample(1, 0, 0, 0, 0), p.Sample(2, 0, 0, 0, 0)
    _device_says(link, s1, 10)
    _device_says(link, INFO, 11)
    _device_says(link, s2, 12)
    assert link.receive(p.Info, 1.0) == (11, INFO)
    assert link.receive((p.Stats, p.Sample), 1.0) == (10, s1)
    _device_says(link, p.Nack(1, 1), 13)
    link.poll(p.Stats)
    assert link.drop_queued(p.Sample) == [(12, s2)]
    assert link.poll(p.Nack) == (13, p.Nack(1, 1))
    assert link.poll(p.Sample) is None


def test_receive_waits_its_timeout_then_names_what_it_waited_for(link):
    start = time.monotonic()
    with pytest.raises(LinkTimeout) as caught:
        link.receive((p.Info, p.Nack), 0.05)
    assert time.monotonic() - start >= 0.05
    assert (
        str(caught.value)
        == "loop://: no Info or Nack within 0.05 s (is the robot powered, and the baud rate right?)"
    )
    with pytest.raises(LinkTimeout, match=r"^loop://: no Sample within 0\.01 s \("):
        link.receive(p.Sample, 0.01)


def test_next_sample_answers_the_newest_and_counts_the_skipped(link):
    for tick in range(1, 5):
        _device_says(link, p.Sample(tick, 0, 0, 0, 0), tick)
    assert link.next_sample() == (4, p.Sample(4, 0, 0, 0, 0))
    assert link.skipped_samples == 3
    for tick in (5, 6):
        _device_says(link, p.Sample(tick, 0, 0, 0, 0), tick)
    assert link.next_sample() == (6, p.Sample(6, 0, 0, 0, 0))
    assert link.skipped_samples == 4
    with pytest.raises(LinkTimeout, match=r"no Sample within 0\.5 s"):
        link.next_sample()


def test_hello_configure_and_stats_send_their_requests_and_return_the_answers(link):
    _device_says(link, INFO)
    assert link.hello() == INFO and link.info == INFO
    configured = replace(INFO, period_ms=20, watchdog_periods=7)
    _device_says(link, configured)
    assert link.configure(20, 7) == configured and link.info == configured
    quiet = replace(INFO, flags=0)
    _device_says(link, quiet)
    assert link.configure(stream=False) == quiet and link.info == quiet
    stats = p.Stats(1, 2, 3, 4, 5, 6, 7, 8)
    _device_says(link, stats)
    assert link.stats() == stats
    assert _sent(link) == b"".join(
        [
            b"\x00",
            encode(INFO, 0),
            encode(p.Hello(), 0),
            encode(configured, 0),
            encode(p.Config(20, 7, p.FLAG_STREAM), 1),
            encode(quiet, 0),
            encode(p.Config(16, 6, 0), 2),
            encode(stats, 0),
            encode(p.GetStats(), 3),
        ]
    )


@pytest.mark.parametrize("request_", ["hello", "configure"])
def test_hello_and_configure_wait_only_as_long_as_asked(link, request_):
    start = time.monotonic()
    with pytest.raises(LinkTimeout, match=r"no Info or Nack within 0\.05 s"):
        getattr(link, request_)(timeout_s=0.05)
    assert time.monotonic() - start < 1.5  # not the default 2 s


def test_a_request_does_not_take_an_older_unread_answer(link):
    old = replace(INFO, boot_id=1)
    _device_says(link, old)
    link.poll(p.Sample)  # old is now queued
    _device_says(link, INFO)
    assert link.hello() == INFO


class _Sizes(_Counting):
    """A port wrapper that notes the size of every read asked of it."""

    def __init__(self, port) -> None:
        super().__init__(port)
        self.asked: list[int] = []

    def read(self, size: int = 1) -> bytes:
        self.asked.append(size)
        return super().read(size)


def test_a_read_asks_at_once_for_every_byte_the_shortest_frame_awaited_still_lacks(link):
    frame = encode(p.Sample(1, 2, 3, 4, 5), 9)
    link.poll(p.Sample)  # the flush byte
    link.send_raw(frame[:5])
    assert link.poll(p.Sample) is None  # the decoder holds 5 bytes of the SAMPLE
    sizes = link.wrap_port(_Sizes)
    with pytest.raises(LinkTimeout):
        link.receive(p.Sample, 0.001)  # one read of up to 5 ms: nothing more comes
    with pytest.raises(LinkTimeout):
        link.receive((p.Info, p.Nack), 0.001)  # a NACK is the shortest of the two
    assert sizes.asked == [len(frame) - 5, len(encode(p.Nack(1, 1), 0)) - 5]
    link.send_raw(frame[5:])
    assert link.receive(p.Sample, 1.0) == (9, p.Sample(1, 2, 3, 4, 5))
    assert sizes.asked[2:] == [len(frame) - 5]  # the rest, in one read
    assert link.poll(object) is None and sizes.asked[3:] == [1]  # a poll waits for a byte only


def test_a_nack_to_a_request_raises_with_its_reason(link):
    _device_says(link, p.Nack(0x02, p.NACK_BAD_VALUE))
    with pytest.raises(LinkRefused) as caught:
        link.configure(period_ms=0)
    assert str(caught.value) == "loop://: MCU refused Config (bad value)"
    assert link.nacks == [p.Nack(0x02, 2)]
    _device_says(link, p.Nack(0x05, 9))
    with pytest.raises(LinkRefused) as caught:
        link.stats()
    assert str(caught.value) == "loop://: MCU refused GetStats (9)"
    _device_says(link, p.Nack(0x04, 3))
    assert link.request(p.Stop(), p.Nack) == p.Nack(0x04, 3)  # asked for a NACK: no error


def test_link_keeps_only_the_newest_256_unread_frames(link):
    for start in (0, 100, 200):  # loop:// holds 4096 bytes: read all of each batch
        for tick in range(start, start + 100):
            _device_says(link, p.Sample(tick, 0, 0, 0, 0), tick % 256)
        while link._port.in_waiting:
            link.poll(p.Info)
    frames = link.drain(0.0)
    assert [msg.tick for _, msg in frames] == list(range(44, 300))


def test_poll_does_not_wait_for_data(link):
    start = time.monotonic()
    for _ in range(10):
        assert link.poll(p.Sample) is None
    assert time.monotonic() - start < 2.0  # 10 reads of at most 5 ms each


def test_a_write_that_cannot_finish_within_a_second_fails():
    """loop:// at 300 baud takes 1.33 s for 40 bytes, longer than the link's write timeout."""
    with RobotLink("loop://", baudrate=300) as lnk:
        start = time.monotonic()
        with pytest.raises(LinkPortError) as caught:
            lnk.send_raw(bytes(40))
        assert 0.9 < time.monotonic() - start < 5.0
        assert str(caught.value) == "loop://: write failed: Write timeout"


def test_a_failing_port_names_itself_and_the_failure_once(link):
    def broken(size=1):
        raise serial.SerialException("read failed: device reports readiness to read but returned no data")

    link._port.read = broken
    with pytest.raises(LinkPortError) as caught:
        link.poll(p.Sample)
    assert str(caught.value) == "loop://: read failed: device reports readiness to read but returned no data"
    link.close()
    with pytest.raises(LinkPortError) as caught:
        link.stop()
    assert str(caught.value) == "loop://: write failed: Attempting to use a port that is not open"
    del link._port.read
    with pytest.raises(LinkPortError) as caught:
        link.poll(p.Sample)
    assert str(caught.value) == "loop://: read failed: Attempting to use a port that is not open"


def test_link_refuses_a_file_that_is_not_a_serial_device(tmp_path):
    path = tmp_path / "robot"
    path.write_text("")
    with pytest.raises(LinkError) as caught:
        RobotLink(str(path))
    assert str(caught.value) == f"cannot open {path}: not a serial device (a terminal or pty is needed)"


def test_a_name_with_a_scheme_goes_to_pyserial_as_a_url(tmp_path):
    (tmp_path / "x:").mkdir()
    (tmp_path / "x:" / "y").write_text("")  # so that the name also exists as a regular file
    with pytest.raises(LinkError) as caught:
        RobotLink(f"{tmp_path}/x://y")
    assert "not a serial device" not in str(caught.value)
    assert str(caught.value).startswith(f"cannot open {tmp_path}/x://y: ")


def test_link_reports_a_port_it_cannot_open():
    with pytest.raises(LinkError) as caught:
        RobotLink("bogus://robot")
    assert re.match(r"^cannot open bogus://robot: \S", str(caught.value))


def test_link_opens_a_pty_and_flushes_it():
    master, slave = os.openpty()
    try:
        with RobotLink(os.ttyname(slave)) as lnk:
            assert os.read(master, 16) == b"\x00"
            lnk.pwm(1, 2, 3)
            assert os.read(master, 16) == encode(p.Pwm(1, 2, 3), 0)
    finally:
        os.close(master)
        os.close(slave)


# --- kinematic level ----------------------------------------------------------------------------


def test_kinematic_rate_is_the_derivative_of_26_with_a_large_heading_error():
    """Central differences of (26) along the motion v = vc, ω = ωc, on the figure-eight where
    vr' ≠ 0, 0.6 rad off the reference heading."""
    ref = load_scenario("figure8").reference
    t, h = 20.0, 1e-5
    r0 = reference_at(ref, t)
    assert abs(r0.dv_m_s2) > 1e-4 and abs(r0.domega_rad_s2) > 1e-5
    pose = (r0.x_m - 0.1, r0.y_m + 0.05, r0.theta_rad - 0.6)
    e = tracking_error(pose, r0)
    vc = kinematic_control(e, r0, GAINS)

    def vc_after(step):
        x, y, th = pose
        moved = (x + step * vc[0] * math.cos(th), y + step * vc[0] * math.sin(th), th + step * vc[1])
        r = reference_at(ref, t + step)
        return kinematic_control(tracking_error(moved, r), r, GAINS)

    ahead, behind = vc_after(h), vc_after(-h)
    numeric = ((ahead[0] - behind[0]) / (2 * h), (ahead[1] - behind[1]) / (2 * h))
    assert kinematic_rate(e, vc, r0, GAINS) == pytest.approx(numeric, rel=1e-6, abs=1e-9)


# --- the adaptive controller --------------------------------------------------------------------


def _m(t, dt, pose, ds, dth, ref, velocity=None):
    return Measurement(t, dt, pose, ds, dth, ref, velocity)


REF = RefPoint(1.0, 0.0, math.pi / 2, 0.05, 0.05, 0.002, -0.001)
POSE = (1.08, -0.02, math.pi / 2 + 0.1)


def test_first_step_after_reset_neither_learns_nor_reports_an_error_whatever_its_dt():
    weights = (1.0, 2.0, 0.5)
    for variant in ("vc", "ec"):
        ctl = NeuronController(ROBOT, gains=NeuronGains(initial_weights=weights), filter_input=variant)
        cmd = ctl.step(_m(5.0, 0.016, POSE, 0.001, 0.002, REF))
        assert (cmd.extras["ec1"], cmd.extras["ec2"]) == (0.0, 0.0)
        assert (cmd.extras["U1"], cmd.extras["U2"], cmd.extras["U3"]) == weights
        if variant == "ec":  # the filter is driven by ec = 0
            assert (cmd.extras["psi1"], cmd.extras["psi2"]) == (0.0, 0.0)


def test_a_sample_with_dt_0_changes_neither_weights_nor_filter():
    ctl = NeuronController(ROBOT, gains=NeuronGains(initial_weights=(1.0, 2.0, 0.5)))
    ctl.step(_m(0.0, 0.0, POSE, 0.0, 0.0, REF))
    first = ctl.step(_m(0.016, 0.016, POSE, 0.0005, 0.0001, REF)).extras
    again = ctl.step(_m(0.016, 0.0, POSE, 0.0, 0.0, REF)).extras
    for key in ("U1", "U2", "U3", "psi1", "psi2"):
        assert again[key] == first[key]
    assert (again["ec1"], again["ec2"]) == (0.0, 0.0)


def test_learning_law_41_with_its_e_modification_term():
    """Û ← Û + T Γ (Yᵀ ec − κ ‖ec‖ Û), from Û ≠ 0, Y of the interval's vc'."""
    g = NeuronGains(initial_weights=(2.0, 1.0, 0.5))
    ctl = NeuronController(ROBOT, gains=g)
    ctl.step(_m(0.0, 0.0, POSE, 0.0, 0.0, REF))
    e0 = tracking_error(POSE, REF)
    vc0 = kinematic_control(e0, REF, GAINS)
    dv, dw = kinematic_rate(e0, vc0, REF, GAINS)
    dt, ds, dth = 0.016, 0.0002, 0.0003
    cmd = ctl.step(_m(dt, dt, POSE, ds, dth, REF))
    ec = np.array([vc0[0] - ds / dt, vc0[1] - dth / dt])
    y = np.array([[dv, 0.0, 0.0], [0.0, dw, -dw]])
    u_hat = np.array(g.initial_weights)
    want = u_hat + dt * np.array(g.gamma) * (y.T @ ec - g.kappa * np.linalg.norm(ec) * u_hat)
    assert [cmd.extras[k] for k in ("U1", "U2", "U3")] == pytest.approx(list(want), rel=1e-12)


# --- computed torque ----------------------------------------------------------------------------


def test_computed_torque_against_its_equation_with_an_offset_centre_of_mass():
    """τ = M̄ (vc' + Kd ec) + (N² KT Kb/Ra) B̄ X v, M̄ = diag(m, I − m d²), with the m and I given
    (not the robot's), non-default Kd and d ≠ 0."""
    robot = replace(ROBOT, com_offset_m=0.05)
    gains = ComputedTorqueGains(kd=(50.0, 20.0))
    ctl = ComputedTorqueController(robot, gains=gains, mass_kg=12.0, inertia_kgm2=6.0)
    v = (0.03, 0.02)
    cmd = ctl.step(_m(1.0, 0.016, POSE, 0.0, 0.0, REF, v))
    e = tracking_error(POSE, REF)
    vc = kinematic_control(e, REF, GAINS)
    dvc = kinematic_rate(e, vc, REF, GAINS)
    ec = (vc[0] - v[0], vc[1] - v[1])
    m_bar = np.diag([12.0, 6.0 - 12.0 * 0.05**2])
    tau = m_bar @ (np.array(dvc) + np.array(gains.kd) * np.array(ec)) + _back_emf(v)
    assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(_volts(tau), rel=1e-12)
    assert cmd.vc == pytest.approx(vc) and cmd.e == pytest.approx(e)
    assert cmd.extras == pytest.approx({"ec1": ec[0], "ec2": ec[1]})
    assert set(cmd.extras) == set(ctl.log_fields)


@pytest.mark.parametrize("make", [MLPController, ComputedTorqueController], ids=["mlp", "computed-torque"])
def test_velocity_controllers_say_why_they_cannot_run_on_the_robot(make):
    ctl = make(ROBOT)
    text = f"the {'MLP' if make is MLPController else 'computed-torque'} controller needs the measured velocity (Measurement.velocity), which only simulations provide"
    with pytest.raises(ValueError, match="^" + re.escape(text) + "$"):
        ctl.step(_m(0.0, 0.0, POSE, 0.0, 0.0, REF))


# --- the PI baseline ----------------------------------------------------------------------------


def _xi(v, w):
    """Wheel speeds ξ = X [v, ω] (22)."""
    return X_MAT @ np.array([v, w])


def test_pi_over_three_intervals_by_hand():
    """ε(k) = ξc(k−1) − X [Δs, Δθ](k)/T, u(k) = N Kb ξc(k) + Kp ε(k) + Ki Σ_{j<k} ε(j) T."""
    gains = PiGains(kp=2.0, ki=100.0)
    ctl = PIController(ROBOT, gains=gains)
    nkb = ROBOT.gear_ratio * ROBOT.kb_V_s_per_rad
    dt = 0.016
    poses = [
        (1.01, 0.002, math.pi / 2 + 0.02),
        (1.011, 0.003, math.pi / 2 + 0.018),
        (1.012, 0.004, math.pi / 2),
    ]
    moves = [(0.0, 0.0), (0.0006, 0.0012), (0.0009, -0.0004)]
    integral = np.zeros(2)
    xi_prev = None
    for k, (pose, (ds, dth)) in enumerate(zip(poses, moves, strict=True)):
        cmd = ctl.step(_m(k * dt, dt if k else 0.0, pose, ds, dth, REF))
        xi_c = _xi(*kinematic_control(tracking_error(pose, REF), REF, GAINS))
        err = np.zeros(2) if xi_prev is None else xi_prev - _xi(ds / dt, dth / dt)
        u = nkb * xi_c + gains.kp * err + gains.ki * integral
        assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(tuple(u), rel=1e-12)
        assert np.all(np.abs(u) < ROBOT.supply_V)  # unsaturated: the integral grows
        integral = integral + err * (dt if k else 0.0)
        want = dict(zip(ctl.log_fields, (*xi_c, *err, *integral), strict=True))
        assert cmd.extras == pytest.approx(want, rel=1e-12)
        xi_prev = xi_c


def test_pi_first_step_and_a_repeated_sample_have_no_error():
    ctl = PIController(ROBOT)
    first = ctl.step(_m(5.0, 0.016, POSE, 0.001, 0.002, REF))
    again = ctl.step(_m(5.0, 0.0, POSE, 0.0, 0.0, REF))
    for cmd in (first, again):
        assert (cmd.extras["err_r"], cmd.extras["err_l"]) == (0.0, 0.0)


def test_pi_integral_stops_at_the_supply_unless_the_error_would_reduce_the_demand():
    gains = PiGains(kp=2.0, ki=0.0)
    nkb = ROBOT.gear_ratio * ROBOT.kb_V_s_per_rad
    assert ROBOT.supply_V == 24.0
    # exactly at the supply, the error pushing further out: stop
    u, grow = pi_voltages(ROBOT, gains, (0.0, 0.0), (12.0, -12.0), (0.0, 0.0))
    assert u == [24.0, -24.0] and grow == [False, False]
    # beyond the supply by a little, a small error pushing further out: stop; pulling back: grow
    beyond = (30.0 / nkb, -30.0 / nkb)
    u, grow = pi_voltages(ROBOT, gains, beyond, (0.01, -0.01), (0.0, 0.0))
    assert u == pytest.approx([30.02, -30.02]) and grow == [False, False]
    u, grow = pi_voltages(ROBOT, gains, beyond, (-0.01, 0.01), (0.0, 0.0))
    assert grow == [True, True]


# --- the MLP ------------------------------------------------------------------------------------


def test_hidden_layer_is_the_logistic_sigmoid_with_a_bias_unit():
    z = np.array([-2.0, -0.5, 0.0, 0.5, 3.0])
    V = np.zeros((1, 7, 5))
    V[0, 0, :] = z  # the bias input's row
    x = np.zeros((1, 7))
    x[0, 0] = 1.0
    got_z, sig, dsig = hidden_layer(V, x)
    s = np.array([1.0 / (1.0 + math.exp(-v)) for v in z])
    assert got_z[0] == pytest.approx(z)
    assert sig[0] == pytest.approx([1.0, *s], rel=1e-15)
    assert dsig[0] == pytest.approx(s * (1.0 - s), rel=1e-15)


def test_network_input_divides_each_input_by_its_scale():
    gains = MlpGains(input_scale=(0.1, 0.2, 0.4, 0.5, 1.0, 2.0))
    col = lambda v: np.array([v])  # noqa: E731
    x = network_input(gains, (col(0.1), col(0.2)), (col(0.3), col(0.4)), (col(0.5), col(0.6)))
    assert x[0] == pytest.approx([1.0, 1.0, 1.0, 0.75, 0.8, 0.5, 0.3])


def test_initial_hidden_weights_are_drawn_on_both_sides_of_0():
    gains = MlpGains(initial_v_range=0.7)
    W, V = initial_weights(gains, 2)
    assert np.all(W == 0.0)
    assert np.all(np.abs(V) <= 0.7) and V.min() < -0.1 and V.max() > 0.1
    assert np.array_equal(V[0], V[1])


def _lewis_step(W, V, x, ec, dt, f, g, kappa):
    """W' = F σ̂ ecᵀ − F σ̂' Vᵀx ecᵀ − κ F ‖ec‖ W,  V' = G x (σ̂'ᵀ W ec)ᵀ − κ G ‖ec‖ V, for one
    robot, written with loops."""
    hidden = V.shape[1]
    z = [sum(V[i, j] * x[i] for i in range(7)) for j in range(hidden)]
    s = [1.0 / (1.0 + math.exp(-v)) for v in z]
    sig = [1.0, *s]
    ds = [v * (1.0 - v) for v in s]
    norm = math.hypot(*ec)
    W2, V2 = W.copy(), V.copy()
    for i in range(hidden + 1):
        jac_z = 0.0 if i == 0 else ds[i - 1] * z[i - 1]  # (σ̂' Vᵀ x)_i
        for k in range(2):
            W2[i, k] += dt * f * ((sig[i] - jac_z) * ec[k] - kappa * norm * W[i, k])
    for j in range(hidden):
        back = ds[j] * sum(W[j + 1, k] * ec[k] for k in range(2))  # (σ̂'ᵀ W ec)_j
        for i in range(7):
            V2[i, j] += dt * g * (x[i] * back - kappa * norm * V[i, j])
    return W2, V2


def test_tune_is_one_euler_step_of_lewis_laws():
    rng = np.random.default_rng(3)
    W, V = rng.normal(0.0, 0.5, (1, 6, 2)), rng.normal(0.0, 0.5, (1, 7, 5))
    x = np.concatenate([[1.0], rng.normal(0.0, 1.0, 6)])[None]
    ec = np.array([[0.02, -0.03]])
    gains = MlpGains(f=300.0, g=40.0, kappa=0.5)
    z, sig, dsig = hidden_layer(V, x)
    W2, V2 = tune(W, V, x, z, sig, dsig, ec, 0.016, gains)
    want_W, want_V = _lewis_step(W[0], V[0], x[0], ec[0], 0.016, 300.0, 40.0, 0.5)
    assert W2[0] == pytest.approx(want_W, rel=1e-12)
    assert V2[0] == pytest.approx(want_V, rel=1e-12)


def test_tune_with_gains_per_robot_gives_each_robot_its_own():
    rng = np.random.default_rng(4)
    n = 3
    W, V = rng.normal(0.0, 0.5, (n, 6, 2)), rng.normal(0.0, 0.5, (n, 7, 5))
    x = np.concatenate([np.ones((n, 1)), rng.normal(0.0, 1.0, (n, 6))], axis=1)
    ec = rng.normal(0.0, 0.03, (n, 2))
    f, g = np.array([100.0, 300.0, 900.0]), np.array([10.0, 40.0, 0.0])
    z, sig, dsig = hidden_layer(V, x)
    W2, V2 = tune(W, V, x, z, sig, dsig, ec, 0.016, MlpGains(f=f, g=g, kappa=0.5))
    for i in range(n):
        want_W, want_V = _lewis_step(W[i], V[i], x[i], ec[i], 0.016, f[i], g[i], 0.5)
        assert W2[i] == pytest.approx(want_W, rel=1e-12)
        assert V2[i] == pytest.approx(want_V, rel=1e-12)


def test_generalised_torque_adds_back_emf_and_kd_per_channel():
    gains = MlpGains(kd=(1000.0, 150.0))
    f_hat = np.array([[3.0, -2.0]])
    vc = (np.array([0.1]), np.array([0.05]))
    ec = np.array([[0.01, -0.02]])
    force, torque = generalised_torque(ROBOT, gains, f_hat, vc, ec)
    emf = _back_emf((0.1, 0.05))
    assert (force[0], torque[0]) == pytest.approx((3.0 + emf[0] + 10.0, -2.0 + emf[1] - 3.0), rel=1e-12)


def test_mlp_step_by_hand_for_one_robot_on_python_floats():
    gains = MlpGains()
    ctl = MLPController(ROBOT, gains=gains)
    rng = np.random.default_rng(5)
    ctl.W = rng.normal(0.0, 2.0, (1, 6, 2))
    W0, V0 = ctl.W[0].copy(), ctl.V[0].copy()
    v = (0.04, 0.03)
    cmd = ctl.step(_m(1.0, 0.016, POSE, 0.0, 0.0, REF, v))
    e = tracking_error(POSE, REF)
    vc = kinematic_control(e, REF, GAINS)
    dvc = kinematic_rate(e, vc, REF, GAINS)
    x = np.array([1.0, *(np.array([*vc, *dvc, *v]) / np.array(gains.input_scale))])
    z = V0.T @ x
    sig = np.concatenate([[1.0], 1.0 / (1.0 + np.exp(-z))])
    f_hat = W0.T @ sig
    ec = np.array(vc) - np.array(v)
    tau = f_hat + _back_emf(vc) + np.array(gains.kd) * ec
    assert (cmd.u_r_V, cmd.u_l_V) == pytest.approx(_volts(tau), rel=1e-12)
    assert (cmd.extras["f1"], cmd.extras["f2"]) == pytest.approx(tuple(f_hat), rel=1e-12)
    assert (cmd.extras["ec1"], cmd.extras["ec2"]) == pytest.approx(tuple(ec), rel=1e-12)
    # one robot: Python floats, as every scalar controller gives the host's loop
    assert all(type(value) is float for value in (*cmd.e, *cmd.vc, cmd.u_r_V, cmd.u_l_V))
    assert all(type(value) is float for value in cmd.extras.values())


def test_mlp_for_three_robots_with_a_dt_each_follows_each_robots_scalar_run():
    dts = [0.016, 0.008, 0.032]
    scalars = [MLPController(ROBOT) for _ in dts]
    fleet = MLPController(ROBOT)
    fleet.reset(robots=3)
    poses = [POSE, (1.05, 0.01, math.pi / 2 - 0.05), (0.97, -0.03, math.pi / 2 + 0.2)]
    velocities = [(0.04, 0.03), (0.05, 0.06), (0.02, 0.01)]
    for k in range(3):
        dt = [0.0] * 3 if k == 0 else dts
        want = [
            c.step(_m(k * 0.016, d, pose, 0.0, 0.0, REF, vel))
            for c, d, pose, vel in zip(scalars, dt, poses, velocities, strict=True)
        ]
        cols = [np.array(c) for c in zip(*poses, strict=True)]
        vel_cols = tuple(np.array(c) for c in zip(*velocities, strict=True))
        got = fleet.step(_m(k * 0.016, np.array(dt), tuple(cols), np.zeros(3), np.zeros(3), REF, vel_cols))
        for key in fleet.log_fields:
            assert np.shape(got.extras[key]) == (3,)
        for i, cmd in enumerate(want):
            assert (got.u_r_V[i], got.u_l_V[i]) == pytest.approx((cmd.u_r_V, cmd.u_l_V), rel=1e-9)
            assert got.extras["W_norm"][i] == pytest.approx(cmd.extras["W_norm"], rel=1e-9, abs=1e-15)


def test_frame_length_is_the_wire_length_of_every_message_type():
    """frame_length is what RobotLink waits for: every frame of a type is that long on the wire."""
    for cls, layout in p.LAYOUTS.items():
        fields = layout.body.unpack(bytes([0x5A]) * layout.body.size) if layout.body.size else ()
        assert p.frame_length(cls) == len(p.encode(cls(*fields), 7)), cls.__name__


def test_a_candidate_fed_in_pieces_is_held_up_to_one_byte_more_than_a_frame_can_have():
    from protocol.codec import MAX_ENCODED

    decoder = p.Decoder("mcu")
    decoder.feed(b"\x01" * 20)
    assert decoder.partial_bytes == 20
    decoder.feed(b"\x01" * (MAX_ENCODED + 1 - 20))  # exactly fills what is held
    assert decoder.partial_bytes == MAX_ENCODED + 1
    decoder.feed(b"\x01" * 20)
    assert decoder.partial_bytes == MAX_ENCODED + 1
    assert decoder.feed(b"\x00" + p.encode(p.Stop(), 3)) == [(3, p.Stop())]
    assert decoder.stats.framing_errors == 1
    assert decoder.partial_bytes == 0
