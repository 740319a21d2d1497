"""Export a run as MCAP for Foxglove: every field of a run log, or every channel of a hil LCM log, as JSON
messages with a JSON schema, plus Foxglove scene messages (the pyramid, the quadrotor, the robot).

Topics of an export (log time = the run's time stamps: ``RunLog.time`` in ns for a run log; for a hil log the
LCM log's event time stamps — µs of the host's monotonic clock — in ns on its own channels, and the controller
ticks' release times on the same clock for ``/fovmpc/view`` and ``/fovmpc/scene``):

======================= ============================ ===================================================
topic                   schema (encoding)            one message per
======================= ============================ ===================================================
``/fovmpc/run``         ``fovmpc.RunLogStep`` (JSON) step of a run log: ``step`` and every per-step
                                                     field of the :class:`~fovmpc.runs.log.RunLog`
``/fovmpc/run/<field>`` ``fovmpc.RunLogRow.<field>`` row of a field with K + 1 rows (``true_state``:
                        (JSON)                       at each step's start and after the last)
``/fovmpc/events``      ``fovmpc.RunLogEvent`` (JSON) push of a run log (``time``, ``kind``)
``FOVMPC_*`` (channel)  ``fovmpc_lcm.<type>`` (JSON) decodable event of a hil log, all its fields
``/fovmpc/view``        ``fovmpc.View`` (JSON)        sample shown (:class:`~fovmpc.viz.view.RunView`):
                                                     margin, barrier, status, flags, positions
``/fovmpc/scene``       ``foxglove.SceneUpdate``      sample shown: entities ``fov`` (pyramid),
                        (protobuf, foxglove-sdk)     ``quadrotor``, ``estimate``, ``trail``, ``robot``
``/fovmpc/camera/image`` ``foxglove.CompressedImage`` frame of the camera node sent as JPEG (``fovmpc node
                        (protobuf)                   camera --jpeg``, :mod:`fovmpc.realtime.camera_node`)
``/fovmpc/camera/       ``foxglove.ImageAnnotations`` frame of the camera node: the detected tag's outline
annotations``           (protobuf)                   and a label with its range (empty: nothing detected)
======================= ============================ ===================================================

The camera's image and annotations carry the frame's capture time as their ``timestamp`` (what Foxglove's
image panel matches them by); its ``FOVMPC_CAMERA`` JSON message leaves the JPEG bytes out (``jpeg`` is
``[]``; the image is on ``/fovmpc/camera/image``).

JSON has no NaN: a non-finite number is written as ``null`` (the schemas say ``["number", "null"]``). A
hil event that does not decode (unknown type or corrupted payload, :mod:`fovmpc.viz.lcmlog`) is skipped
and counted in :attr:`ExportReport.skipped` and in the file's ``fovmpc.export`` metadata record. The
other fields of a run log (its metadata, ``info``) go in a ``fovmpc.run_log`` metadata record. ``docs/foxglove_layout.json`` (:func:`foxglove_layout`) shows the scene, the margin and barrier
plots and the solver status.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..lazy import optional_import
from ..runs.log import RunLog
from ..realtime.fovmpc_lcm import camera_frame_t
from .lcmlog import LcmEvents, in_time_order, read_events, view_from_events
from .logfile import log_kind
from .view import RunView, pyramid_edges, view_from_runlog

__all__ = [
    "CAMERA_FRAME_ID",
    "ExportReport",
    "TOPIC_CAMERA_ANNOTATIONS",
    "TOPIC_CAMERA_IMAGE",
    "TOPIC_EVENTS",
    "TOPIC_RUN",
    "TOPIC_SCENE",
    "TOPIC_VIEW",
    "camera_annotations",
    "camera_image",
    "export_mcap",
    "foxglove_layout",
    "foxglove_schema",
    "json_schema_of_lcm",
    "lcm_json",
    "scene_schema",
    "scene_update",
    "timestamp",
    "view_columns",
]

TOPIC_RUN = "/fovmpc/run"
TOPIC_EVENTS = "/fovmpc/events"
TOPIC_VIEW = "/fovmpc/view"
TOPIC_SCENE = "/fovmpc/scene"
TOPIC_CAMERA_IMAGE = "/fovmpc/camera/image"
TOPIC_CAMERA_ANNOTATIONS = "/fovmpc/camera/annotations"
CAMERA_FRAME_ID = "camera"
"""``frame_id`` of the camera's images (the camera's optical frame)."""
FRAME = "world"
"""Frame of every scene entity (the world frame; the camera frame when the robot stands still)."""

_JSON_SCHEMA = "https://json-schema.org/draft/2020-12/schema"
_NUMBER = {"type": ["number", "null"]}
_LCM_PRIMITIVES: dict[str, dict[str, Any]] = {
    "int8_t": {"type": "integer"},
    "int16_t": {"type": "integer"},
    "int32_t": {"type": "integer"},
    "int64_t": {"type": "integer"},
    "byte": {"type": "integer"},
    "float": _NUMBER,
    "double": _NUMBER,
    "boolean": {"type": "boolean"},
    "string": {"type": "string"},
}
_Record = tuple[int, int, str, bytes, int]
"""A message to write: log time (ns), channel id, topic, data, sequence number."""
_TRAIL_S = 2.0
_TRAIL_POINTS = 40


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_mcap` wrote.

    Attributes
    ----------
    path : Path
    kind : str
        ``"run"`` (a run log) or ``"hil"`` (an LCM log).
    source_messages : int
        Messages of the source exported (steps of a run log plus its pushes; decodable events of a hil log).
    messages : dict
        ``topic → messages written`` (source topics and the derived ``/fovmpc/view``, ``/fovmpc/scene``).
    skipped : dict
        ``channel → events skipped`` (a hil log's undecodable events; empty for a run log).
    """

    path: Path
    kind: str
    source_messages: int
    messages: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)

    @property
    def skipped_total(self) -> int:
        """Events skipped over all channels."""
        return int(sum(self.skipped.values()))


