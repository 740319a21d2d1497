"""A live view of a hil run in Foxglove: ``fovmpc hil --foxglove [HOST:PORT]``.

:class:`LiveView` starts foxglove-sdk's WebSocket server (the Foxglove WebSocket protocol, subprotocol
``foxglove.sdk.v1`` in foxglove-sdk 0.30; 127.0.0.1:8765 unless told otherwise) and is handed every message of
the bus as ``fovmpc hil`` records it: each ``FOVMPC_*`` channel goes out on the topic of the same name, as the JSON
message with the JSON schema of ``fovmpc export --mcap`` (:func:`~fovmpc.viz.export.json_schema_of_lcm`,
:func:`~fovmpc.viz.export.lcm_json`), log time = the receive time in ns of the host's monotonic clock. Open
Foxglove, connect to ``ws://HOST:PORT`` and plot ``FOVMPC_TRUTH.position``, ``FOVMPC_TELEMETRY.barrier``, …
while the vehicle flies.

It also streams the scene of ``fovmpc export --mcap``, built by the export's own functions: ``/fovmpc/view``
(``fovmpc.View``, JSON: margin, barrier, status, flags, positions) and ``/fovmpc/scene``
(``foxglove.SceneUpdate``, protobuf: the field-of-view pyramid at the camera's pose, the quadrotor, its trail,
the robot, the estimate), at most ``scene_rate_hz`` times a second, each the newest controller tick whose next
truth has arrived (its margin is that of the state the command flew to, as in the export: the tick before the
newest), of a :class:`~fovmpc.viz.view.RunView` made of the last :data:`WINDOW_S` s of the bus (the truth, fixes,
telemetry and controller configuration kept; :func:`~fovmpc.viz.lcmlog.view_from_recording`, the hil log → run
log conversion of the export), its ``time`` counted from the first tick the view saw (the export counts from
the log's first). So each sample equals the export's of the same tick. Both are stamped with the receive time, as
the bus channels are; docs/foxglove_layout.json shows them. The camera node's frames (``FOVMPC_CAMERA``, with
``fovmpc hil --camera-jpeg``) go out as the export writes them: ``/fovmpc/camera/image``
(``foxglove.CompressedImage``) and ``/fovmpc/camera/annotations`` (``foxglove.ImageAnnotations``), the JSON
message without its JPEG bytes.

A view never slows the run down by much: each channel is forwarded at most ``max_rate_hz`` times a second (a
flood of fixes is not re-published), the scene's inputs are decoded at most :data:`SCENE_INPUT_HZ` times a second
per channel and kept in bounded windows, an undecodable message is skipped and counted, a window the scene cannot
be made of (no telemetry or truth yet) sends none, and a client that does not keep up loses its oldest messages
(the server's per-client backlog).
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from typing import Any

import numpy as np

from ..controller import ControllerConfig
from ..lazy import optional_import
from ..realtime import messages as msgs
from ..realtime.logs import Recording
from ..realtime.settings import controller_config_from_text
from .export import (TOPIC_CAMERA_ANNOTATIONS, TOPIC_CAMERA_IMAGE, TOPIC_SCENE, TOPIC_VIEW, camera_annotations,
                     camera_image, foxglove_schema, json_schema_of_lcm, lcm_json, scene_schema, scene_update, timestamp,
                     view_columns)
from .lcmlog import view_from_recording

__all__ = ["DEFAULT_ADDRESS", "SCENE_INPUT_HZ", "WINDOW_S", "LiveView", "is_loopback", "parse_address"]

WINDOW_S = 2.0
"""s of the bus the live scene is made of (the export's trail is 2 s long)."""
SCENE_INPUT_HZ = 1000.0
"""Messages per second per channel decoded for the scene, at most (a tick is 10 ms: ten times the need)."""
_SCENE_CHANNELS = (msgs.CHANNEL_TELEMETRY, msgs.CHANNEL_TRUTH, msgs.CHANNEL_POSITION, msgs.CHANNEL_CONFIG)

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
    scene_rate_hz : float
        ``/fovmpc/view`` and ``/fovmpc/scene`` messages per second, at most (each makes a view of the window).
    period_s : float
        s, the controller's period (sizes the window: :data:`WINDOW_S` of ticks).
    input_rate_hz : float
        Messages per second per channel decoded for the scene, at most (default :data:`SCENE_INPUT_HZ`).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, max_rate_hz: float = 100.0,
                 scene_rate_hz: float = 20.0, period_s: float = 0.01, input_rate_hz: float = SCENE_INPUT_HZ) -> None:
        foxglove = optional_import("foxglove", "viz", "fovmpc hil --foxglove")

        for name, v in (("max_rate_hz", max_rate_hz), ("scene_rate_hz", scene_rate_hz), ("period_s", period_s),
                        ("input_rate_hz", input_rate_hz)):
            if not (isinstance(v, (int, float)) and 0 < v < float("inf")):
                raise ValueError(f"LiveView.{name} must be a positive number, got {v!r}")
        self._min_gap_ns = int(1e9 / max_rate_hz)
        self._scene_gap_ns = int(1e9 / scene_rate_hz)
        self._input_gap_ns = int(1e9 / input_rate_hz)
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
        n = int(round(WINDOW_S / period_s)) + 4  # the trail's 2 s before the tick shown, which is not the newest
        self._window: dict[str, deque[Any]] = {ch: deque(maxlen=n) for ch in _SCENE_CHANNELS}
        self._window[msgs.CHANNEL_CONFIG] = deque(maxlen=1)
        self._last_input: dict[str, int] = {}
        self._last_scene = -self._scene_gap_ns
        self._config_cache: tuple[str, ControllerConfig] | None = None
        self._t0_utime: int | None = None  # the first tick's release seen: time 0 of /fovmpc/view
        self._scene_channels: tuple[Any, Any] | None = None
        self._camera_channels: tuple[Any, Any] | None = None
        self.scenes = 0
        """``/fovmpc/scene`` (and as many ``/fovmpc/view``) messages sent."""
        self.scene_errors = 0
        """Windows no view could be made of (e.g. truth without telemetry yet): no scene sent."""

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
        msg = self._scene_input(channel, data, now)
        if now - self._last.get(channel, -self._min_gap_ns) < self._min_gap_ns:
            self.skipped += 1
            return
        if msg is None:
            try:
                msg = msgs.decode(channel, data)
            except msgs.DECODE_ERRORS:
                self.skipped += 1
                return
        self._last[channel] = now
        if channel == msgs.CHANNEL_CAMERA:
            self._send_camera(msg, now)
            return
        ch.log(lcm_json(msg), log_time=now)
        self.sent += 1

    def _send_camera(self, frame: Any, now: int) -> None:
        """A camera frame as ``fovmpc export --mcap`` writes it: its JSON without the JPEG bytes, the image
        (when sent) and the detection's annotations."""
        fields = lcm_json(frame)
        fields["jpeg"] = []
        self.channels[msgs.CHANNEL_CAMERA].log(fields, log_time=now)
        self.sent += 1
        if frame.frame < 0:  # the node's announcement
            return
        if self._camera_channels is None:
            foxglove = optional_import("foxglove", "viz", "fovmpc hil --foxglove")
            pair = []
            for topic, (name, encoding, data) in ((TOPIC_CAMERA_IMAGE, foxglove_schema("CompressedImage")),
                                                  (TOPIC_CAMERA_ANNOTATIONS, foxglove_schema("ImageAnnotations"))):
                pair.append(foxglove.Channel(topic, schema=foxglove.Schema(name=name, encoding=encoding, data=data),
                                             message_encoding=encoding, context=self.context))
            self._camera_channels = (pair[0], pair[1])
        ch_image, ch_ann = self._camera_channels
        if frame.jpeg_size > 0:
            ch_image.log(camera_image(frame), log_time=now)
        ch_ann.log(camera_annotations(frame), log_time=now)

    # ------------------------------------------------------------------ the scene
    def _scene_input(self, channel: str, data: bytes, now: int) -> Any:
        """Keep a message the scene is made of (decoded; None if it is not one, or over the input rate); a new
        telemetry may send the scene."""
        window = self._window.get(channel)
        if window is None or now - self._last_input.get(channel, -self._input_gap_ns) < self._input_gap_ns:
            return None
        try:
            msg = msgs.decode(channel, data)
        except msgs.DECODE_ERRORS:
            return None
        self._last_input[channel] = now
        window.append(msg)
        if channel == msgs.CHANNEL_TELEMETRY and self._t0_utime is None:
            self._t0_utime = int(msg.tick_utime)
        if channel == msgs.CHANNEL_TELEMETRY and now - self._last_scene >= self._scene_gap_ns:
            self._last_scene = now
            self._send_scene(now)
        return msg

    def _config(self, rec: Recording) -> ControllerConfig:
        """The logged controller configuration, parsed once per text (the defaults until one is logged)."""
        text = rec.configs[-1].toml if rec.configs else ""
        if self._config_cache is None or self._config_cache[0] != text:
            self._config_cache = (text, controller_config_from_text(text, "logged config"))
        return self._config_cache[1]

    def _send_scene(self, now: int) -> None:
        """``/fovmpc/view`` and ``/fovmpc/scene`` of the newest tick of the window (log time ``now``)."""
        w = self._window
        tele = list(w[msgs.CHANNEL_TELEMETRY])
        newest_truth = max((int(m.utime) for m in w[msgs.CHANNEL_TRUTH]), default=None)
        shown = [i for i, m in enumerate(tele) if newest_truth is not None and m.tick_utime < newest_truth]
        if not shown:  # no tick whose next truth has arrived
            self.scene_errors += 1
            return
        tele = tele[: shown[-1] + 1]
        rec = Recording.of_messages([*w[msgs.CHANNEL_CONFIG], *w[msgs.CHANNEL_POSITION], *w[msgs.CHANNEL_TRUTH],
                                     *tele])
        try:
            view = view_from_recording(rec, "live", config=self._config(rec))
        except ValueError:
            self.scene_errors += 1
            return
        ticks = np.array([m.tick_utime for m in tele], dtype=np.int64)
        t0 = self._t0_utime if self._t0_utime is not None else int(ticks[0])
        view = dataclasses.replace(view, time=(ticks - t0) * 1e-6, origin_ns=t0 * 1000)  # as run_log counts
        cols, schema = view_columns(view)
        if self._scene_channels is None:
            foxglove = optional_import("foxglove", "viz", "fovmpc hil --foxglove")
            name, encoding, data = scene_schema()
            self._scene_channels = (
                foxglove.Channel(TOPIC_VIEW, schema=foxglove.Schema(name="fovmpc.View", encoding="jsonschema",
                                                                    data=schema),
                                 message_encoding="json", context=self.context),
                foxglove.Channel(TOPIC_SCENE, schema=foxglove.Schema(name=name, encoding=encoding, data=data),
                                 message_encoding=encoding, context=self.context),
            )
        k = view.samples - 1
        ch_view, ch_scene = self._scene_channels
        ch_view.log({n: c[k] for n, c in cols.items()}, log_time=now)
        ch_scene.log(scene_update(view, k, timestamp(now)), log_time=now)
        self.scenes += 1

    def close(self) -> None:
        """Stop the server (idempotent)."""
        server, self.server = self.server, None
        if server is not None:
            server.stop()
