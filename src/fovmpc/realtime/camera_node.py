"""The camera as an LCM node (``fovmpc node camera``): frames → detections → signed position fixes.

Two sources:

``render``
    The simulator node (``fovmpc node sim --camera-node``) sends its true state at each frame's capture
    instant on ``FOVMPC_CAMERA_TRIGGER`` (:class:`~fovmpc.realtime.fovmpc_lcm.camera_trigger_t`, at the
    ``[camera]`` rate, on the offline loop's frame grid :class:`~fovmpc.world.vision_sensor.FrameClock`; a
    hardware trigger line with the truth attached). The node renders that frame and detects the tag with the
    scenario's own :class:`~fovmpc.world.vision_sensor.VisionSensor` (same camera, tag, render options and
    seed as ``fovmpc run``'s camera: its :meth:`~fovmpc.world.vision_sensor.VisionSensor.shoot`).
a ``cv2.VideoCapture``
    A device index or a video file (``--source 0``, ``--source flight.avi``): each frame read is stamped with
    the monotonic clock at the read and searched for the tag; the planar ambiguity is resolved with the newest
    IMU attitude on the bus when there is one (a camera at the origin), else by the reprojection error.
    A file is played at its frame rate (``--fps`` overrides) and the node ends at its last frame.

Per frame the node publishes a :class:`~fovmpc.realtime.fovmpc_lcm.camera_frame_t` on ``FOVMPC_CAMERA`` (the
detection, its corners and the fix, the node's counts, and with ``--jpeg`` the frame itself as JPEG, which
``fovmpc export --mcap`` shows as ``foxglove.CompressedImage`` with ``foxglove.ImageAnnotations``), and, in
real time, the fix on ``FOVMPC_POSITION`` (:class:`~fovmpc.realtime.fovmpc_lcm.position_fix_t`, the message
the controller consumes): stamped with the frame's capture time and carrying the detector's covariance, so the
controller's delayed-fix fusion places it where it was measured. A rendered frame's fix is held until its
capture time plus the camera's ``latency`` (the offline model's delivery; a slower frame goes out when done).

In lockstep (``--clock lockstep``) the simulator waits for the camera's answer to each trigger
(:class:`fovmpc.realtime.sim_node.RemoteVision`, its :class:`~fovmpc.world.vision_sensor.VisionSensor` over the bus) and hands the fix
to the controller in the tick, ``latency`` later in simulated time, exactly as ``fovmpc run`` does; the node
publishes no fixes of its own then, and its frames are the offline run's, bit for bit.

Everything from outside (a trigger, an IMU sample, a frame) may be refused and is counted
(:class:`CameraNodeStats`); none stops the node, and a fix is published only if it passes the checks the
controller applies (:func:`fovmpc.realtime.messages.check_message`): never a NaN.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..runs.scenario import Scenario
from ..sensors.base import PositionFix
from ..vehicle.attitude import rotation_zyx
from ..vision import opencv
from ..vision.detect import TagFix
from ..vision.render import camera_frame_state
from ..world.build import vision_sensor
from ..world.vision_sensor import VisionSensor
from . import messages as msgs
from .fovmpc_lcm import camera_frame_t, camera_trigger_t, position_fix_t
from .lockstep import CLOCKS
from .signing import Signer, Verifier
from .transport import Bus

__all__ = ["JPEG_MAX_BYTES", "CameraNode", "CameraNodeStats", "camera_sensor", "frame_message", "parse_source"]

JPEG_MAX_BYTES = 900_000
"""Bytes: a JPEG larger than this is not sent (the frame message stays under the bus's 1 MiB payload)."""
ANNOUNCE_S = 1.0
"""s between the node's announcements (a ``camera_frame_t`` with ``frame = -1``) until its first trigger."""
REOPEN_S = 1.0
"""s between attempts to open a video source that could not be opened."""


@dataclass(frozen=True)
class CameraNodeStats:
    """What a camera node did.

    Attributes
    ----------
    frames : int
        Frames taken (rendered or read).
    fixes : int
        Of those, frames that gave a fix.
    published_fixes : int
        Fixes published on ``FOVMPC_POSITION`` (real time).
    bad_frames : int
        Frames refused: unreadable, of the wrong size or type, a detection that failed, a fix that would not
        pass the controller's checks.
    bad_inputs : int
        Triggers and IMU samples refused on arrival (undecodable, non-finite, out of range, unsigned,
        mis-signed, replayed).
    superseded : int
        Real time: triggers dropped unrendered because a newer one had arrived (the node was late).
    source_errors : int
        Failed attempts to open the video source (retried every :data:`REOPEN_S` s).
    jpeg_frames : int
        Frames sent as JPEG (``--jpeg``).
    """

    frames: int = 0
    fixes: int = 0
    published_fixes: int = 0
    bad_frames: int = 0
    bad_inputs: int = 0
    superseded: int = 0
    source_errors: int = 0
    jpeg_frames: int = 0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            if getattr(self, name) < 0:
                raise ValueError(f"CameraNodeStats.{name} must be ≥ 0, got {getattr(self, name)!r}")


def parse_source(text: str) -> str | int | Path:
    """``--source``: ``"render"``, a device index (an integer ≥ 0) or a video file (must exist).

    Raises
    ------
    ValueError
        A negative index, or no such file.
    """
    if text == "render":
        return "render"
    if text.lstrip("-").isdigit():
        i = int(text)
        if not 0 <= i < 64:
            raise ValueError(f"--source: a device index must be in 0..63, got {text!r}")
        return i
    p = Path(text)
    if not p.is_file():
        raise ValueError(f"--source: no such video file: {text!r} (or 'render', or a device index)")
    return p


def camera_sensor(scenario: Scenario) -> VisionSensor:
    """The scenario's camera as ``fovmpc run`` builds it (:func:`fovmpc.world.build.build_world`: the
    ``[camera]`` table, the robot's camera offset, the run seed's vision stream).

    Raises
    ------
    ValueError
        The scenario has no ``[camera]`` table.
    """
    sensor = vision_sensor(scenario.world, scenario.seed)
    if sensor is None:
        raise ValueError(f"scenario {scenario.name!r} has no [camera] table: nothing for a camera node to see")
    return sensor  # type: ignore[no-any-return]


def frame_message(utime: int, frame: int, size: tuple[int, int], fix: PositionFix | None, det: TagFix | None,
                  process_us: int, stats: CameraNodeStats, jpeg: bytes = b"") -> camera_frame_t:
    """The ``camera_frame_t`` of one frame: ``size`` is ``(width, height)`` px, ``fix`` and ``det`` the
    detection (None: nothing found), ``jpeg`` the encoded frame (empty: not sent)."""
    m = camera_frame_t()
    m.utime = int(utime)
    m.frame = int(frame)
    m.width, m.height = int(size[0]), int(size[1])
    if fix is not None and det is not None:
        m.detected = True
        m.tag_id = int(det.tag_id)
        m.corners = [float(v) for v in np.asarray(det.corners, dtype=float).reshape(8)]
        m.position = [float(v) for v in fix.position]
        m.camera_frame = fix.frame == "camera"
        m.covariance = [float(v) for v in np.asarray(fix.covariance, dtype=float).reshape(9)]
        m.reprojection_px = float(det.reprojection_px)
    m.process_us = int(min(max(process_us, 0), 2**31 - 1))
    m.frames, m.fixes, m.bad_frames, m.bad_inputs = stats.frames, stats.fixes, stats.bad_frames, stats.bad_inputs
    m.jpeg_size = len(jpeg)
    m.jpeg = bytes(jpeg)
    m.signature = bytes(6)
    return m


class CameraNode:
    """The camera node (see the module docstring).

    Parameters
    ----------
    url : str
        LCM URL.
    scenario : Scenario
        Its ``[camera]`` table (calibration, tag, render options, latency, rate) and seed.
    source : {"render"} or int or path
        ``"render"`` (the simulator's triggers), a ``cv2.VideoCapture`` device index or a video file.
    key : bytes, optional
        Bus key: what the node publishes is signed, triggers and IMU samples must be.
    clock : {"realtime", "lockstep"}
        Lockstep needs ``source="render"``.
    jpeg : bool
        Send each frame as JPEG in its ``camera_frame_t``.
    jpeg_quality : int
        0–100.
    fps : float, optional
        Hz, the pace of a video file (default: the file's, else the camera's).
    """

    _KEEP = 8  # raw triggers / IMU samples kept between pumps

    def __init__(self, url: str, scenario: Scenario, source: str | int | Path = "render", key: bytes | None = None,
                 clock: str = "realtime", jpeg: bool = False, jpeg_quality: int = 80, fps: float | None = None) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"CameraNode.scenario must be a Scenario, got {scenario!r}")
        if clock not in CLOCKS:
            raise ValueError(f"CameraNode.clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
        if clock == "lockstep" and source != "render":
            raise ValueError(f"--source: lockstep renders the simulator's frames ('render'), got {source!r}")
        if isinstance(jpeg_quality, bool) or not isinstance(jpeg_quality, int) or not 0 <= jpeg_quality <= 100:
            raise ValueError(f"--jpeg-quality must be an integer in 0..100, got {jpeg_quality!r}")
        if fps is not None and not (math.isfinite(fps) and 0.0 < fps <= 1000.0):
            raise ValueError(f"--fps must be in (0, 1000] Hz, got {fps!r}")
        self.url = url
        self.scenario = scenario
        self.source = source
        self.clock = clock
        self.jpeg = bool(jpeg)
        self.jpeg_quality = int(jpeg_quality)
        self.fps = fps
        self.sensor = camera_sensor(scenario)
        self.inbox = msgs.Inbox(Verifier(key))
        self._signer = None if key is None else Signer(key, os.getpid() & 0x7FFFFFFF or 1)
        self._triggers: deque[bytes] = deque(maxlen=self._KEEP)
        self._imu: deque[bytes] = deque(maxlen=self._KEEP)
        self._counts = dict.fromkeys(CameraNodeStats.__dataclass_fields__, 0)
        self._answered: tuple[int, bytes] | None = None  # lockstep: (trigger utime, the answer's bytes)
        self._pending: deque[tuple[int, bytes]] = deque()  # real time: (due ns, encoded fix)
        self._r_cb: NDArray[np.float64] | None = None  # from the newest IMU sample (video sources)

    # ------------------------------------------------------------------ bus
    def _on_trigger(self, channel: str, data: bytes) -> None:
        if self.inbox.plausible(channel, data):
            if len(self._triggers) == self._triggers.maxlen:
                self._counts["superseded"] += 1
            self._triggers.append(data)

    def _on_imu(self, channel: str, data: bytes) -> None:
        if self.inbox.plausible(channel, data):
            self._imu.append(data)

    def _encode(self, channel: str, msg: Any) -> bytes:
        return msg.encode() if self._signer is None else self._signer.sign(channel, msg)  # type: ignore[no-any-return]

    @property
    def stats(self) -> CameraNodeStats:
        """The counts so far."""
        c = dict(self._counts)
        c["bad_inputs"] = (self.inbox.rejections.total(msgs.CHANNEL_CAMERA_TRIGGER)
                           + self.inbox.rejections.total(msgs.CHANNEL_IMU))
        return CameraNodeStats(**c)

    def _announce(self, lc: Bus) -> None:
        cam = self.sensor.camera
        m = frame_message(msgs.monotonic_utime(), -1, (cam.width, cam.height), None, None, 0, self.stats)
        lc.publish(msgs.CHANNEL_CAMERA, self._encode(msgs.CHANNEL_CAMERA, m))

    # ------------------------------------------------------------------ one frame
    def _jpeg(self, image: NDArray[np.uint8]) -> bytes:
        if not self.jpeg:
            return b""
        cv2 = opencv()
        ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality])
        if not ok or buf.size > JPEG_MAX_BYTES:
            return b""
        self._counts["jpeg_frames"] += 1
        return bytes(buf.tobytes())

    def _frame(self, utime: int, image: Any, found: tuple[PositionFix | None, TagFix | None] | None,
               c0: int) -> tuple[camera_frame_t, position_fix_t | None]:
        """Count one frame and build its frame message and its fix (None: no fix, or one that fails the
        controller's checks). ``found`` is the detection (None: the frame could not be taken); ``c0`` the
        :func:`time.perf_counter_ns` at its start."""
        counts = self._counts
        counts["frames"] += 1
        fix, det = (None, None) if found is None else found
        counts["bad_frames"] += int(found is None)
        fix_msg = None
        if fix is not None:
            fix_msg = msgs.fix_to_lcm(fix)
            fix_msg.utime = int(utime)
            if msgs.check_message(msgs.CHANNEL_POSITION, fix_msg) is not None:  # never out: a NaN, a bad covariance
                counts["bad_frames"] += 1
                fix, det, fix_msg = None, None, None
            else:
                counts["fixes"] += 1
        cam = self.sensor.camera
        jpeg = self._jpeg(image) if isinstance(image, np.ndarray) and image.dtype == np.uint8 else b""
        process_us = (time.perf_counter_ns() - c0) // 1000
        m = frame_message(utime, counts["frames"] - 1, (cam.width, cam.height), fix, det, process_us, self.stats, jpeg)
        return m, fix_msg

    def _render_trigger(self, trig: camera_trigger_t) -> tuple[camera_frame_t, position_fix_t | None]:
        """Render and search the frame of a (checked) trigger; a frame that cannot be rendered is counted and
        answered without a fix (a lockstep simulator is waiting for it)."""
        c0 = time.perf_counter_ns()
        rot = np.array(trig.rotation, dtype=float).reshape(3, 3)
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        motion: dict[str, Any] = {}
        if trig.has_robot:
            h = float(trig.robot_heading)
            pose = (float(trig.robot_position[0]), float(trig.robot_position[1]), h)
            s = float(trig.robot_speed)  # as fovmpc.world.vision_sensor.robot_pose computes it, to the bit
            motion = {"robot_velocity": (s * math.cos(h), s * math.sin(h), 0.0),
                      "robot_yaw_rate": float(trig.robot_turn_rate)}
        image, found = None, None
        try:
            shot = self.sensor.shoot(float(trig.time), np.array(trig.position, dtype=float),
                                     np.array(trig.velocity, dtype=float), rot, pose, **motion)
            image, found = shot.image, (shot.fix, shot.detection)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError, opencv().error):
            pass
        return self._frame(int(trig.utime), image, found, c0)

    # ------------------------------------------------------------------ main loop
    def run(self, stop: Callable[[], bool], duration_s: float | None = None, bus: Bus | None = None) -> CameraNodeStats:
        """Run until ``stop()`` is true (checked at least every 50 ms), for ``duration_s`` s, or (a video file)
        to the file's last frame."""
        lc = Bus(self.url) if bus is None else bus
        end_ns = None if duration_s is None else time.monotonic_ns() + int(duration_s * 1e9)

        def done() -> bool:
            return stop() or (end_ns is not None and time.monotonic_ns() >= end_ns)

        if self.source == "render":
            lc.subscribe(msgs.CHANNEL_CAMERA_TRIGGER, self._on_trigger)
            self._warm_up()
            self._run_render(lc, done)
        else:
            lc.subscribe(msgs.CHANNEL_IMU, self._on_imu)
            self._run_video(lc, done)
        return self.stats

    def _warm_up(self) -> None:
        """Render and detect one frame with a copy of the sensor (imports, caches), leaving the node's own
        sensor's noise untouched (its frames stay the offline run's)."""
        warm = camera_sensor(self.scenario)
        warm.shoot(0.0, np.array([0.0, 0.0, 10.0]), np.zeros(3), np.eye(3))

    def _run_render(self, lc: Bus, done: Callable[[], bool]) -> None:
        lockstep = self.clock == "lockstep"
        next_announce = 0.0
        first = True
        while not done():
            wait = 0.05
            if self._pending:
                wait = min(wait, max(0.0, (self._pending[0][0] - time.monotonic_ns()) * 1e-9))
            lc.pump(wait)
            if first and time.monotonic() >= next_announce:
                self._announce(lc)
                next_announce = time.monotonic() + ANNOUNCE_S
            if self._triggers:
                first = False
                if lockstep:
                    while self._triggers:
                        self._answer(lc, self._triggers.popleft())
                else:
                    data = self._triggers.pop()
                    self._counts["superseded"] += len(self._triggers)
                    self._triggers.clear()
                    self._realtime_frame(lc, data)
            self._release(lc)

    def _answer(self, lc: Bus, data: bytes) -> None:
        """Lockstep: the answer to one trigger (a resent trigger gets the same answer again, unrendered)."""
        trig = self.inbox.receive(msgs.CHANNEL_CAMERA_TRIGGER, data)
        if trig is None:
            return
        if self._answered is not None and self._answered[0] == trig.utime:
            lc.publish(msgs.CHANNEL_CAMERA, self._answered[1])
            return
        m, _ = self._render_trigger(trig)
        out = self._encode(msgs.CHANNEL_CAMERA, m)
        self._answered = (int(trig.utime), out)
        lc.publish(msgs.CHANNEL_CAMERA, out)

    def _realtime_frame(self, lc: Bus, data: bytes) -> None:
        trig = self.inbox.receive(msgs.CHANNEL_CAMERA_TRIGGER, data)
        if trig is None:
            return
        m, fix_msg = self._render_trigger(trig)
        lc.publish(msgs.CHANNEL_CAMERA, self._encode(msgs.CHANNEL_CAMERA, m))
        if fix_msg is not None:
            due = int(trig.utime) * 1000 + int(round(self.sensor.camera.latency * 1e9))
            self._pending.append((due, self._encode(msgs.CHANNEL_POSITION, fix_msg)))

    def _release(self, lc: Bus) -> None:
        now = time.monotonic_ns()
        while self._pending and self._pending[0][0] <= now:
            lc.publish(msgs.CHANNEL_POSITION, self._pending.popleft()[1])
            self._counts["published_fixes"] += 1

    # ------------------------------------------------------------------ video
    def _attitude(self) -> NDArray[np.float64] | None:
        """``R_cb`` from the newest acceptable IMU sample (a camera at the origin only), else the last one."""
        while self._imu:
            got = self.inbox.receive(msgs.CHANNEL_IMU, self._imu.pop())
            if got is not None:
                self._imu.clear()
                if self.scenario.world.robot is None:
                    rot = rotation_zyx(*(float(v) for v in got.attitude))
                    self._r_cb = camera_frame_state(self.sensor.camera, np.zeros(3), np.zeros(3), rot,
                                                    (0.0, 0.0, 0.0))[2]
        return self._r_cb

    def _open(self) -> Any:
        cv2 = opencv()
        src = self.source
        cap = cv2.VideoCapture(str(src) if isinstance(src, Path) else int(src))  # type: ignore[arg-type]
        if not cap.isOpened():
            cap.release()
            self._counts["source_errors"] += 1
            return None
        return cap

    def _run_video(self, lc: Bus, done: Callable[[], bool]) -> None:
        is_file = isinstance(self.source, Path)
        cap = None
        period_ns = 0
        next_ns = time.monotonic_ns()
        retry_ns = 0
        read_any = False
        self._announce(lc)
        try:
            while not done():
                if cap is None:
                    if time.monotonic_ns() < retry_ns:
                        lc.pump(0.05)
                        continue
                    cap = self._open()
                    if cap is None:
                        retry_ns = time.monotonic_ns() + int(REOPEN_S * 1e9)
                        continue
                    fps = self.fps or float(cap.get(opencv().CAP_PROP_FPS) or 0.0)
                    if not (math.isfinite(fps) and 0.0 < fps <= 1000.0):
                        fps = self.sensor.camera.fps
                    period_ns = int(1e9 / fps) if is_file else 0
                    next_ns = time.monotonic_ns()
                if period_ns:
                    while not done() and time.monotonic_ns() < next_ns:
                        lc.pump(min(0.05, (next_ns - time.monotonic_ns()) * 1e-9))
                    next_ns += period_ns
                else:
                    lc.pump(0.0)
                if done():
                    break
                c0 = time.perf_counter_ns()
                ok, image = cap.read()
                utime = msgs.monotonic_utime()
                if not ok or image is None:
                    cap.release()
                    cap = None
                    if is_file and read_any:
                        return  # the file's last frame
                    # an unreadable source (a device lost, a file OpenCV opens but cannot read): counted, retried
                    self._counts["source_errors"] += 1
                    retry_ns = time.monotonic_ns() + int(REOPEN_S * 1e9)
                    continue
                read_any = True
                found = None
                try:
                    found = self.sensor.locate(image, utime * 1e-6, self._attitude())
                except (ValueError, opencv().error):  # a frame of the wrong size or type, or one OpenCV refuses
                    pass
                m, fix_msg = self._frame(utime, image, found, c0)
                lc.publish(msgs.CHANNEL_CAMERA, self._encode(msgs.CHANNEL_CAMERA, m))
                if fix_msg is not None:
                    lc.publish(msgs.CHANNEL_POSITION, self._encode(msgs.CHANNEL_POSITION, fix_msg))
                    self._counts["published_fixes"] += 1
        finally:
            if cap is not None:
                cap.release()

