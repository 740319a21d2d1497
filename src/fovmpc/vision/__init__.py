"""Vision: the ground robot's camera, a renderer of what it sees, and a fiducial detector (docs/vision.md).

A layer beside :mod:`fovmpc.sensors`; it imports only the layers below (config, checks, io, lazy) and
NumPy. OpenCV (and PyYAML for ROS calibration files) come with the extra ``vision`` and are imported at the
point of use (:func:`opencv`), so every module imports with the core alone.
"""

from __future__ import annotations

from types import ModuleType

from ..lazy import optional_import

__all__ = ["opencv"]


def opencv() -> ModuleType:
    """The ``cv2`` module, or :class:`fovmpc.lazy.MissingExtra` naming the extra ``vision``."""
    return optional_import("cv2", "vision", "fovmpc.vision")
