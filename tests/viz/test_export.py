"""MCAP exports, read back with the mcap reader: every message of the source once, in time order, schemas
valid, values equal to the source; corrupted hil events skipped and counted; the Foxglove layout."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("foxglove")
jsonschema = pytest.importorskip("jsonschema")
pytest.importorskip("google.protobuf")

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from fovmpc.runs.log import RunLog  # noqa: E402
from fovmpc.viz.export import (  # noqa: E402
    TOPIC_EVENTS,
    TOPIC_RUN,
    TOPIC_SCENE,
    TOPIC_VIEW,
    export_mcap,
    foxglove_layout,
)
from fovmpc.viz.logfile import load_view  # noqa: E402

from .conftest import HIL_STEPS  # noqa: E402

DOCS_LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove_layout.json"


def _read(path: Path) -> tuple[list[tuple[Any, Any, Any]], dict[str, dict[str, str]]]:
    with open(path, "rb") as fh:
        r = make_reader(fh)
        msgs = list(r.iter_messages(log_time_order=False))  # file order: what was written
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
    return msgs, meta


def _nan(v: Any) -> Any:
    """JSON value → array, ``None`` → NaN."""
    return np.array(v, dtype=float) if not isinstance(v, bool) else v


def _validators(msgs: list[tuple[Any, Any, Any]]) -> dict[int, Any]:
    out = {}
    for schema, channel, _ in msgs:
        if channel.message_encoding == "json" and schema.id not in out:
            assert schema.encoding == "jsonschema"
            doc = json.loads(schema.data)
            jsonschema.Draft202012Validator.check_schema(doc)
            out[schema.id] = jsonschema.Draft202012Validator(doc)
    return out


def _protobuf_class(schema: Any) -> Any:
    assert schema.encoding == "protobuf"
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def _check_common(msgs: list[tuple[Any, Any, Any]]) -> None:
    """Time order, valid JSON messages."""
    times = [m.log_time for _, _, m in msgs]
    assert times == sorted(times)
    val = _validators(msgs)
    for schema, channel, m in msgs:
        if channel.message_encoding == "json":
            val[schema.id].validate(json.loads(m.data))


def test_run_log_export(run_log: Path, tmp_path: Path) -> None:
    log = RunLog.load(run_log)
    rep = export_mcap(run_log, tmp_path / "run.mcap")
    assert rep.kind == "run" and rep.skipped == {}
    assert rep.source_messages == log.steps + len(log.events)
    assert rep.messages == {TOPIC_EVENTS: 1, TOPIC_RUN: log.steps, TOPIC_SCENE: log.steps, TOPIC_VIEW: log.steps}
    msgs, meta = _read(rep.path)
    _check_common(msgs)
    assert meta["fovmpc.export"]["kind"] == "run" and json.loads(meta["fovmpc.export"]["skipped"]) == {}
    steps = [(m, json.loads(m.data)) for _, c, m in msgs if c.topic == TOPIC_RUN]
    assert [d["step"] for _, d in steps] == list(range(log.steps))  # every step once, in order
    assert [m.sequence for m, _ in steps] == list(range(log.steps))
    assert [m.log_time for m, _ in steps] == [round(t * 1e9) for t in log.time]
    fields = [f.name for f in dataclasses.fields(log) if f.name not in ("events", "info") and getattr(log, f.name) is not None]
    for name in fields:  # every field, every value (NaN is null)
        got = np.array([_nan(d[name]) for _, d in steps], dtype=np.asarray(getattr(log, name)).dtype)
        np.testing.assert_array_equal(got, getattr(log, name), err_msg=name)
    assert {name for _, d in steps for name in d} == {"step", *fields}
    pushes = [json.loads(m.data) for _, c, m in msgs if c.topic == TOPIC_EVENTS]
    assert pushes == [{"time": 0.5, "kind": "push"}]
    info = json.loads(meta["fovmpc.run_log"]["info"])  # the metadata
    assert info["scenario"] == log.info.scenario and info["control_dt"] == log.info.control_dt
    assert info["fov"] == dataclasses.asdict(log.info.fov)


def test_model_plant_log_export_has_every_row_of_the_true_state(tmp_path: Path) -> None:
    """The model plant's log has optional fields, one of them (``true_state``) with K + 1 rows."""
    from fovmpc.runs.loop import run_scenario
    from fovmpc.runs.scenario import scenario_from_mapping

    sc = scenario_from_mapping({"name": "viz_model", "plant": "model", "duration": 0.5, "seed": 1})
    log = run_scenario(sc)
    assert log.true_state is not None and log.true_state.shape[0] == log.steps + 1
    log.save(tmp_path / "model.npz")
    rep = export_mcap(tmp_path / "model.npz", tmp_path / "model.mcap")
    assert rep.source_messages == log.steps + log.steps + 1
    msgs, _ = _read(rep.path)
    _check_common(msgs)
    rows = [json.loads(m.data) for _, c, m in msgs if c.topic == f"{TOPIC_RUN}/true_state"]
    assert [r["row"] for r in rows] == list(range(log.steps + 1))
    np.testing.assert_array_equal([_nan(r["true_state"]) for r in rows], log.true_state)
    steps = [json.loads(m.data) for _, c, m in msgs if c.topic == TOPIC_RUN]
    for name in ("planned", "backtracks", "phase1", "disturbance"):
        np.testing.assert_array_equal(np.array([_nan(d[name]) for d in steps], dtype=getattr(log, name).dtype),
                                      getattr(log, name), err_msg=name)


