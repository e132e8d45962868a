"""run.mcap: what `host run` records, read back with the mcap package's reader; the log
rebuilt from it; the file a SIGKILLed host leaves; bad files refused with one line; the replay of
a recorded lockstep run, as it is and with a changed gain or controller."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from simhost import REPO, Sim
from test_host_run import host_run, recorded_outcome_and_motor_frames, wait_rows

import protocol as p
from host.control.gains import load_settings
from host.control.registry import make_controller
from host.outputs import read_log
from host.recording.layout import LAYOUT_FILE, layout_json
from host.recording.mcap_reader import PARSE_ERRORS
from host.recording.mcap_writer import FastMessages, spill_chunk_indexes
from host.recording.replay import _summarise
from host.session import ControlSession
from model.robot import load_robot
from model.scenario import load_scenario

SAMPLES_140_S = 8751  # 140 s at 16 ms, both ends included
TOPICS = {
    "/wire/host_to_mcu": "neuro_robot.WireBytes",
    "/wire/mcu_to_host": "neuro_robot.WireBytes",
    **{f"/frames/{t}": f"neuro_robot.frame.{t}" for t in ("HELLO", "CONFIG", "PWM", "STOP", "GET_STATS")},
    **{f"/frames/{t}": f"neuro_robot.frame.{t}" for t in ("INFO", "SAMPLE", "STATS", "NACK")},
    "/pose": "foxglove.PoseInFrame",
    "/reference": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/controller": "neuro_robot.ControllerState",
    "/link": "neuro_robot.LinkStats",
    "/events": "foxglove.Log",
}
ONE_PER_SAMPLE = ("/pose", "/reference", "/tf", "/controller", "/frames/PWM")


def host(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "host", *args], cwd=REPO, capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def circle(lockstep_circle):
    """The paper's circle, 140 s, full stack in lockstep, recorded (the default)."""
    code, _, err, folder = lockstep_circle("analytic")
    assert code == 0, err
    return folder


def test_the_recording_has_every_channel_and_schema_and_one_message_per_sample(circle):
    summary = json.loads((circle / "summary.json").read_text())
    rows = (circle / "log.csv").read_text().splitlines()[1:]
    assert summary["tracking"]["samples"] == len(rows) == SAMPLES_140_S
    with (circle / "run.mcap").open("rb") as f:
        reader = make_reader(f)
        mcap_summary = reader.get_summary()
        channels = {c.topic: c for c in mcap_summary.channels.values()}
        assert {t: mcap_summary.schemas[c.schema_id].name for t, c in channels.items()} == TOPICS
        counts = {t: 0 for t in TOPICS}
        pose_times, publish_times = [], []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] += 1
            assert schema.encoding in ("jsonschema", "protobuf") and schema.data
            if channel.topic == "/pose":
                pose_times.append(message.log_time)
                publish_times.append(message.publish_time)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a for a in reader.iter_attachments()}
    assert all(counts[t] == SAMPLES_140_S for t in ONE_PER_SAMPLE), counts
    # every SAMPLE received is there, also any that came after the last answered one
    assert SAMPLES_140_S <= counts["/frames/SAMPLE"] <= SAMPLES_140_S + 3
    assert counts["/scene"] > 0 and counts["/link"] > 0 and counts["/events"] >= 1
    assert counts["/frames/INFO"] >= 3 and counts["/frames/STATS"] == 1 and counts["/frames/STOP"] == 1
    # log time: the MCU's, tick x 16 ms; publish time: the wall clock, in order
    assert pose_times == [16_000_000 * k for k in range(SAMPLES_140_S)]
    assert publish_times == sorted(publish_times) and publish_times[0] > 1.6e18
    assert metadata["neuro_robot.run"]["controller"] == "proposed"
    assert metadata["neuro_robot.outcome"]["samples"] == str(SAMPLES_140_S)
    assert set(attachments) == {
        "controller.toml",
        "robot.toml",
        "trajectory.toml",
        "scenario.toml",
        "summary.json",
    }
    assert attachments["summary.json"].data == (circle / "summary.json").read_bytes()
    assert attachments["controller.toml"].data == (REPO / "config" / "controller.toml").read_bytes()
    assert (circle / "run.mcap").stat().st_size < 20e6


def test_the_controller_channel_holds_the_log_rows(circle):
    with (circle / "run.mcap").open("rb") as f:
        rows = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/controller"])]
    header = (circle / "log.csv").read_text().splitlines()[0].split(",")
    assert list(rows[0]) == header
    assert rows[100]["t"] == pytest.approx(1.6) and rows[100]["tick"] == 100