# ----------------------------------------------------------------------------------------------- JSON


def _json_column(a: NDArray[Any]) -> list[Any]:
    """Rows of ``a`` as JSON-ready Python values (non-finite floats → ``None``)."""
    if a.dtype.kind == "f":
        obj = a.astype(object)
        obj[~np.isfinite(a)] = None
        return obj.tolist()  # type: ignore[no-any-return]
    if a.dtype.kind in "iub":
        return a.tolist()  # type: ignore[no-any-return]
    raise ValueError(f"cannot export an array of dtype {a.dtype}")


def _schema_of_array(a: NDArray[Any]) -> dict[str, Any]:
    """JSON schema of one row of ``a`` (its shape after the first axis, its dtype)."""
    kind = a.dtype.kind
    item: dict[str, Any] = (
        _NUMBER if kind == "f" else {"type": "boolean"} if kind == "b" else {"type": "integer"}
    )
    for n in reversed(a.shape[1:]):
        item = {"type": "array", "items": item, "minItems": int(n), "maxItems": int(n)}
    return item


def _object_schema(title: str, description: str, props: dict[str, dict[str, Any]]) -> bytes:
    schema = {
        "$schema": _JSON_SCHEMA,
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }
    return json.dumps(schema, separators=(",", ":")).encode()


def _encode(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def json_schema_of_lcm(cls: type) -> bytes:
    """JSON schema of an LCM type generated by ``lcm-gen`` (from its field names, types and dimensions).

    Raises
    ------
    ValueError
        A field's type is not an LCM primitive (nested types are not used by this package).
    """
    props: dict[str, dict[str, Any]] = {}
    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):  # type: ignore[attr-defined]
        if typename not in _LCM_PRIMITIVES:
            raise ValueError(f"{cls.__name__}.{name}: LCM type {typename!r} is not supported by the export")
        item = _LCM_PRIMITIVES[typename]
        for d in reversed(dims or []):
            item = {"type": "array", "items": item, **({"minItems": d, "maxItems": d} if isinstance(d, int) else {})}
        props[name] = item
    doc = " ".join((cls.__doc__ or "").split())
    return _object_schema(f"fovmpc_lcm.{cls.__name__}", doc, props)


