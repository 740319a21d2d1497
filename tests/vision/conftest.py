"""Shared renderers (the distortion map of a camera is computed once per session)."""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("cv2")

from fovmpc.config import FieldOfView  # noqa: E402
from fovmpc.vision.camera import Camera  # noqa: E402
from fovmpc.vision.render import Renderer  # noqa: E402
from fovmpc.vision.tag import TagSpec  # noqa: E402


@pytest.fixture(scope="session")
def lab() -> tuple[Camera, TagSpec, FieldOfView]:
    cam = dataclasses.replace(Camera.lab(), read_noise=1.0)
    tag = TagSpec(0.15, 7)
    return cam, tag, FieldOfView.from_camera(cam, Renderer(cam, tag).vehicle.radius, 10.0, 2.0, 4.0)


@pytest.fixture(scope="session")
def paper() -> tuple[Camera, TagSpec, FieldOfView]:
    cam = dataclasses.replace(Camera.paper(), read_noise=1.0)
    tag = TagSpec(0.4, 3)
    return cam, tag, FieldOfView.from_camera(cam, Renderer(cam, tag).vehicle.radius, 10.0, 16.0, 19.0)
