"""The camera node (``fovmpc node camera``): rendered frames from the simulator's triggers, or a video source.

The lockstep run is speed-independent (the simulator waits for the camera's answer to each trigger) and gives
``fovmpc run``'s record bit for bit; the real-time run uses the linear plant (cheap enough to keep pace on a
loaded machine) and asserts only what the pace cannot change. The video tests write their file with
``cv2.VideoWriter`` from frames the scenario's own camera renders.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("lcm")
cv2 = pytest.importorskip("cv2")

from fovmpc.realtime import messages as msgs  # noqa: E402
from fovmpc.realtime.broker import BrokerService  # noqa: E402
from fovmpc.realtime.camera_node import CameraNode, camera_sensor, parse_source  # noqa: E402
from fovmpc.realtime.fovmpc_lcm import camera_frame_t  # noqa: E402
from fovmpc.realtime.hil import _child_env  # noqa: E402
from fovmpc.realtime.lockstep import sim_utime  # noqa: E402
from fovmpc.realtime.signing import Signer, new_key  # noqa: E402
from fovmpc.realtime.transport import Bus  # noqa: E402
from fovmpc.runs.log import RunLog  # noqa: E402
from fovmpc.runs.loop import run_scenario  # noqa: E402
from fovmpc.runs.scenario import SCENARIO_DIR, load_scenario  # noqa: E402
from fovmpc.vehicle.base import VehicleState  # noqa: E402

TIMING = {"solve_time_s", "vision_time_s"}  # wall times: the fields two runs cannot share


def lab_linear(tmp_path: Path, duration: float = 1.0, name: str = "lab_vision.toml") -> Path:
    """``lab_vision.toml`` (640x480 camera, 0.15 m tag, 60 Hz; or ``name``) on the linear plant, without its
    pushes, ``duration`` s."""
    text = (SCENARIO_DIR / name).read_text()
    text = text.split("[[pushes]]")[0]
    text = re.sub(r'^plant = "rotorpy".*$', 'plant = "linear"', text, flags=re.M)
    text = re.sub(r"^duration = .*$", f"duration = {duration!r}", text, flags=re.M)
    path = tmp_path / f"linear_{name}"
    path.write_text(text)
    return path


def _fovmpc(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "fovmpc", *args], capture_output=True, text=True, timeout=timeout,
                          env=_child_env())


def assert_same_record(got: RunLog, want: RunLog) -> None:
    """Every array of the two records equal to the last bit (NaN where NaN), but the wall times."""
    for f in dataclasses.fields(RunLog):
        if f.name in TIMING or f.name == "info":
            continue
        a, b = getattr(got, f.name), getattr(want, f.name)
        assert (a is None) == (b is None), f.name
        if a is None:
            continue
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape and a.dtype == b.dtype, f.name
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{f.name} differs"


# ------------------------------------------------------------------------------------ through fovmpc hil


def test_lockstep_hil_with_the_camera_node_is_fovmpc_runs_record(tmp_path: Path) -> None:
    sc_path = lab_linear(tmp_path, 1.0)
    out = tmp_path / "hil"
    proc = _fovmpc("hil", "--clock", "lockstep", "--scenario", str(sc_path), "--out", str(out), "--camera-jpeg")
    assert proc.returncode == 0, proc.stderr + proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    cam = summary["realtime"]["camera"]
    assert cam["frames"] == 60 and cam["fixes"] == 60  # 1 s at 60 Hz, the tag always in view
    assert cam["bad_frames"] == 0 and cam["bad_inputs"] == 0 and cam["refused"] == {}
    assert cam["jpeg_frames"] == 60 and cam["exit_status"] == 0
    assert summary["realtime"]["fixes_used"] >= 55  # the fixes reached the controller in the ticks
    assert "stopped (frames=60, fixes=60" in (out / "camera.log").read_text()
    got = RunLog.load(out / "run.npz")
    assert np.isfinite(got.estimate_position).all() and np.isfinite(got.command).all()
    want = run_scenario(load_scenario(sc_path), None)
    assert int(want.vision_fixes.sum()) == 60
    assert_same_record(got, want)  # the camera node's frames are fovmpc run's, to the bit

    mcap = tmp_path / "hil.mcap"
    proc = _fovmpc("export", str(out / "hil.lcmlog"), "--mcap", str(mcap))
    assert proc.returncode == 0, proc.stderr
    from mcap.reader import make_reader

    with open(mcap, "rb") as fh:
        reader = make_reader(fh)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        by_topic = {c.topic: (s.schemas[c.schema_id].name, s.statistics.channel_message_counts[cid])
                    for cid, c in s.channels.items()}
        assert by_topic["/fovmpc/camera/image"] == ("foxglove.CompressedImage", 60)
        assert by_topic["/fovmpc/camera/annotations"] == ("foxglove.ImageAnnotations", 60)
        for _, channel, message in reader.iter_messages(topics=["/fovmpc/camera/image"]):
            assert b"\xff\xd8\xff" in message.data and b"jpeg" in message.data  # a JPEG, said to be one
            break


def test_realtime_hil_with_the_camera_node_feeds_the_controller(tmp_path: Path) -> None:
    sc_path = lab_linear(tmp_path, 2.0)
    out = tmp_path / "hil"
    proc = _fovmpc("hil", "--scenario", str(sc_path), "--out", str(out))
    assert proc.returncode == 0, proc.stderr + proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    cam = summary["realtime"]["camera"]
    assert cam["frames"] >= 30 and cam["fixes"] == cam["frames"]  # whatever the pace: every frame taken has the tag
    assert cam["bad_frames"] == 0 and cam["refused"] == {} and cam["jpeg_frames"] == 0 and cam["exit_status"] == 0
    assert summary["realtime"]["fixes_used"] >= 20  # camera fixes, stamped at capture, consumed by the controller
    assert summary["realtime"]["rejected"]["hil"] == {}
    log = RunLog.load(out / "run.npz")
    assert np.isfinite(log.estimate_position).all() and np.isfinite(log.command).all()
    assert summary["violation_steps"] == 0 and summary["safe_mode_steps"] == 0


def test_lockstep_with_the_camera_on_a_driving_robot_is_fovmpc_runs_record(tmp_path: Path) -> None:
    """``robot_figure8_vision.toml`` (the paper camera on the robot driving a figure eight): camera-frame fixes,
    the robot's pose and motion in the trigger; the record is still ``fovmpc run``'s to the bit."""
    sc_path = lab_linear(tmp_path, 1.0, "robot_figure8_vision.toml")
    out = tmp_path / "hil"
    proc = _fovmpc("hil", "--clock", "lockstep", "--scenario", str(sc_path), "--out", str(out))
    assert proc.returncode == 0, proc.stderr + proc.stdout
    cam = json.loads((out / "summary.json").read_text())["realtime"]["camera"]
    assert cam["frames"] == 30 and cam["fixes"] == 30 and cam["bad_inputs"] == 0
    want = run_scenario(load_scenario(sc_path), None)
    assert want.robot_position is not None and int(want.vision_fixes.sum()) == 30
    assert_same_record(RunLog.load(out / "run.npz"), want)


# ------------------------------------------------------------------------------------ a video source


def _write_video(path: Path, frames: list[np.ndarray], fps: float = 60.0) -> None:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), False)
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()


def _rendered(sc_path: Path, n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``n`` frames of the vehicle on a small circle 3 m above the camera, and its true centres."""
    sensor = camera_sensor(load_scenario(sc_path))
    frames, truth = [], []
    for k in range(n):
        p = np.array([0.2 * math.cos(0.3 * k), 0.1 * math.sin(0.3 * k), 3.0])
        frames.append(sensor.shoot(k / 60.0, p, np.zeros(3), np.eye(3)).image)
        truth.append(p)
    return frames, truth