def _lcm_value(v: Any) -> Any:
    if isinstance(v, float):
        return v if np.isfinite(v) else None
    if isinstance(v, (list, tuple)):
        return [_lcm_value(x) for x in v]
    if isinstance(v, bytes):
        return list(v)
    return v


def lcm_json(msg: Any) -> dict[str, Any]:
    """The fields of a decoded LCM message as JSON values (the export's ``FOVMPC_*`` messages: a non-finite
    float is ``None``, bytes are lists of integers)."""
    return {name: _lcm_value(getattr(msg, name)) for name in msg.__slots__}



# ---------------------------------------------------------------------------------------- the camera


def camera_image(frame: Any) -> bytes:
    """The ``foxglove.CompressedImage`` (protobuf bytes) of a ``camera_frame_t`` with a JPEG, stamped with its
    capture time."""
    fm = optional_import("foxglove.messages", "viz", "fovmpc export")
    return fm.CompressedImage(timestamp=timestamp(int(frame.utime) * 1000), frame_id=CAMERA_FRAME_ID,  # type: ignore[no-any-return]
                              data=bytes(frame.jpeg), format="jpeg").encode()


def camera_annotations(frame: Any) -> bytes:
    """The ``foxglove.ImageAnnotations`` (protobuf bytes) of a ``camera_frame_t``: the detected tag's corners as
    a closed outline and a label (tag id, range in m), none when nothing was detected; stamped with the capture
    time. Corners are shifted by half a pixel (the detector's pixel centres are integers, Foxglove's image
    origin is the top-left corner of the top-left pixel)."""
    fm = optional_import("foxglove.messages", "viz", "fovmpc export")
    ts = timestamp(int(frame.utime) * 1000)
    if not frame.detected:
        return fm.ImageAnnotations(timestamp=ts).encode()  # type: ignore[no-any-return]
    c = np.asarray(frame.corners, dtype=float).reshape(4, 2) + 0.5
    green = fm.Color(r=0.1, g=0.9, b=0.2, a=1.0)
    outline = fm.PointsAnnotation(timestamp=ts, type=fm.PointsAnnotationType.LineLoop,
                                  points=[fm.Point2(x=float(x), y=float(y)) for x, y in c],
                                  outline_color=green, thickness=2.0)
    corner0 = fm.CircleAnnotation(timestamp=ts, position=fm.Point2(x=float(c[0, 0]), y=float(c[0, 1])),
                                  diameter=6.0, thickness=2.0, outline_color=fm.Color(r=1.0, g=0.2, b=0.2, a=1.0))
    rng = float(np.linalg.norm(frame.position))
    label = fm.TextAnnotation(timestamp=ts, position=fm.Point2(x=float(c[:, 0].max()) + 6.0, y=float(c[:, 1].min())),
                              text=f"tag {frame.tag_id}  {rng:.2f} m", font_size=14.0, text_color=green,
                              background_color=fm.Color(r=0.0, g=0.0, b=0.0, a=0.6))
    return fm.ImageAnnotations(timestamp=ts, points=[outline], circles=[corner0], texts=[label]).encode()  # type: ignore[no-any-return]


def foxglove_schema(name: str) -> tuple[str, str, bytes]:
    """``(name, encoding, data)`` of the foxglove-sdk schema ``foxglove.<name>`` (protobuf)."""
    fm = optional_import("foxglove.messages", "viz", "fovmpc export")
    sc = getattr(fm, name).get_schema()
    return str(sc.name), str(sc.encoding), bytes(sc.data)


# ----------------------------------------------------------------------------------------- the scene