def test_run_log_scene_messages(run_log: Path, tmp_path: Path) -> None:
    log = RunLog.load(run_log)
    view = load_view(run_log)
    msgs, _ = _read(export_mcap(run_log, tmp_path / "run.mcap").path)
    scenes = [(s, m) for s, c, m in msgs if c.topic == TOPIC_SCENE]
    assert len(scenes) == log.steps
    cls = _protobuf_class(scenes[0][0])
    for k in (0, 40, 60, log.steps - 1):
        s, m = scenes[k]
        up = cls.FromString(m.data)
        ents = {e.id: e for e in up.entities}
        assert {"fov", "quadrotor", "robot"} <= set(ents)
        q = ents["quadrotor"].spheres[0].pose.position
        np.testing.assert_array_equal([q.x, q.y, q.z], log.true_position[k])
        assert ents["quadrotor"].timestamp.seconds * 10**9 + ents["quadrotor"].timestamp.nanos == m.log_time
        pts = np.array([[p.x, p.y, p.z] for p in ents["fov"].lines[0].points])
        np.testing.assert_allclose(view.fov.margin(pts), 0.0, atol=1e-12)
        e = ents["estimate"].spheres[0].pose.position
        np.testing.assert_array_equal([e.x, e.y, e.z], log.estimate_position[k])


def test_nan_estimates_delete_the_estimate(run_log_nan_estimates: Path, tmp_path: Path) -> None:
    log = RunLog.load(run_log_nan_estimates)
    lost = ~np.isfinite(log.estimate_position).all(axis=1)
    msgs, _ = _read(export_mcap(run_log_nan_estimates, tmp_path / "nan.mcap").path)
    scenes = [(s, m) for s, c, m in msgs if c.topic == TOPIC_SCENE]
    cls = _protobuf_class(scenes[0][0])
    for k, (_, m) in enumerate(scenes):
        up = cls.FromString(m.data)
        has = "estimate" in {e.id for e in up.entities}
        deleted = [d.id for d in up.deletions]
        assert has == (not lost[k]) and deleted == (["estimate"] if lost[k] else [])
    view_msgs = [json.loads(m.data) for _, c, m in msgs if c.topic == TOPIC_VIEW]
    assert all((v["estimate_position"] == [None] * 3) == lost[k] for k, v in enumerate(view_msgs))


def _source_events(path: Path, injected_after: int | None) -> list[tuple[int, str, Any]]:
    """The hil log's events decoded independently (by channel, with the realtime decoder), minus the ones
    the fixture corrupted on purpose (the 4 events logged right after tick 70's telemetry)."""
    import lcm

    from fovmpc.realtime import messages as m

    out = []
    log = lcm.EventLog(str(path), "r")
    for ev in log:
        if injected_after is not None and injected_after < ev.timestamp <= injected_after + 400:
            continue
        out.append((int(ev.timestamp), ev.channel, m.decode(ev.channel, ev.data)))
    log.close()
    return out


