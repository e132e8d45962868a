"""`host run --live [HOST:PORT]`: the recording's channels, served as the run goes over the Foxglove
WebSocket protocol by foxglove-sdk's server (its threads, outside the GIL, do the sending).

It listens on 127.0.0.1:8765 unless another address is given; a slow client loses its oldest
messages (the server's backlog), it never holds up the loop.
"""

from __future__ import annotations

from collections.abc import Sequence

import foxglove

from host.recording.channels import ChannelSpec

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
DEFAULT_ADDRESS = f"{DEFAULT_HOST}:{DEFAULT_PORT}"


class LiveError(Exception):
    """The live server cannot listen where asked; the message says why."""


def parse_address(text: str) -> tuple[str, int]:
    """HOST:PORT (an IPv6 host in brackets) as (host, port); ValueError saying what is wrong."""
    host, sep, port_text = text.rpartition(":")
    host = host.removeprefix("[").removesuffix("]")
    if not sep or not host:
        raise ValueError(f"--live must be HOST:PORT, e.g. {DEFAULT_ADDRESS}; got {text!r}")
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"--live: the port must be a number 0..65535 (0: any free one), got {port_text!r}")
    return host, int(port_text)


class LiveSink:
    def __init__(self, host: str, port: int, channels: Sequence[ChannelSpec], name: str) -> None:
        """Listens at once; raises LiveError when the address cannot be used."""
        self._context = foxglove.Context()
        self._channels = {
            spec.topic: foxglove.Channel(
                spec.topic,
                schema=foxglove.Schema(
                    name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
                ),
                message_encoding=spec.message_encoding,
                context=self._context,
            )
            for spec in channels
        }
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context)
        except RuntimeError as exc:  # foxglove-sdk's FoxgloveError
            raise LiveError(f"--live {host}:{port}: cannot listen: {exc}") from None
        shown = f"[{host}]" if ":" in host else host
        self.url = f"ws://{shown}:{self._server.port}"

    def write(self, topic: str, data: bytes, log_ns: int, publish_ns: int) -> None:
        self._channels[topic].log(data, log_time=log_ns)

    def flush(self, log_ns: int, publish_ns: int) -> None:
        """Nothing is held back: every message went to the server as it came."""

    def close(self) -> None:
        self._server.stop()