def scene_update(view: RunView, k: int, ts: Any) -> bytes:
    """The ``foxglove.SceneUpdate`` of sample ``k`` of ``view`` (protobuf bytes; the ``/fovmpc/scene`` message of
    the export and of the live view): entities ``fov`` (the pyramid at the camera's pose), ``quadrotor``,
    ``trail`` (the last 2 s), ``robot`` and ``estimate`` (deleted when there is none), stamped ``ts``
    (a ``foxglove.messages.Timestamp``)."""
    fm = optional_import("foxglove.messages", "viz", "fovmpc export")
    fov = view.fov
    frustum, below = pyramid_edges(fov, 0.0, view.camera_position[k], float(view.camera_heading[k]))
    level = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    ident = fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=level)

    def lines(segs: NDArray[np.float64], width: float, colour: Any) -> Any:
        pts = [fm.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in segs.reshape(-1, 3)]
        return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, pose=ident, thickness=width,
                                scale_invariant=True, points=pts, color=colour)

    def sphere(p: NDArray[np.float64], size: float, colour: Any) -> Any:
        pose = fm.Pose(position=fm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=level)
        return fm.SpherePrimitive(pose=pose, size=fm.Vector3(x=size, y=size, z=size), color=colour)

    grey = fm.Color(r=0.5, g=0.5, b=0.5, a=1.0)
    blue = fm.Color(r=0.12, g=0.47, b=0.71, a=1.0)
    orange = fm.Color(r=1.0, g=0.5, b=0.05, a=0.9)
    dark = fm.Color(r=0.2, g=0.2, b=0.2, a=1.0)

    def entity(ident_: str, **prims: Any) -> Any:
        return fm.SceneEntity(timestamp=ts, frame_id=FRAME, id=ident_, frame_locked=False, **prims)

    ents = [
        entity("fov", lines=[lines(frustum, 2.0, grey), lines(below, 1.0, fm.Color(r=0.5, g=0.5, b=0.5, a=0.4))]),
        entity("quadrotor", spheres=[sphere(view.true_position[k], 0.25, blue)]),
    ]
    k0 = int(view.index_at(max(0.0, float(view.time[k]) - _TRAIL_S)))
    idx = np.unique(np.linspace(k0, k, min(_TRAIL_POINTS, k - k0 + 1)).astype(np.int64))
    if idx.size > 1:
        pts = [fm.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in view.true_position[idx]]
        ents.append(entity("trail", lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=ident,
                                                            thickness=1.5, scale_invariant=True, points=pts,
                                                            color=blue)]))
    c, heading = view.camera_position[k], float(view.camera_heading[k])
    robot_pose = fm.Pose(position=fm.Vector3(x=float(c[0]), y=float(c[1]), z=float(c[2]) - 0.15),
                         orientation=fm.Quaternion(x=0.0, y=0.0, z=float(np.sin(heading / 2)), w=float(np.cos(heading / 2))))
    ents.append(entity("robot", cubes=[fm.CubePrimitive(pose=robot_pose, size=fm.Vector3(x=0.5, y=0.4, z=0.3),
                                                        color=dark)]))
    deletions = []
    e = view.estimate_position[k]
    if np.all(np.isfinite(e)):
        ents.append(entity("estimate", spheres=[sphere(e, 0.15, orange)]))
    else:
        deletions.append(fm.SceneEntityDeletion(timestamp=ts, type=fm.SceneEntityDeletionType.MatchingId,
                                                id="estimate"))
    return fm.SceneUpdate(deletions=deletions, entities=ents).encode()  # type: ignore[no-any-return]


def view_columns(view: RunView) -> tuple[dict[str, list[Any]], bytes]:
    """The ``/fovmpc/view`` messages of ``view`` as JSON-ready columns (``{field: [value of sample k]}``; the
    message of sample ``k`` is ``{field: column[k]}``) and their JSON schema ``fovmpc.View``."""
    cols = {
        "time": view.time,
        "true_position": view.true_position,
        "estimate_position": view.estimate_position,
        "margin_m": view.margin_m,
        "barrier": view.barrier,
        "status": view.status,
        "fallback": view.fallback,
        "safe_mode": view.safe_mode,
        "dropout": view.dropout,
        "camera_position": view.camera_position,
        "camera_heading": view.camera_heading,
    }
    schema = _object_schema("fovmpc.View", "One sample of a run as fovmpc animates it (fovmpc.viz.view.RunView): "
                            "time in s since the first sample, positions in m, margin in m, status -1: no solve.",
                            {n: _schema_of_array(np.asarray(a)) for n, a in cols.items()})
    return {n: _json_column(np.asarray(a)) for n, a in cols.items()}, schema