class _Listener:
    def __init__(self, bus: Bus) -> None:
        self.fixes: list[msgs.position_fix_t] = []
        self.frames: list[camera_frame_t] = []
        bus.subscribe(msgs.CHANNEL_POSITION, lambda ch, d: self.fixes.append(msgs.decode(ch, d)))
        bus.subscribe(msgs.CHANNEL_CAMERA, lambda ch, d: self.frames.append(msgs.decode(ch, d)))


def _camera(url: str, sc_path: Path, source: Path, log: Path, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "fovmpc", "node", "camera", "--lcm", url, "--scenario",
                             str(sc_path), "--source", str(source), *extra],
                            stdout=subprocess.DEVNULL, stderr=open(log, "wb"), env=_child_env())


def _pump_until(bus: Bus, done: Any, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not done():
        bus.pump(0.05)


def _stop(proc: subprocess.Popen[bytes]) -> int:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGINT)
    try:
        return proc.wait(10)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        raise


@pytest.fixture
def bus(tmp_path: Path) -> Any:
    service = BrokerService(None, log_path=tmp_path / "broker.log", env=_child_env()).start()
    b = Bus(service.url)
    try:
        yield b
    finally:
        b.close()
        service.stop()


def test_a_video_file_gives_fixes_garbage_frames_none(tmp_path: Path, bus: Bus) -> None:
    sc_path = lab_linear(tmp_path)
    frames, truth = _rendered(sc_path, 12)
    rng = np.random.default_rng(7)
    noise = [rng.integers(0, 256, frames[0].shape, dtype=np.uint8) for _ in range(3)]  # corrupted frames
    black = [np.zeros_like(frames[0])]
    video = tmp_path / "flight.avi"
    _write_video(video, frames[:6] + noise + black + frames[6:])
    listener = _Listener(bus)
    proc = _camera(bus.url, sc_path, video, tmp_path / "camera.log", "--jpeg", "--fps", "30")
    try:
        _pump_until(bus, lambda: proc.poll() is not None, 60.0)  # a file ends at its last frame
        bus.pump(0.2)
    finally:
        status = _stop(proc)
    assert status == 0, (tmp_path / "camera.log").read_text()
    frames_seen = [f for f in listener.frames if f.frame >= 0]
    assert len(frames_seen) == 16 and all(f.jpeg_size > 0 for f in frames_seen)
    detected = [f.detected for f in frames_seen]
    assert detected == [True] * 6 + [False] * 4 + [True] * 6
    assert len(listener.fixes) == 12
    for fix, p in zip(listener.fixes, truth):
        assert all(math.isfinite(v) for v in (*fix.position, *fix.covariance)) and fix.has_covariance
        assert np.linalg.norm(np.array(fix.position) - p) < 0.05  # m, at 3 m through an MJPG round trip
        assert msgs.check_message(msgs.CHANNEL_POSITION, fix) is None
    line = (tmp_path / "camera.log").read_text()
    assert "frames=16, fixes=12, published_fixes=12, bad_frames=0" in line


