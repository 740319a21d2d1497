"""A log file of either kind → what it is and its :class:`~fovmpc.viz.view.RunView`: a run log (NPZ, ``fovmpc
run``'s ``run.npz``, ``repro``'s ``logs/*.npz``) or a hil LCM event log.

Above both readers (:mod:`~fovmpc.viz.view` for run logs, :mod:`~fovmpc.viz.lcmlog` for LCM logs), so that
neither imports the other's caller.
"""

from __future__ import annotations

from pathlib import Path

from ..runs.log import RunLog
from .view import RunView, view_from_runlog

__all__ = ["load_view", "log_kind"]

_LCM_SYNC = b"\xed\xa1\xda\x01"  # first word of every event of an LCM log
_NPZ_MAGIC = b"PK\x03\x04"


def log_kind(path: str | Path) -> str:
    """``"hil"`` for an LCM event log, ``"run"`` for a run log (NPZ), from the file's first bytes.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Neither kind.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such log: {p}")
    with open(p, "rb") as fh:
        head = fh.read(4)
    if head == _LCM_SYNC:
        return "hil"
    if head == _NPZ_MAGIC:
        return "run"
    raise ValueError(f"{p} is neither a run log (NPZ) nor an LCM log")


def load_view(path: str | Path) -> RunView:
    """The view of a log file: a run log (``run.npz``, ``repro``'s ``logs/*.npz``) or a hil LCM log.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Neither a run log nor an LCM log, or one that cannot be shown (see :meth:`RunLog.load
        <fovmpc.runs.log.RunLog.load>` and :func:`~fovmpc.viz.lcmlog.view_from_events`).
    """
    p = Path(path)
    if log_kind(p) == "hil":
        from .lcmlog import read_events, view_from_events  # the LCM side (fovmpc.realtime) only when needed

        return view_from_events(read_events(p), source=p.name)
    log = RunLog.load(p)
    return view_from_runlog(log, source=f"{log.info.scenario} ({log.info.plant}): {p.name}")