# ------------------------------------------------------------------------------------------ writing


class _Out:
    """An MCAP writer with channels registered on first use and per-topic counts."""

    def __init__(self, path: Path) -> None:
        writer = optional_import("mcap.writer", "viz", "fovmpc export")
        self._fh = open(path, "wb")
        self.w = writer.Writer(self._fh)
        self.w.start(profile="", library="fovmpc")
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[tuple[str, int], int] = {}
        self.counts: dict[str, int] = {}

    def channel(self, topic: str, schema_name: str, encoding: str, schema: bytes | None = None) -> int:
        key = (schema_name, encoding)
        if key not in self._schemas:
            if schema is None:
                raise ValueError(f"schema {schema_name} needs its definition the first time")
            self._schemas[key] = self.w.register_schema(schema_name, "jsonschema" if encoding == "json" else encoding,
                                                        schema)
        sid = self._schemas[key]
        ck = (topic, sid)
        if ck not in self._channels:
            self._channels[ck] = self.w.register_channel(topic, encoding, sid)
        return self._channels[ck]

    def add(self, channel: int, topic: str, log_ns: int, data: bytes, publish_ns: int | None = None,
            sequence: int = 0) -> None:
        self.w.add_message(channel, log_time=int(log_ns), data=data,
                           publish_time=int(log_ns if publish_ns is None else publish_ns), sequence=sequence)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self, metadata: dict[str, dict[str, str]]) -> None:
        for name, data in metadata.items():
            self.w.add_metadata(name, data)
        self.w.finish()
        self._fh.close()


def scene_schema() -> tuple[str, str, bytes]:
    """``(name, encoding, data)`` of the ``/fovmpc/scene`` schema (``foxglove.SceneUpdate``, protobuf)."""
    fm = optional_import("foxglove.messages", "viz", "fovmpc export")
    sc = fm.SceneUpdate.get_schema()
    return str(sc.name), str(sc.encoding), bytes(sc.data)


def timestamp(ns: int) -> Any:
    """``foxglove.messages.Timestamp`` of ``ns`` ns."""
    fm = optional_import("foxglove.messages", "viz", "fovmpc export")
    return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _derived(view: RunView, out: _Out) -> Iterator[_Record]:
    """The ``/fovmpc/view`` and ``/fovmpc/scene`` messages of ``view`` (sample ``k`` at ``origin_ns + time[k]``)."""
    log_ns = view.origin_ns + _seconds_to_ns(view.time)
    cols, schema = view_columns(view)
    ch_view = out.channel(TOPIC_VIEW, "fovmpc.View", "json", schema)
    ch_scene = out.channel(TOPIC_SCENE, *scene_schema())
    names = list(cols)
    for k in range(view.samples):
        ns = int(log_ns[k])
        yield ns, ch_view, TOPIC_VIEW, _encode({n: cols[n][k] for n in names}), k
        yield ns, ch_scene, TOPIC_SCENE, scene_update(view, k, timestamp(ns)), k


def _seconds_to_ns(t: NDArray[np.float64]) -> NDArray[np.int64]:
    return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def _write_merged(out: _Out, *streams: Iterator[_Record]) -> None:
    """Write the messages of streams that are each in time order, merged by time (ties: earlier streams first,
    then each stream's order)."""
    import heapq

    def tag(i: int, s: Iterator[_Record]) -> Iterator[tuple[int, int, int, _Record]]:
        for n, r in enumerate(s):
            yield r[0], i, n, r

    for _, _, _, (ns, ch, topic, data, seq) in heapq.merge(*(tag(i, s) for i, s in enumerate(streams))):
        out.add(ch, topic, ns, data, sequence=seq)


def _metadata_value(v: Any) -> str:
    def default(o: Any) -> Any:
        if dataclasses.is_dataclass(o) and not isinstance(o, type):
            return {f.name: getattr(o, f.name) for f in dataclasses.fields(o)}
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        return str(o)

    return json.dumps(v, default=default)


