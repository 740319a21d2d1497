"""Output files that are never half-written, and input paths that are what they claim to be.

Every file writer of the package goes through :func:`atomic_write_bytes` (or its text, JSON and ``.npz``
forms): the data goes to a temporary file in the same directory, is flushed to disk, and replaces the
target with ``os.replace`` — a single rename, so a reader (or a run killed at any point of the save) sees
either the previous complete file or the new complete one, never a truncated one.

A run that writes several files marks its output incomplete first (:func:`mark_incomplete`, a
``NAME.incomplete`` file beside the result); writing the result removes the marker, so a killed run leaves
the marker behind.
"""

from __future__ import annotations

import io
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

__all__ = [
    "INCOMPLETE_SUFFIX",
    "atomic_savez",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_input_file",
    "check_output_dir",
    "mark_incomplete",
]

INCOMPLETE_SUFFIX = ".incomplete"
"""Suffix of the marker :func:`mark_incomplete` writes beside a result."""


def _marker(path: Path) -> Path:
    return path.with_name(path.name + INCOMPLETE_SUFFIX)


def check_output_dir(path: str | os.PathLike[str], what: str = "--out") -> Path:
    """Create the output directory ``path`` (and its parents) and check it is writable.

    Raises
    ------
    ValueError
        One line naming ``what`` and the path: a file (or FIFO) where the directory should be, or a
        directory that cannot be created or written.
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ValueError(f"{what}: {str(p)!r} exists and is not a directory") from None
    except NotADirectoryError:
        raise ValueError(f"{what}: {str(p)!r} is under a file, not a directory") from None
    except OSError as exc:
        raise ValueError(f"{what}: cannot create {str(p)!r}: {exc.strerror}") from None
    if not p.is_dir():
        raise ValueError(f"{what}: {str(p)!r} exists and is not a directory")
    if not os.access(p, os.W_OK | os.X_OK):
        raise ValueError(f"{what}: {str(p)!r} is not writable")
    return p


def check_input_file(path: str | os.PathLike[str], what: str = "FILE", max_bytes: int = 16 << 20) -> Path:
    """``path`` as a regular, readable file of at most ``max_bytes`` bytes (FIFOs, devices and
    directories are refused before anything opens them, so a FIFO cannot hang the reader).

    Raises
    ------
    ValueError
        One line naming ``what`` and the path.
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ValueError(f"{what}: no such file {str(p)!r}") from None
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {str(p)!r}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{what}: {str(p)!r} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{what}: {str(p)!r} is not a regular file (a FIFO, socket or device)")
    if st.st_size > max_bytes:
        raise ValueError(f"{what}: {str(p)!r} is {st.st_size} bytes, more than the limit of {max_bytes}")
    if not os.access(p, os.R_OK):
        raise ValueError(f"{what}: {str(p)!r} is not readable")
    return p


def mark_incomplete(path: str | os.PathLike[str]) -> Path:
    """Write the marker ``PATH.incomplete`` (the run that will write ``path`` has not finished)."""
    m = _marker(Path(path))
    m.parent.mkdir(parents=True, exist_ok=True)
    m.write_text("this run did not finish: its results are missing or from an earlier run\n", encoding="utf-8")
    return m


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, ``os.replace``); removes the
    :func:`mark_incomplete` marker of ``path``.

    Raises
    ------
    ValueError
        ``path`` is a directory, or its directory cannot be written (one line naming the path).
    """
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"cannot write {str(p)!r}: it is a directory")
    fd = -1
    tmp = ""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        with os.fdopen(fd, "wb") as f:
            fd = -1
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
        tmp = ""
    except OSError as exc:
        raise ValueError(f"cannot write {str(p)!r}: {exc.strerror or exc}") from None
    finally:
        if fd >= 0:
            os.close(fd)
        if tmp:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    try:
        _marker(p).unlink()
    except FileNotFoundError:
        pass
    return p


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike[str], obj: Any, sort_keys: bool = False) -> Path:
    """:func:`atomic_write_text` of ``json.dumps(obj, indent=2, sort_keys=sort_keys)`` and a newline."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=sort_keys) + "\n")


def atomic_savez(path: str | os.PathLike[str], compressed: bool = False, **arrays: Any) -> Path:
    """``numpy.savez`` (or ``savez_compressed``) of ``arrays`` to ``path``, atomically."""
    import numpy as np

    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())
