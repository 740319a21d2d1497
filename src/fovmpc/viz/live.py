"""A live view of a hil run in Foxglove: ``fovmpc hil --foxglove [HOST:PORT]``.

:class:`LiveView` starts foxglove-sdk's WebSocket server (the Foxglove WebSocket protocol, subprotocol
``foxglove.sdk.v1`` in foxglove-sdk 0.30; 127.0.0.1:8765 unless told otherwise) and is handed every message of
the bus as ``fovmpc hil`` records it: each ``FOVMPC_*`` channel goes out on the topic of the same name, as the JSON
message with the JSON schema of ``fovmpc export --mcap`` (:func:`~fovmpc.viz.export.json_schema_of_lcm`,
:func:`~fovmpc.viz.export.lcm_json`), log time = the receive time in ns of the host's monotonic clock. Open
Foxglove, connect to ``ws://HOST:PORT`` and plot ``FOVMPC_TRUTH.position``, ``FOVMPC_TELEMETRY.barrier``, …
while the vehicle flies.

A view never slows the run down by much: each channel is forwarded at most ``max_rate_hz`` times a second (a
flood of fixes is not re-published), an undecodable message is skipped and counted, and a client that does not
keep up loses its oldest messages (the server's per-client backlog).
"""

from __future__ import annotations

import time
from typing import Any

from ..lazy import optional_import
from ..realtime import messages as msgs
from .export import json_schema_of_lcm, lcm_json

__all__ = ["DEFAULT_ADDRESS", "LiveView", "is_loopback", "parse_address"]

DEFAULT_ADDRESS = "127.0.0.1:8765"
"""Where ``--foxglove`` listens when given no address."""


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``, on 127.0.0.1) → ``(host, port)``.

    Raises
    ------
    ValueError
        One line naming ``--foxglove`` and the value.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"--foxglove must be HOST:PORT, got {text!r}")
    host, sep, port_text = text.strip().rpartition(":")
    if not sep:
        host, port_text = "127.0.0.1", text.strip()
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"--foxglove: the port of {text!r} must be an integer, got {port_text!r}") from None
    if not 0 <= port < 65536:
        raise ValueError(f"--foxglove: the port of {text!r} must be in 0..65535, got {port}")
    if not host:
        raise ValueError(f"--foxglove: {text!r} has no host")
    if ":" in host and not (host.startswith("[") and host.endswith("]")):
        raise ValueError(f"--foxglove: an IPv6 host goes in brackets, [HOST]:PORT, got {text!r}")
    return host, port


def is_loopback(host: str) -> bool:
    """Whether ``host`` (as :func:`parse_address` returns it) names this machine's loopback interface only."""
    import ipaddress

    name = host.strip("[]")
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


class LiveView:
    """The WebSocket server and one channel per bus channel; call it with ``(channel, data)``.

    Parameters
    ----------
    host : str
        Address to listen on (default the loopback address; anything else shows the run to the network).
    port : int
        0: a free one (:attr:`port` says which).
    max_rate_hz : float
        Messages per second forwarded per channel, at most.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, max_rate_hz: float = 100.0) -> None:
        foxglove = optional_import("foxglove", "viz", "fovmpc hil --foxglove")

        if not max_rate_hz > 0:
            raise ValueError(f"LiveView.max_rate_hz must be positive, got {max_rate_hz!r}")
        self._min_gap_ns = int(1e9 / max_rate_hz)
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name="fovmpc hil", host=host, port=port, context=self.context)
        self.host = host
        self.port = int(self.server.port)
        self.channels: dict[str, Any] = {}
        for channel, cls in msgs.CHANNEL_TYPES.items():
            schema = foxglove.Schema(name=f"fovmpc_lcm.{cls.__name__}", encoding="jsonschema",
                                     data=json_schema_of_lcm(cls))
            self.channels[channel] = foxglove.Channel(channel, schema=schema, message_encoding="json",
                                                      context=self.context)
        self._last: dict[str, int] = {}
        self.sent = 0
        self.skipped = 0
        """Messages not forwarded: undecodable, or within ``1 / max_rate_hz`` of the last one of their channel."""

    @property
    def url(self) -> str:
        """``ws://HOST:PORT``."""
        return f"ws://{self.host}:{self.port}"

    def __call__(self, channel: str, data: bytes) -> None:
        """Forward one bus message (an LCM callback's arguments)."""
        ch = self.channels.get(channel)
        if ch is None:
            return
        now = time.monotonic_ns()
        if now - self._last.get(channel, -self._min_gap_ns) < self._min_gap_ns:
            self.skipped += 1
            return
        try:
            msg = msgs.decode(channel, data)
        except msgs.DECODE_ERRORS:
            self.skipped += 1
            return
        self._last[channel] = now
        ch.log(lcm_json(msg), log_time=now)
        self.sent += 1

    def close(self) -> None:
        """Stop the server (idempotent)."""
        server, self.server = self.server, None
        if server is not None:
            server.stop()