def _export_run(src: Path, out: _Out) -> tuple[int, dict[str, str]]:
    log = RunLog.load(src)
    k = log.steps
    ns = _seconds_to_ns(np.asarray(log.time, dtype=float))
    per_step: dict[str, NDArray[Any]] = {}
    per_boundary: dict[str, NDArray[Any]] = {}  # K + 1 rows: at each step's start and after the last step
    meta: dict[str, str] = {}
    for f in dataclasses.fields(log):
        v = getattr(log, f.name)
        if f.name == "events" or v is None:
            continue
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == k:
            per_step[f.name] = v
        elif isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == k + 1:
            per_boundary[f.name] = v
        else:
            meta[f.name] = _metadata_value(v)
    cols = {n: _json_column(a) for n, a in per_step.items()}
    props = {"step": {"type": "integer"}, **{n: _schema_of_array(a) for n, a in per_step.items()}}
    ch_run = out.channel(TOPIC_RUN, "fovmpc.RunLogStep", "json",
                         _object_schema("fovmpc.RunLogStep", "One control step of a fovmpc run log (RunLog; schema "
                                        "and units in fovmpc.runs.log). NaN is written as null.", props))

    def steps() -> Iterator[_Record]:
        for i in range(k):
            yield int(ns[i]), ch_run, TOPIC_RUN, _encode({"step": i, **{n: c[i] for n, c in cols.items()}}), i

    def boundary(name: str, a: NDArray[Any]) -> Iterator[_Record]:
        topic = f"{TOPIC_RUN}/{name}"
        ch = out.channel(topic, f"fovmpc.RunLogRow.{name}", "json",
                         _object_schema(f"fovmpc.RunLogRow.{name}", f"RunLog.{name}: row i at the start of step i, "
                                        "row K after the last step (log time: that step's time plus control_dt).",
                                        {"row": {"type": "integer"}, name: _schema_of_array(a)}))
        rows = _json_column(a)
        end_ns = int(ns[-1]) + int(round(log.info.control_dt * 1e9))
        for i in range(k + 1):
            yield (int(ns[i]) if i < k else end_ns), ch, topic, _encode({"row": i, name: rows[i]}), i

    def events() -> Iterator[_Record]:
        if not log.events:
            return
        ch = out.channel(TOPIC_EVENTS, "fovmpc.RunLogEvent", "json",
                         _object_schema("fovmpc.RunLogEvent", "An event of a run: a push (time in s).",
                                        {"time": _NUMBER, "kind": {"type": "string"}}))
        for j, e in enumerate(sorted(log.events)):
            yield int(_seconds_to_ns(np.array([e]))[0]), ch, TOPIC_EVENTS, _encode({"time": float(e), "kind": "push"}), j

    view = view_from_runlog(log, source=src.name)
    streams = [steps(), *(boundary(n, a) for n, a in per_boundary.items()), events(), _derived(view, out)]
    _write_merged(out, *streams)
    return k + len(log.events) + sum(a.shape[0] for a in per_boundary.values()), meta