def test_frames_of_the_wrong_size_are_counted_not_fatal(tmp_path: Path, bus: Bus) -> None:
    sc_path = lab_linear(tmp_path)
    small = [np.full((240, 320), 128, np.uint8) for _ in range(5)]
    video = tmp_path / "small.avi"
    _write_video(video, small)
    listener = _Listener(bus)
    proc = _camera(bus.url, sc_path, video, tmp_path / "camera.log", "--fps", "50")
    try:
        _pump_until(bus, lambda: proc.poll() is not None, 60.0)
        bus.pump(0.2)
    finally:
        status = _stop(proc)
    assert status == 0
    assert listener.fixes == []
    assert [f.bad_frames for f in listener.frames if f.frame >= 0] == [1, 2, 3, 4, 5]
    assert "frames=5, fixes=0, published_fixes=0, bad_frames=5" in (tmp_path / "camera.log").read_text()


def test_an_unreadable_source_is_counted_and_the_node_stops_by_its_pid(tmp_path: Path, bus: Bus) -> None:
    sc_path = lab_linear(tmp_path)
    video = tmp_path / "garbage.avi"
    video.write_bytes(bytes(np.random.default_rng(1).integers(0, 256, 20_000, dtype=np.uint8)))
    listener = _Listener(bus)
    proc = _camera(bus.url, sc_path, video, tmp_path / "camera.log")
    try:
        _pump_until(bus, lambda: bool(listener.frames), 60.0)  # its announcement: it is up
        assert listener.frames and listener.frames[0].frame == -1
        time.sleep(1.5)  # it tries the source again after 1 s
        assert proc.poll() is None  # still running
    finally:
        status = _stop(proc)
    assert status == 0
    m = re.search(r"source_errors=(\d+)", (tmp_path / "camera.log").read_text())
    assert m is not None and int(m.group(1)) >= 2
    assert listener.fixes == []


# ------------------------------------------------------------------------------------ in process


class _TriggerBus(Bus):
    """A ``memq://`` bus shared by the node and this test: each pump publishes the next queued message first (in
    the node's own thread), and keeps the node's answers."""

    def __init__(self, queue: list[tuple[str, bytes]]) -> None:
        super().__init__("memq://")
        self.queue = queue
        self.answers: list[bytes] = []
        self.subscribe(msgs.CHANNEL_CAMERA, lambda ch, d: self.answers.append(d))

    def pump(self, timeout_s: float, max_batch: int = 64, until_ns: int | None = None) -> int:
        if self.queue:
            self.publish(*self.queue.pop(0))
        return super().pump(min(timeout_s, 0.002), max_batch, until_ns)


def _state(t: float, p: tuple[float, float, float]) -> VehicleState:
    return VehicleState(time=t, position=np.array(p), velocity=np.zeros(3), acceleration=np.zeros(3),
                        rotation=np.eye(3), angular_rate=np.zeros(3))