@pytest.mark.parametrize("corrupt", [False, True])
def test_hil_log_export(hil_log: Path, hil_log_corrupt: Path, tmp_path: Path, corrupt: bool) -> None:
    from .conftest import HIL_T0_US

    src = hil_log_corrupt if corrupt else hil_log
    tel70 = HIL_T0_US + 100 + 70 * 10_000 + 3100
    expected = _source_events(src, tel70 if corrupt else None)
    rep = export_mcap(src, tmp_path / "hil.mcap")
    assert rep.kind == "hil"
    assert rep.source_messages == len(expected)
    assert rep.skipped == ({"FOVMPC_TELEMETRY": 2, "FOVMPC_TRUTH": 1, "SOMETHING_ELSE": 1} if corrupt else {})
    msgs, meta = _read(rep.path)
    _check_common(msgs)
    assert json.loads(meta["fovmpc.export"]["skipped"]) == rep.skipped
    source = [(s, c, m) for s, c, m in msgs if c.topic.startswith("FOVMPC_")]
    assert len(source) == len(expected)  # every decodable message once
    for (schema, channel, m), (ts, ch, msg) in zip(source, expected):  # in time order, equal values
        assert (m.log_time, channel.topic) == (ts * 1000, ch)
        assert schema.name == f"fovmpc_lcm.{type(msg).__name__}"
        d = json.loads(m.data)
        assert set(d) == set(msg.__slots__)
        for name in msg.__slots__:
            want = getattr(msg, name)
            if isinstance(want, float) or (isinstance(want, (list, tuple)) and want and isinstance(want[0], float)):
                np.testing.assert_array_equal(_nan(d[name]), np.array(want, dtype=float), err_msg=name)
            else:
                assert d[name] == (list(want) if isinstance(want, (tuple, bytes)) else want), name  # bytes: a list of ints
    assert rep.messages[TOPIC_SCENE] == rep.messages[TOPIC_VIEW] == HIL_STEPS