def _export_lcm(src: Path, out: _Out) -> tuple[int, LcmEvents]:
    events = read_events(src)
    schemas: dict[type, bytes] = {}

    frame_cls = camera_frame_t

    def source() -> Iterator[tuple[int, int, str, bytes, int]]:
        n_img = n_ann = 0
        for ev in in_time_order(events.events):
            cls = type(ev.message)
            if cls not in schemas:
                schemas[cls] = json_schema_of_lcm(cls)
            ch = out.channel(ev.channel, f"fovmpc_lcm.{cls.__name__}", "json", schemas[cls])
            ns = ev.timestamp * 1000
            if cls is not frame_cls:
                yield ns, ch, ev.channel, _encode(lcm_json(ev.message)), ev.eventnum
                continue
            m = ev.message
            fields = lcm_json(m)
            fields["jpeg"] = []  # the image is on TOPIC_CAMERA_IMAGE
            yield ns, ch, ev.channel, _encode(fields), ev.eventnum
            if m.frame < 0:  # the node's announcement
                continue
            if m.jpeg_size > 0:
                ch_img = out.channel(TOPIC_CAMERA_IMAGE, *foxglove_schema("CompressedImage"))
                yield ns, ch_img, TOPIC_CAMERA_IMAGE, camera_image(m), n_img
                n_img += 1
            ch_ann = out.channel(TOPIC_CAMERA_ANNOTATIONS, *foxglove_schema("ImageAnnotations"))
            yield ns, ch_ann, TOPIC_CAMERA_ANNOTATIONS, camera_annotations(m), n_ann
            n_ann += 1

    streams: list[Iterator[_Record]] = [source()]
    try:
        view = view_from_events(events, source=src.name)
    except ValueError:
        view = None  # no telemetry or no truth to show: the source channels only
    if view is not None:
        streams.append(_derived(view, out))
    _write_merged(out, *streams)
    return len(events.events), events


def export_mcap(log: str | Path, out: str | Path) -> ExportReport:
    """Export a run log (NPZ) or a hil LCM log as MCAP (see the module docstring for the topics).

    Parameters
    ----------
    log : path
        ``run.npz``, ``repro``'s ``logs/*.npz`` or a hil log (``hil.lcmlog``).
    out : path
        The MCAP file (overwritten).

    Raises
    ------
    FileNotFoundError
        No such log.
    ValueError
        Neither a run log nor an LCM log.
    """
    src = Path(log)
    lcm_log = log_kind(src) == "hil"
    for module in ("mcap.writer", "foxglove.messages"):  # before the output file is opened
        optional_import(module, "viz", "fovmpc export")
    dst = Path(out)
    dst.parent.mkdir(parents=True, exist_ok=True)
    w = _Out(dst)
    meta: dict[str, dict[str, str]] = {}
    skipped: dict[str, int] = {}
    try:
        if lcm_log:
            n, events = _export_lcm(src, w)
            skipped = dict(sorted(events.skipped.items()))
            info = {"kind": "hil", "events": str(events.total)}
        else:
            n, run_meta = _export_run(src, w)
            if run_meta:
                meta["fovmpc.run_log"] = run_meta
            info = {"kind": "run"}
        meta["fovmpc.export"] = {"source": src.name, **info, "source_messages": str(n),
                                 "skipped": json.dumps(skipped)}
    except BaseException:
        w.close({})
        dst.unlink(missing_ok=True)  # no half-written export
        raise
    w.close(meta)
    return ExportReport(path=dst, kind=info["kind"], source_messages=n, messages=dict(sorted(w.counts.items())),
                        skipped=skipped)


def foxglove_layout() -> str:
    """The Foxglove layout of ``docs/foxglove_layout.json`` (JSON text): the 3-D scene, the margin and the
    barrier over time, and the solver status, fallback and safe-mode flags."""
    fl = optional_import("foxglove.layouts", "viz", "fovmpc export")
    def plot(title: str, series: list[tuple[str, str]]) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=lab, enabled=True, timestamp_method="receiveTime") for v, lab in series],
            show_legend=True, legend_display="top", is_synced=True, x_axis_val="timestamp"))

    scene = fl.ThreeDeePanel(title="field of view, quadrotor, robot", config=fl.ThreeDeeConfig(
        follow_tf=FRAME, topics={TOPIC_SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    status = fl.StateTransitionsPanel(title="solver", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=f"{TOPIC_VIEW}.{n}", label=lab, timestamp_method="receiveTime")
               for n, lab in (("status", "solver status (-1: no solve)"), ("fallback", "fallback"),
                              ("safe_mode", "safe mode"), ("dropout", "no fix"))],
        is_synced=True, show_points=False))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=plot("margin to the boundary (m)", [(f"{TOPIC_VIEW}.margin_m", "margin")])),
        fl.SplitItem(proportion=1, content=plot("barrier φ", [(f"{TOPIC_VIEW}.barrier", "barrier")])),
        fl.SplitItem(proportion=1, content=status),
    ])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=right)]))
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"