def test_lockstep_answers_each_trigger_once_and_refuses_bad_ones(tmp_path: Path) -> None:
    sc = load_scenario(lab_linear(tmp_path))
    key = new_key()
    sim = Signer(key, 5)
    trig = msgs.trigger_to_lcm(0, sim_utime(0.0), _state(0.0, (0.1, -0.05, 3.0)), None)
    good = sim.sign(msgs.CHANNEL_CAMERA_TRIGGER, trig)
    resent = sim.sign(msgs.CHANNEL_CAMERA_TRIGGER, trig)  # signed anew, as the simulator resends
    nan = msgs.trigger_to_lcm(1, sim_utime(1 / 60), _state(1 / 60, (0.1, -0.05, 3.0)), None)
    nan.position = [math.nan, 0.0, 3.0]
    unsigned = msgs.trigger_to_lcm(2, sim_utime(2 / 60), _state(2 / 60, (0.1, -0.05, 3.0)), None)
    odd = msgs.trigger_to_lcm(3, sim_utime(3 / 60), _state(3 / 60, (0.0, 0.0, 0.0)), None)
    odd.rotation = [0.0] * 9  # the vehicle in the lens, no attitude: rendered, nothing found, answered
    queue = [(msgs.CHANNEL_CAMERA_TRIGGER, good), (msgs.CHANNEL_CAMERA_TRIGGER, resent),
             (msgs.CHANNEL_CAMERA_TRIGGER, good),  # a replay
             (msgs.CHANNEL_CAMERA_TRIGGER, sim.sign(msgs.CHANNEL_CAMERA_TRIGGER, nan)),
             (msgs.CHANNEL_CAMERA_TRIGGER, unsigned.encode()), (msgs.CHANNEL_CAMERA_TRIGGER, b"junk"),
             (msgs.CHANNEL_CAMERA_TRIGGER, sim.sign(msgs.CHANNEL_CAMERA_TRIGGER, odd))]
    bus = _TriggerBus(queue)
    node = CameraNode("memq://", sc, key=key, clock="lockstep")
    stats = node.run(lambda: not bus.queue, duration_s=30.0, bus=bus)
    while bus.pump(0.0):  # the answers published after the node's last pump
        pass
    answers = [msgs.decode(msgs.CHANNEL_CAMERA, a) for a in bus.answers]
    frames = [a for a in answers if a.frame >= 0]
    assert stats.frames == 2 and stats.fixes == 1  # the good trigger rendered once, and the odd one
    assert len(frames) == 3 and bus.answers[-2] == bus.answers[-3]  # the resend got the same answer, unrendered
    assert frames[2].utime == sim_utime(3 / 60) and not frames[2].detected and msgs.fix_from_frame(frames[2]) is None
    assert frames[0].utime == sim_utime(0.0) and frames[0].detected
    want = camera_sensor(sc).shoot(0.0, np.array([0.1, -0.05, 3.0]), np.zeros(3), np.eye(3)).fix
    assert want is not None and list(frames[0].position) == [float(v) for v in want.position]  # the offline frame
    assert stats.bad_inputs == 4
    assert node.inbox.rejections.as_dict()[msgs.CHANNEL_CAMERA_TRIGGER] == {"decode": 1, "non-finite": 1,
                                                                          "replayed": 1, "unsigned": 1}


def test_a_frame_message_with_nan_or_a_bad_jpeg_length_is_refused() -> None:
    ok = camera_frame_t()
    ok.utime, ok.frame, ok.width, ok.height = 10, 0, 640, 480
    ok.signature = bytes(6)
    assert msgs.check_message(msgs.CHANNEL_CAMERA, ok) is None
    bad = msgs.decode(msgs.CHANNEL_CAMERA, ok.encode())
    bad.detected, bad.position, bad.covariance = True, [math.nan, 0.0, 1.0], [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    assert msgs.check_message(msgs.CHANNEL_CAMERA, bad) == "non-finite"
    bad = msgs.decode(msgs.CHANNEL_CAMERA, ok.encode())
    bad.jpeg_size = 5
    assert msgs.check_message(msgs.CHANNEL_CAMERA, bad) == "range"
    assert msgs.fix_from_frame(ok) is None


def test_the_source_and_the_clock_are_checked(tmp_path: Path) -> None:
    assert parse_source("render") == "render" and parse_source("2") == 2
    with pytest.raises(ValueError, match="--source: no such video file"):
        parse_source(str(tmp_path / "none.avi"))
    with pytest.raises(ValueError, match="device index"):
        parse_source("-1")
    sc = load_scenario(lab_linear(tmp_path))
    with pytest.raises(ValueError, match="lockstep renders"):
        CameraNode("memq://", sc, source=0, clock="lockstep")
    with pytest.raises(ValueError, match=r"no \[camera\] table"):
        CameraNode("memq://", load_scenario(SCENARIO_DIR / "hil_linear.toml"))
