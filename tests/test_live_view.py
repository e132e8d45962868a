"""`host run --live`: the run's channels over the Foxglove WebSocket protocol, to a real client
(the websockets package) on 127.0.0.1.

foxglove-sdk's server accepts the protocol under its current subprotocol name, foxglove.sdk.v1;
the client offers the older name, foxglove.websocket.v1, too (the protocol is the same)."""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys

import psutil
import pytest
from simhost import REPO, Sim
from test_host_run import finish
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 0x01  # binary opcode of Message Data: opcode, subscription id u32, log time u64, payload
RECEIVE = 100  # pose messages the client takes before it leaves, mid-run


def start_host(port: os.PathLike | str, out: os.PathLike, *args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "host", "run", "--port", str(port), "--out", str(out), *args]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def live_url(proc: subprocess.Popen) -> str:
    """The URL of the host's live view, from its first line."""
    line = proc.stdout.readline()
    assert line.startswith("live view: ws://"), (line, proc.stderr.read() if proc.poll() is not None else "")
    return line.split()[2]


def watch_pose(url: str, proc: subprocess.Popen) -> list[int]:
    """Subscribe to /pose, take RECEIVE messages, leave; their log times in ns."""
    times = []
    with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
        channels = {}
        while "/pose" not in channels:
            message = json.loads(ws.recv(timeout=10))
            if message["op"] == "advertise":
                channels.update({c["topic"]: c["id"] for c in message["channels"]})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels["/pose"]}]}))
        while len(times) < RECEIVE:
            data = ws.recv(timeout=10)
            if isinstance(data, bytes) and data[0] == MESSAGE_DATA:
                _, subscription, log_ns = struct.unpack_from("<BIQ", data)
                assert subscription == 1
                times.append(log_ns)
        assert proc.poll() is None  # the client leaves while the run goes on
    return times


def test_a_live_client_gets_the_pose_in_order_and_leaves_the_run_undisturbed(tmp_path):
    logs = {}
    for with_client in (True, False):
        folder = tmp_path / ("client" if with_client else "alone")
        folder.mkdir()
        sim = Sim(folder, "--clock", "lockstep", "--plant", "analytic", "--scenario", "circle")
        try:
            # the other run has neither recording nor live view: those two change nothing either
            options = ("--live", "127.0.0.1:0") if with_client else ("--no-record",)
            proc = start_host(sim.link, folder / "out", "--duration", "12", *options)
            if with_client:
                times = watch_pose(live_url(proc), proc)
            code, _, err = finish(proc)
        finally:
            sim.close()
        assert code == 0, err
        logs[with_client] = (folder / "out" / "log.csv").read_bytes()
    assert (tmp_path / "client" / "out" / "run.mcap").exists() and not (
        tmp_path / "alone" / "out" / "run.mcap"
    ).exists()
    assert logs[True] == logs[False]
    # in order and none missing: the run times of consecutive SAMPLEs, as in the log
    rows = logs[True].decode().splitlines()[1:]
    t_ns = [round(float(r.split(",")[6]) * 1e9) for r in rows]
    first = t_ns.index(times[0])
    assert times == t_ns[first : first + RECEIVE]


def test_the_live_view_listens_on_127_0_0_1_8765_by_default_and_nowhere_else(tmp_path):
    master, slave = os.openpty()  # a port nobody answers: the host gives up after 1 s
    try:
        proc = start_host(os.ttyname(slave), tmp_path / "out", "--live")
        try:
            assert live_url(proc) == "ws://127.0.0.1:8765"
            listening = [
                c.laddr for c in psutil.Process(proc.pid).net_connections("inet") if c.status == "LISTEN"
            ]
        finally:
            code, _, err = finish(proc, timeout_s=30)
    finally:
        os.close(master)
        os.close(slave)
    assert [(a.ip, a.port) for a in listening] == [("127.0.0.1", 8765)]
    assert code == 2 and "no answer to HELLO" in err


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("8765", "--live must be HOST:PORT"),
        ("127.0.0.1:http", "the port must be a number 0..65535"),
        ("127.0.0.1:70000", "the port must be a number 0..65535"),
        ("{busy}", "cannot listen"),
    ],
)
def test_a_bad_live_address_gets_one_line_and_exit_2(tmp_path, address, message):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        address = address.replace("{busy}", f"127.0.0.1:{busy.getsockname()[1]}")
        r = subprocess.run(
            [sys.executable, "-m", "host", "run", "--port", "/nonexistent", "--live", address],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=30,
        )
    assert r.returncode == 2
    assert message in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr
