"""What recording (run.mcap) and the live view cost the loop: `host run` in real time over the pty
on the paper's circle, without recording (--no-record), recording (the default), and recording
with the live view on and a Foxglove WebSocket client on this machine subscribed to every channel.
The runs are interleaved, round by round, so that a drift of the machine's load hits all three."""

from __future__ import annotations

import json
import socket
import statistics
import threading
import time

from stack import host_run
from websockets.exceptions import WebSocketException
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
CONFIGS = ("no_record", "record", "record_live")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Watcher(threading.Thread):
    """A client that connects as soon as the server is up, subscribes to every channel it
    advertises and reads until the server goes; counts the messages."""

    def __init__(self, port: int, give_up_s: float) -> None:
        super().__init__(daemon=True)
        self.url, self.give_up_s, self.messages = f"ws://127.0.0.1:{port}", give_up_s, 0

    def run(self) -> None:
        end = time.monotonic() + self.give_up_s
        while time.monotonic() < end:
            try:
                with connect(self.url, subprotocols=SUBPROTOCOLS, open_timeout=1) as ws:
                    self._watch(ws)
                return
            except (OSError, WebSocketException):
                time.sleep(0.05)

    def _watch(self, ws) -> None:
        subscribed = 0
        for data in ws:
            if isinstance(data, bytes):
                self.messages += 1
                continue
            message = json.loads(data)
            if message["op"] == "advertise":
                subs = [
                    {"id": subscribed + i, "channelId": c["id"]} for i, c in enumerate(message["channels"])
                ]
                subscribed += len(subs)
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def one_run(config: str, seconds: float) -> dict[str, object]:
    if config == "no_record":
        return host_run("realtime", "analytic", seconds, host_args=("--no-record",))
    if config == "record":
        return host_run("realtime", "analytic", seconds)
    port = free_port()
    watcher = Watcher(port, seconds + 60)
    watcher.start()
    got = host_run("realtime", "analytic", seconds, host_args=("--live", f"127.0.0.1:{port}"))
    watcher.join(timeout=10)
    return got | {"live_messages": watcher.messages}


def latency_cost(seconds: float, rounds: int, log=print) -> dict[str, object]:
    """The response latency's p50 and p99 (ms) in each configuration (median over the rounds), and
    what recording and recording + live add to the p99."""
    runs: dict[str, list[dict]] = {c: [] for c in CONFIGS}
    for k in range(rounds):
        for config in CONFIGS:
            got = one_run(config, seconds)
            runs[config].append(got)
            extra = f", {got['live_messages']:,} messages to the client" if "live_messages" in got else ""
            log(
                f"    round {k + 1} {config:12s} latency p50 {got['latency_ms']['p50']:.3f} p99 "
                f"{got['latency_ms']['p99']:.3f} ms, late commands {got['late_commands']}{extra}"
            )
    out: dict[str, object] = {"seconds": seconds, "rounds": rounds}
    for config in CONFIGS:
        out[config] = {
            q: statistics.median(r["latency_ms"][q] for r in runs[config]) for q in ("p50", "p99", "max")
        }
    base = out["no_record"]["p99"]
    out["p99_added_ms"] = {c: out[c]["p99"] - base for c in CONFIGS[1:]}
    out["live_messages"] = [r["live_messages"] for r in runs["record_live"]]
    return out
