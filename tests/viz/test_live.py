"""``fovmpc hil --foxglove``: the bus streamed live over the Foxglove WebSocket protocol (foxglove-sdk's
server), read back by a minimal WebSocket client on 127.0.0.1."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("lcm")

from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import sim_truth_t  # noqa: E402
from fovmpc.realtime.transport import free_port  # noqa: E402
from fovmpc.viz.export import json_schema_of_lcm  # noqa: E402
from fovmpc.viz.live import LiveView, is_loopback, parse_address  # noqa: E402
from tests.viz._ws import SUBPROTOCOL, FoxgloveClient  # noqa: E402


def _truth(k: int) -> bytes:
    m = sim_truth_t()
    m.utime = 1_000_000 + 10_000 * k
    m.sim_time = 0.01 * k
    m.step = k
    m.position = [0.1 * k, -0.5, 17.0]
    m.velocity = [float("nan"), 0.0, 0.0]  # NaN goes out as null
    return m.encode()


def test_a_websocket_client_receives_and_decodes_the_channels() -> None:
    view = LiveView("127.0.0.1", 0, max_rate_hz=1e6)
    try:
        client = FoxgloveClient("127.0.0.1", view.port)
        assert b" 101 " in client.response.split(b"\r\n")[0]
        assert f"sec-websocket-protocol: {SUBPROTOCOL}".encode() in client.response.lower()
        client.pump_text(lambda: msgs.CHANNEL_TRUTH in client.channels and client.server_info is not None)
        assert set(msgs.CHANNEL_TYPES) <= set(client.channels)
        ch = client.channels[msgs.CHANNEL_TRUTH]
        assert ch["encoding"] == "json" and ch["schemaName"] == "fovmpc_lcm.sim_truth_t"
        assert json.loads(ch["schema"]) == json.loads(json_schema_of_lcm(sim_truth_t))
        client.subscribe(msgs.CHANNEL_TRUTH, 7)
        time.sleep(0.3)  # the subscription reaches the server
        view(msgs.CHANNEL_TRUTH, b"not a message")  # skipped and counted, never raised
        for k in range(5):
            view(msgs.CHANNEL_TRUTH, _truth(k))
        got = client.messages(7, 5)
        assert [m["step"] for _, m in got] == [0, 1, 2, 3, 4]
        assert got[4][1]["position"] == [0.4, -0.5, 17.0] and got[4][1]["velocity"][0] is None
        assert all(a <= b for (a, _), (b, _) in zip(got, got[1:]))
        assert view.skipped == 1 and view.sent == 5
        client.close()
    finally:
        view.close()


def test_the_view_forwards_at_most_its_rate_per_channel() -> None:
    view = LiveView("127.0.0.1", 0, max_rate_hz=10.0)
    try:
        for k in range(100):  # a burst: within 0.1 s of the first, all but one are dropped
            view(msgs.CHANNEL_TRUTH, _truth(k))
        assert view.sent <= 2 and view.skipped >= 98
    finally:
        view.close()


@pytest.mark.parametrize("text, expect", [("127.0.0.1:9", ("127.0.0.1", 9)), ("8766", ("127.0.0.1", 8766)),
                                          ("localhost:0", ("localhost", 0))])
def test_parse_address(text: str, expect: tuple[str, int]) -> None:
    assert parse_address(text) == expect


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("127.8.0.1", True), ("localhost", True),
                                            ("[::1]", True), ("0.0.0.0", False), ("192.0.2.1", False),
                                            ("example.invalid", False)])
def test_is_loopback(host: str, loopback: bool) -> None:
    assert is_loopback(host) is loopback


@pytest.mark.parametrize("text", ["", "host:", "host:http", "127.0.0.1:70000", ":80", "::1", "::1:80"])
def test_parse_address_refuses_with_one_line(text: str) -> None:
    with pytest.raises(ValueError, match="--foxglove"):
        parse_address(text)


def test_hil_streams_the_run_live(tmp_path: Path) -> None:
    """``fovmpc hil --clock lockstep --foxglove 127.0.0.1:PORT``: while it runs, a client gets the truth of the
    flight, decoded, on ``FOVMPC_TRUTH``, and the export's scene on ``/fovmpc/scene`` (``foxglove.SceneUpdate``)
    and ``/fovmpc/view``, decoded: the quadrotor where the truth says, inside the pyramid."""
    pytest.importorskip("google.protobuf")
    from fovmpc.runs.scenario import SCENARIO_DIR
    from fovmpc.viz.export import TOPIC_SCENE, TOPIC_VIEW

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "fovmpc", "hil", "--clock", "lockstep", "--scenario",
                             str(SCENARIO_DIR / "hil_linear.toml"), "--duration", "3", "--out", str(tmp_path / "o"),
                             "--foxglove", f"127.0.0.1:{port}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        client = None
        end = time.monotonic() + 120
        while client is None and time.monotonic() < end and proc.poll() is None:
            try:
                # nothing may flow for a while (the controller warms up): a long read timeout on a loaded machine
                client = FoxgloveClient("127.0.0.1", port, timeout_s=120)
            except OSError:
                time.sleep(0.1)
        assert client is not None, "the live view never listened"
        client.pump_text(lambda: msgs.CHANNEL_TRUTH in client.channels, timeout_s=60)
        client.subscribe(msgs.CHANNEL_TRUTH, 1)
        got = client.messages(1, 20, timeout_s=120)
        client.pump_text(lambda: TOPIC_SCENE in client.channels and TOPIC_VIEW in client.channels, timeout_s=120)
        client.subscribe(TOPIC_SCENE, 2)
        client.subscribe(TOPIC_VIEW, 3)
        scene = client.messages_of({2: 5, 3: 5}, timeout_s=120)
        client.close()
        assert len(got) == 20
        steps = [m["step"] for _, m in got]
        assert steps == sorted(steps) and all(np.isfinite(m["position"]).all() for _, m in got)
        cls = _protobuf_class("foxglove.SceneUpdate", base64.b64decode(client.channels[TOPIC_SCENE]["schema"]))
        assert len(scene[2]) == 5 and len(scene[3]) == 5
        for (_, s), (_, v) in zip(scene[2], scene[3]):
            ents = {e.id: e for e in cls.FromString(s).entities}
            assert {"fov", "quadrotor", "robot"} <= set(ents)
            p = ents["quadrotor"].spheres[0].pose.position
            assert np.isfinite([p.x, p.y, p.z]).all() and 15.5 < p.z < 19.0  # hil_linear's pyramid
            view = json.loads(v)
            assert np.isfinite(view["true_position"]).all() and view["margin_m"] > 0
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert f"live view on ws://127.0.0.1:{port}" in stdout


def _protobuf_class(name: str, data: bytes) -> Any:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def test_the_live_view_streams_the_exports_scene(hil_log: Path) -> None:
    """Fed a hil log's messages as the bus delivers them, the view sends ``/fovmpc/view`` and ``/fovmpc/scene``
    (``foxglove.SceneUpdate``, protobuf); a WebSocket client decodes both, and each sample is the export's of
    the same tick (``fovmpc export --mcap`` of that log): the same JSON, the same scene but for its stamps."""
    pytest.importorskip("google.protobuf")
    import lcm

    from fovmpc.viz.export import TOPIC_SCENE, TOPIC_VIEW, scene_update, timestamp, view_columns
    from fovmpc.viz.lcmlog import read_events, view_from_events

    view = LiveView("127.0.0.1", 0, max_rate_hz=1e6, scene_rate_hz=1e6, input_rate_hz=1e9)
    try:
        client = FoxgloveClient("127.0.0.1", view.port)
        client.pump_text(lambda: client.server_info is not None)
        log = lcm.EventLog(str(hil_log), "r")
        events = [(ev.channel, bytes(ev.data)) for ev in log]
        log.close()
        for channel, data in events[:40]:  # the scene's channels are advertised with the first scene
            view(channel, data)
        client.pump_text(lambda: TOPIC_SCENE in client.channels and TOPIC_VIEW in client.channels)
        ch_scene, ch_view = client.channels[TOPIC_SCENE], client.channels[TOPIC_VIEW]
        assert ch_scene["encoding"] == "protobuf" and ch_scene["schemaName"] == "foxglove.SceneUpdate"
        assert ch_view["encoding"] == "json" and ch_view["schemaName"] == "fovmpc.View"
        client.subscribe(TOPIC_VIEW, 21)
        client.subscribe(TOPIC_SCENE, 22)
        time.sleep(0.3)  # the subscriptions reach the server
        sent_before = view.scenes
        for channel, data in events[40:]:
            view(channel, data)
        n = view.scenes - sent_before
        assert n >= 50, n  # a scene per tick here (no rate limit), but for the tick that has no next truth yet
        got = client.messages_of({21: n, 22: n}, timeout_s=30)
        client.close()
    finally:
        view.close()
    scene_cls = _protobuf_class("foxglove.SceneUpdate", base64.b64decode(ch_scene["schema"]))
    whole = view_from_events(read_events(hil_log))
    cols, _ = view_columns(whole)
    by_time = {round(t, 9): k for k, t in enumerate(whole.time)}
    views = [json.loads(d) for _, d in got[21]]
    scenes = [scene_cls.FromString(d) for _, d in got[22]]
    assert len(views) == len(scenes) == n
    for v, s in zip(views, scenes):
        k = by_time[round(v["time"], 9)]
        assert v == {name: c[k] for name, c in cols.items()}, k  # JSON: NaN is null on both sides
        want = scene_cls.FromString(scene_update(whole, k, timestamp(0)))
        for msg in (s, want):
            for e in msg.entities:
                e.ClearField("timestamp")
            for d in msg.deletions:
                d.ClearField("timestamp")
        assert s == want, k
        assert {e.id for e in s.entities} >= {"fov", "quadrotor", "robot"}
    assert [v["time"] for v in views] == sorted(v["time"] for v in views)


def test_the_live_view_streams_camera_frames_as_the_export_writes_them() -> None:
    """A camera node's frame (``fovmpc hil --camera-jpeg``): ``/fovmpc/camera/image`` (``foxglove.CompressedImage``,
    the JPEG's bytes) and ``/fovmpc/camera/annotations`` (``foxglove.ImageAnnotations``), both the export's
    messages; ``FOVMPC_CAMERA`` without the JPEG; the node's announcement gives no image."""
    pytest.importorskip("google.protobuf")
    from fovmpc.realtime.fovmpc_lcm import camera_frame_t
    from fovmpc.viz.export import TOPIC_CAMERA_ANNOTATIONS, TOPIC_CAMERA_IMAGE, camera_annotations, camera_image

    def frame(k: int) -> camera_frame_t:
        f = camera_frame_t()
        f.utime, f.frame, f.width, f.height = 2_000_000 + 16_667 * k, k, 64, 48
        f.detected = k >= 0
        f.corners = [10.0, 10.0, 30.0, 10.0, 30.0, 30.0, 10.0, 30.0]
        f.position = [0.1, 0.0, 3.0]
        jp = b"\xff\xd8\xff fake jpeg %d" % k if k >= 0 else b""
        f.jpeg_size, f.jpeg, f.signature = len(jp), jp, bytes(6)
        return f

    view = LiveView("127.0.0.1", 0, max_rate_hz=1e6)
    try:
        client = FoxgloveClient("127.0.0.1", view.port)
        client.pump_text(lambda: client.server_info is not None and msgs.CHANNEL_CAMERA in client.channels)
        view(msgs.CHANNEL_CAMERA, frame(-1).encode())  # the announcement: no image channel yet
        view(msgs.CHANNEL_CAMERA, frame(0).encode())  # the first frame advertises the image channels
        client.pump_text(lambda: TOPIC_CAMERA_IMAGE in client.channels and TOPIC_CAMERA_ANNOTATIONS in client.channels)
        ch_img = client.channels[TOPIC_CAMERA_IMAGE]
        assert ch_img["schemaName"] == "foxglove.CompressedImage" and ch_img["encoding"] == "protobuf"
        assert client.channels[TOPIC_CAMERA_ANNOTATIONS]["schemaName"] == "foxglove.ImageAnnotations"
        client.subscribe(TOPIC_CAMERA_IMAGE, 31)
        client.subscribe(TOPIC_CAMERA_ANNOTATIONS, 32)
        client.subscribe(msgs.CHANNEL_CAMERA, 33)
        time.sleep(0.3)
        frames = [frame(k) for k in range(1, 4)]
        for f in frames:
            view(msgs.CHANNEL_CAMERA, f.encode())
        got = client.messages_of({31: 3, 32: 3, 33: 3})
        client.close()
    finally:
        view.close()
    assert [d for _, d in got[31]] == [camera_image(f) for f in frames]
    assert [d for _, d in got[32]] == [camera_annotations(f) for f in frames]
    js = [json.loads(d) for _, d in got[33]]
    assert [j["frame"] for j in js] == [1, 2, 3] and all(j["jpeg"] == [] for j in js)