def test_export_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such log"):
        export_mcap(tmp_path / "none.npz", tmp_path / "x.mcap")
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(ValueError, match="neither a run log"):
        export_mcap(tmp_path / "x.txt", tmp_path / "x.mcap")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="run log"):
        export_mcap(tmp_path / "other.npz", tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()  # nothing half-written


def test_the_layout_in_docs_is_the_generated_one_and_uses_exported_fields(run_log: Path, tmp_path: Path) -> None:
    assert json.loads(DOCS_LAYOUT.read_text()) == json.loads(foxglove_layout())
    msgs, _ = _read(export_mcap(run_log, tmp_path / "run.mcap").path)
    view_schema = next(json.loads(s.data) for s, c, _ in msgs if c.topic == TOPIC_VIEW)
    text = DOCS_LAYOUT.read_text()
    used = {p.split(".", 1)[1] for p in _paths(json.loads(text)) if p.startswith(TOPIC_VIEW + ".")}
    assert used and used <= set(view_schema["properties"])
    assert TOPIC_SCENE in text


def _paths(node: Any) -> list[str]:
    if isinstance(node, dict):
        return [v for k, v in node.items() if k == "value" and isinstance(v, str)] + [
            p for v in node.values() for p in _paths(v)]
    if isinstance(node, list):
        return [p for v in node for p in _paths(v)]
    return []


def test_hil_log_with_robot_messages_exports_them_with_their_plans(hil_log: Path, tmp_path: Path) -> None:
    """``robot_state_t`` (variable-length plan) is exported like every other type: its JSON schema has the
    plan arrays without a fixed length and validates the messages, whose values are the logged ones."""
    import lcm

    from fovmpc.realtime import messages as m
    from fovmpc.sensors.base import RobotReading

    src = tmp_path / "robot.lcmlog"
    out = lcm.EventLog(str(src), "w", overwrite=True)
    sent = []
    for k, ev in enumerate(lcm.EventLog(str(hil_log), "r")):
        out.write_event(ev.timestamp, ev.channel, ev.data)
        if ev.channel == m.CHANNEL_TRUTH and k % 3 == 0:
            n = 1 + k % 7
            msg = m.robot_to_lcm(RobotReading(ev.timestamp * 1e-6, np.array([0.1 * k, 0.0, 0.0]), 0.01 * k, 1.0, 0.3,
                                              plan_headings=np.linspace(0.0, 1.0, n),
                                              plan_accelerations=np.full((n, 3), 0.5)))
            out.write_event(ev.timestamp + 1, m.CHANNEL_ROBOT, msg.encode())
            sent.append(msg)
    out.close()
    rep = export_mcap(src, tmp_path / "robot.mcap")
    assert rep.messages[m.CHANNEL_ROBOT] == len(sent) > 3 and rep.skipped == {}
    msgs, _ = _read(rep.path)
    robot = [(s, mm) for s, c, mm in msgs if c.topic == m.CHANNEL_ROBOT]
    schema = json.loads(robot[0][0].data)
    assert "minItems" not in schema["properties"]["plan_headings"]
    for (_, mm), msg in zip(robot, sent):
        d = json.loads(mm.data)
        jsonschema.validate(d, schema)
        assert d["n_plan"] == msg.n_plan and d["plan_headings"] == list(msg.plan_headings)
        assert d["plan_accelerations"] == [list(r) for r in msg.plan_accelerations]


def test_hil_log_camera_frames_export_as_compressed_images_with_annotations(hil_log: Path, tmp_path: Path) -> None:
    """The camera node's ``camera_frame_t`` (``fovmpc node camera --jpeg``): each frame with a JPEG becomes a
    ``foxglove.CompressedImage`` and every frame a ``foxglove.ImageAnnotations`` (the tag's outline where one was
    detected, nothing otherwise), both stamped with the capture time; the node's announcement gives neither and
    the ``FOVMPC_CAMERA`` JSON leaves the JPEG bytes out."""
    import cv2
    import lcm

    from fovmpc.realtime import messages as m
    from fovmpc.realtime.fovmpc_lcm import camera_frame_t

    ok, jpeg = cv2.imencode(".jpg", np.full((48, 64), 90, np.uint8))
    assert ok
    src = tmp_path / "camera.lcmlog"
    out = lcm.EventLog(str(src), "w", overwrite=True)
    sent = []
    for k, ev in enumerate(lcm.EventLog(str(hil_log), "r")):
        out.write_event(ev.timestamp, ev.channel, ev.data)
        if ev.channel == m.CHANNEL_TRUTH:
            f = camera_frame_t()
            f.utime, f.frame, f.width, f.height = ev.timestamp - 500, len(sent) - 1, 64, 48  # the first: frame -1
            f.detected = len(sent) % 2 == 1
            if f.detected:
                f.corners = [10.0, 10.0, 30.0, 10.0, 30.0, 30.0, 10.0, 30.0]
                f.position, f.covariance = [0.1, 0.0, 3.0], [1e-4, 0, 0, 0, 1e-4, 0, 0, 0, 1e-3]
            jp = bytes(jpeg.tobytes()) if len(sent) % 3 != 2 else b""
            f.jpeg_size, f.jpeg, f.signature = len(jp), jp, bytes(6)
            out.write_event(ev.timestamp + 1, m.CHANNEL_CAMERA, f.encode())
            sent.append(f)
    out.close()
    rep = export_mcap(src, tmp_path / "camera.mcap")
    frames = sent[1:]
    assert len(frames) >= 5 and rep.skipped == {}
    assert rep.messages[m.CHANNEL_CAMERA] == len(sent)
    assert rep.messages["/fovmpc/camera/image"] == sum(f.jpeg_size > 0 for f in frames)
    assert rep.messages["/fovmpc/camera/annotations"] == len(frames)
    msgs, _ = _read(rep.path)
    _check_common(msgs)
    images = [(s, mm) for s, c, mm in msgs if c.topic == "/fovmpc/camera/image"]
    anns = [(s, mm) for s, c, mm in msgs if c.topic == "/fovmpc/camera/annotations"]
    assert images[0][0].name == "foxglove.CompressedImage" and anns[0][0].name == "foxglove.ImageAnnotations"
    image_cls, ann_cls = _protobuf_class(images[0][0]), _protobuf_class(anns[0][0])
    with_jpeg = [f for f in frames if f.jpeg_size > 0]
    for (_, mm), f in zip(images, with_jpeg):
        img = image_cls.FromString(mm.data)
        assert img.format == "jpeg" and bytes(img.data) == f.jpeg
        assert img.timestamp.seconds * 10**9 + img.timestamp.nanos == f.utime * 1000
    for (_, mm), f in zip(anns, frames):
        a = ann_cls.FromString(mm.data)
        assert a.timestamp.seconds * 10**9 + a.timestamp.nanos == f.utime * 1000
        if f.detected:
            assert len(a.points) == 1 and len(a.points[0].points) == 4
            assert [(p.x, p.y) for p in a.points[0].points] == [(10.5, 10.5), (30.5, 10.5), (30.5, 30.5), (10.5, 30.5)]
            assert "3.00 m" in a.texts[0].text
        else:
            assert len(a.points) == 0 and len(a.texts) == 0
    camera_json = [json.loads(mm.data) for _, c, mm in msgs if c.topic == m.CHANNEL_CAMERA]
    assert all(d["jpeg"] == [] for d in camera_json)
    assert [d["jpeg_size"] for d in camera_json] == [f.jpeg_size for f in sent]
