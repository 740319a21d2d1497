"""The fiducial on the quadrotor's belly and the vehicle's underside as the camera sees it.

Tag frame (OpenCV's marker frame, the one ``SOLVEPNP_IPPE_SQUARE`` uses): origin at the tag's centre, x to the
right of the printed marker, y up the printed marker, z out of the printed face. The tag is glued on the belly
face down, its x along the body's x: ``R_bt = diag(1, −1, −1)`` (body → tag columns), centre at
``(0, 0, −belly_depth)`` in the body frame (body: x forward, y left, z up; docs/design.md §1).

The object points of the black square, in the order ``SOLVEPNP_IPPE_SQUARE`` wants and
``cv2.aruco.ArucoDetector`` returns its corners (top-left, top-right, bottom-right, bottom-left of the printed
marker): ``(−s/2, s/2, 0), (s/2, s/2, 0), (s/2, −s/2, 0), (−s/2, −s/2, 0)``, ``s`` the black square's edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..checks import nonneg, positive

__all__ = ["FAMILIES", "R_BODY_TAG", "TagSpec", "VehicleShape", "tag_object_points"]

F = NDArray[np.float64]

#: family name → (OpenCV dictionary constant name, cells across the black square incl. its border)
FAMILIES: dict[str, tuple[str, int]] = {
    "tag16h5": ("DICT_APRILTAG_16h5", 6),
    "tag25h9": ("DICT_APRILTAG_25h9", 7),
    "tag36h10": ("DICT_APRILTAG_36h10", 8),
    "tag36h11": ("DICT_APRILTAG_36h11", 8),
}

#: body → tag rotation of a tag glued face down on the belly (columns: the tag's axes in the body frame).
R_BODY_TAG: F = np.diag([1.0, -1.0, -1.0])
R_BODY_TAG.setflags(write=False)


def tag_object_points(size: float) -> F:
    """The black square's corners in the tag frame (4, 3) m, in ``SOLVEPNP_IPPE_SQUARE``'s order."""
    h = 0.5 * positive("tag size", size)
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class TagSpec:
    """The fiducial.

    Parameters
    ----------
    size : float
        m, edge of the black square (AprilTag's and OpenCV's convention; not the white border).
    tag_id : int
        The id printed (the detector gates other ids out when told this one).
    family : str
        One of :data:`FAMILIES`.
    white_border_cells : float
        Width of the white quiet zone around the black square, in cells (≥ 1 for the detector).
    """

    size: float = 0.4
    tag_id: int = 0
    family: str = "tag36h11"
    white_border_cells: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", positive("TagSpec.size", self.size))
        if self.family not in FAMILIES:
            raise ValueError(f"TagSpec.family must be one of {', '.join(FAMILIES)}, got {self.family!r}")
        if isinstance(self.tag_id, bool) or not isinstance(self.tag_id, (int, np.integer)) or self.tag_id < 0:
            raise ValueError(f"TagSpec.tag_id must be a non-negative integer, got {self.tag_id!r}")
        object.__setattr__(self, "tag_id", int(self.tag_id))
        w = nonneg("TagSpec.white_border_cells", self.white_border_cells)
        if w < 1.0:
            raise ValueError(f"TagSpec.white_border_cells must be ≥ 1, got {self.white_border_cells!r}")
        object.__setattr__(self, "white_border_cells", w)

    @property
    def cells(self) -> int:
        """Cells across the black square (data cells plus the one-cell black border each side)."""
        return FAMILIES[self.family][1]

    @property
    def plate_size(self) -> float:
        """m, edge of the printed tag with its white border."""
        return self.size * (self.cells + 2.0 * self.white_border_cells) / self.cells


@dataclass(frozen=True)
class VehicleShape:
    """The quadrotor's underside, the dark shapes around the tag (an X quadrotor).

    Parameters
    ----------
    arm_length : float
        m, centre to rotor axis.
    rotor_radius : float
        m.
    body_half : float
        m, half-edge of the square body plate (at least the tag plate's half-edge, so the tag fits).
    arm_width : float
        m.
    belly_depth : float
        m, the tag plane below the centre of mass.
    """

    arm_length: float = 0.45
    rotor_radius: float = 0.15
    body_half: float = 0.28
    arm_width: float = 0.05
    belly_depth: float = 0.06

    def __post_init__(self) -> None:
        for k in ("arm_length", "rotor_radius", "body_half", "arm_width"):
            object.__setattr__(self, k, positive(f"VehicleShape.{k}", getattr(self, k)))
        object.__setattr__(self, "belly_depth", nonneg("VehicleShape.belly_depth", self.belly_depth, unit="m"))

    @classmethod
    def for_tag(cls, tag: TagSpec) -> VehicleShape:
        """A vehicle scaled to carry ``tag`` (the body plate 10 % wider than the tag plate)."""
        half = 0.55 * tag.plate_size
        return cls(arm_length=1.6 * half, rotor_radius=0.55 * half, body_half=half, arm_width=0.18 * half,
                   belly_depth=0.2 * half)

    @property
    def radius(self) -> float:
        """m, the vehicle's radius seen from below (rotor tips)."""
        return float(max(self.arm_length + self.rotor_radius, self.body_half * np.sqrt(2.0)))