def test_export_rebuilds_log_csv_byte_for_byte(circle, tmp_path):
    r = host("export", str(circle / "run.mcap"), "--csv", str(tmp_path / "log.csv"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "log.csv").read_bytes() == (circle / "log.csv").read_bytes()
    assert f"{SAMPLES_140_S:,} rows" in r.stdout


def _read_what_is_there(path: Path) -> list[Message]:
    """Every message before the cut, with the mcap package's stream reader (no footer needed)."""
    messages = []
    with path.open("rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    messages.append(record)
        except PARSE_ERRORS:  # the cut: an unfinished record at the end
            pass
    return messages


def test_a_host_killed_with_sigkill_leaves_a_file_readable_to_within_1_s_of_the_kill(tmp_path):
    sim = Sim(tmp_path, "--clock", "realtime", "--plant", "analytic", "--scenario", "circle")
    out = tmp_path / "out"
    try:
        proc = host_run(sim.link, out, "--duration", "30")
        wait_rows(out / "log.csv", 2.5, proc)
        killed_at_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        sim.close()
    messages = _read_what_is_there(out / "run.mcap")
    assert max(m.publish_time for m in messages) >= killed_at_ns - 1_000_000_000
    csv_rows = (out / "log.csv").read_text().splitlines()
    t_csv = float(csv_rows[-2].split(",")[6])  # the last complete row's t
    t_mcap = max(m.log_time for m in messages) / 1e9
    assert t_mcap >= t_csv - 1.0
    assert_salvaged(out, tmp_path)


def assert_salvaged(out: Path, tmp_path: Path) -> None:
    """export and replay read out/run.mcap, cut off, up to the cut and say how much they got."""
    r = host("export", str(out / "run.mcap"), "--csv", str(tmp_path / "x.csv"))
    assert r.returncode == 0, r.stderr
    note = re.fullmatch(
        r"host export: warning: \S+: (?:cut off before its end \(was the host killed\?\)|damaged or cut "
        r"off inside a record \(.*\)); read up to there: ([\d,]+) samples, to t = [\d.]+ s\n",
        r.stderr,
    )
    assert note, r.stderr
    samples = int(note[1].replace(",", ""))
    assert r.stdout == f"{tmp_path / 'x.csv'}: {samples:,} rows\n" and samples > 100
    exported = (tmp_path / "x.csv").read_bytes()
    assert (out / "log.csv").read_bytes().startswith(exported)  # the log's rows, up to the cut
    r = host("replay", str(out / "run.mcap"))
    assert r.returncode == 0 and r.stdout == f"identical: {samples:,} commands\n", r.stdout + r.stderr
    assert r.stderr.startswith("host replay: warning: ") and r.stderr.count("\n") == 1, r.stderr


def test_half_a_recording_is_read_up_to_the_cut(circle, tmp_path):
    cut = tmp_path / "cut"
    cut.mkdir()
    whole = (circle / "run.mcap").read_bytes()
    (cut / "run.mcap").write_bytes(whole[: len(whole) // 2])
    (cut / "log.csv").write_bytes((circle / "log.csv").read_bytes())
    assert_salvaged(cut, tmp_path)


def _foreign(path: Path) -> None:
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        channel = writer.register_channel("/x", "json", writer.register_schema("x", "jsonschema", b"{}"))
        writer.add_message(channel, 1, b"{}", 1)
        writer.finish()


@pytest.mark.parametrize("command", ["export", "replay"])
@pytest.mark.parametrize(
    ("make", "message"),
    [
        (None, "No such file or directory"),
        (lambda p, _: p.write_text("not mcap"), "not an MCAP file"),
        (lambda p, _: p.write_bytes(b""), "not an MCAP file"),
        (lambda p, _: _foreign(p), "not a recording of `python -m host run`"),
    ],
)
def test_a_bad_file_gets_one_line_and_exit_2(circle, tmp_path, command, make, message):
    path = tmp_path / "bad.mcap"
    if make is not None:
        make(path, circle / "run.mcap")
    extra = ["--csv", str(tmp_path / "x.csv")] if command == "export" else []
    r = host(command, str(path), *extra)
    assert r.returncode == 2
    assert message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr


def test_the_shipped_foxglove_layout_is_the_generated_one():
    assert LAYOUT_FILE.read_text(encoding="utf-8") == layout_json()


# --- replay ---------------------------------------------------------------------------------------


def test_replay_of_the_recorded_run_is_identical(circle):
    r = host("replay", str(circle / "run.mcap"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"identical: {SAMPLES_140_S:,} commands"


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A lockstep run stopped by Ctrl-C: its host read SAMPLEs it never answered."""
    tmp = tmp_path_factory.mktemp("interrupted")
    sim = Sim(tmp, "--clock", "lockstep", "--plant", "analytic", "--scenario", "circle")
    try:
        proc = host_run(sim.link, tmp / "out", "--duration", "3600")
        wait_rows(tmp / "out" / "log.csv", 2.0, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        sim.close()
    assert proc.returncode == 130, err
    return tmp / "out"


def test_replay_of_a_run_stopped_by_ctrl_c_stops_where_its_commands_stop(interrupted):
    r = host("replay", str(interrupted / "run.mcap"))
    assert r.returncode == 0, r.stdout + r.stderr
    _, motor_frames = recorded_outcome_and_motor_frames(interrupted / "run.mcap")
    # the log may lack the last command's row: the Ctrl-C can come between the two
    assert r.stdout.strip() == f"identical: {motor_frames.count('Pwm'):,} commands"


def test_a_what_if_replay_with_a_changed_gain_exits_0_and_shows_the_first_affected_sample(circle, tmp_path):
    config = (REPO / "config" / "controller.toml").read_text().replace("kv = 15.0", "kv = 30.0")
    assert "kv = 30.0" in config
    (tmp_path / "kv30.toml").write_text(config)
    r = host(
        "replay",
        str(circle / "run.mcap"),
        "--config",
        str(tmp_path / "kv30.toml"),
        "--out",
        str(tmp_path / "kv30"),
    )
    assert r.returncode == 0, r.stderr  # a what-if question, not a failed regression check
    # The first affected sample, found here without the replay: the host's session with the new
    # gain, stepped on the logged counts, until a duty differs from the logged one.
    info = json.loads((circle / "summary.json").read_text())["link"]["info"]
    settings, robot, circle_toml = (
        load_settings(tmp_path / "kv30.toml"),
        load_robot(),
        load_scenario("circle"),
    )
    session = ControlSession(
        make_controller("proposed", robot, settings),
        robot,
        circle_toml.reference,
        circle_toml.robot_initial_pose.as_tuple(),
        info["encoder_cpr"],
        info["pwm_max"],
    )
    rows = read_log(circle / "log.csv")
    for k, row in enumerate(rows):
        ticks = row["tick"] - rows[k - 1]["tick"] if k else 1
        step = session.step(int(row["count_r"]), int(row["count_l"]), ticks * settings.loop.period_s)
        if (step.duty_r, step.duty_l) != (row["duty_r"], row["duty_l"]):
            break
    else:
        raise AssertionError("kv = 30 changed no duty")
    seq = int(row["seq"])
    lines = r.stdout.splitlines()
    assert (
        f"first difference at t = {row['t']:.3f} s (command {k + 1:,} of {SAMPLES_140_S:,}): "
        f"recorded PWM seq {seq} duty_r {int(row['duty_r'])} duty_l {int(row['duty_l'])}, "
        f"replayed seq {seq} duty_r {step.duty_r} duty_l {step.duty_l}"
    ) in lines
    assert any(line.startswith("what-if, proposed: ") and "commands differ" in line for line in lines)
    assert any(line.startswith("largest duty difference: ") for line in lines)
    assert len(read_log(tmp_path / "kv30" / "log.csv")) == SAMPLES_140_S


def test_a_what_if_replay_with_another_controller_writes_its_log_outside_the_recording(circle, tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "host", "replay", str(circle / "run.mcap"), "--controller", "pi"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and "first difference at t = " in r.stdout, r.stderr
    rows = read_log(tmp_path / "runs" / f"replay-{circle.resolve().name}-pi" / "log.csv")
    assert len(rows) == SAMPLES_140_S and "xi_r" in rows[0] and "U1" not in rows[0]
    assert not (circle / "replay-pi").exists()


def _chunked_file(spill: bool, fast: bool = False, chunk_size: int = 1 << 20) -> tuple[bytes, int]:
    """An MCAP file of 200 chunks or more, written by mcap's Writer as it is or with its chunk
    indexes spilled to a temporary file, its messages added by the Writer or by FastMessages;
    (its bytes, the length of the writer's index list)."""
    out = io.BytesIO()
    writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=chunk_size)
    spilled = spill_chunk_indexes(writer) if spill else None
    add_message = FastMessages(writer).add if fast else writer.add_message
    writer.start(profile="", library="test")
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channels = [writer.register_channel(f"/c{i}", "json", schema) for i in range(5)]
    for k in range(1000):
        t_ns = (k * 7919) % 1000 * 1000  # out of order, so that the start and end times matter
        add_message(channels[k % 5], t_ns, b'{"k": %d}' % k, k * 1000, k)
        if k % 5 == 4:
            writer.flush()
    held = len(spilled) if spilled is not None else len(writer._Writer__chunk_indices)
    writer.finish()
    if spilled is not None:
        spilled.close()
    return out.getvalue(), held


def test_spilled_chunk_indexes_give_the_same_file_byte_for_byte():
    plain, chunks = _chunked_file(spill=False)
    spilled, spilled_chunks = _chunked_file(spill=True)
    assert chunks == spilled_chunks == 200
    assert spilled == plain
    reader = make_reader(io.BytesIO(spilled))
    assert len(reader.get_summary().chunk_indexes) == 200
    assert sum(1 for _ in reader.iter_messages()) == 1000


@pytest.mark.parametrize("chunk_size", [1 << 20, 100])  # 100 B: chunks also closed by their size
def test_fast_messages_give_the_same_file_byte_for_byte(chunk_size):
    plain, _ = _chunked_file(spill=True, chunk_size=chunk_size)
    fast, _ = _chunked_file(spill=True, fast=True, chunk_size=chunk_size)
    assert fast == plain
    assert sum(1 for _ in make_reader(io.BytesIO(fast)).iter_messages()) == 1000


def test_a_what_if_summary_says_1_step_not_1_steps(capsys):
    _summarise([p.Pwm(1, 10, 10)], [p.Pwm(1, 11, 10)], [{"t": 0.0}], 0, "pi")
    assert "largest duty difference: 1 step at t = 0.000 s (command 1)" in capsys.readouterr().out
