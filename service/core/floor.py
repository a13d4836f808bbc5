"""Floor removal (paper §2.1): drop the points that lie on the floor plane.

The paper removes "the point group existing at a certain height", knowing the sensor's height.
Here the floor is a plane (given, or implied by the sensor's height, pitch and roll, see
``FloorPlane.from_sensor_pose``); a point is floor when it lies less than ``tolerance_mm``
above that plane (or below it).  Without a floor, heights are measured along the camera's -y
axis from the optical centre and nothing is removed.
"""

from __future__ import annotations

import numpy as np

from .backproject import PointGrid
from .frame import FloorPlane

__all__ = ["height_and_width_axes", "remove_floor"]


def height_and_width_axes(points: PointGrid, floor: FloorPlane | None) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel coordinates (mm, ``float32`` ``(H, W)``) along the up direction and along the
    horizontal direction across the view.

    With a floor, "up" is the floor's normal and the height is measured from the floor; "across"
    is the camera's x axis projected onto the floor.  Without a floor, up is -y and across is x.
    These are the axes of the size gate (§2.1: height in the y direction, width in the x direction).
    """
    if floor is None:
        return -points.y, points.x
    a, b, c = floor.a, floor.b, floor.c
    height = np.float32(a) * points.x + np.float32(b) * points.y + np.float32(c) * points.z
    height += np.float32(floor.d * 1000.0)
    across = np.array([1.0, 0.0, 0.0]) - a * floor.normal
    norm = float(np.linalg.norm(across))
    if norm < 1e-6:
        raise ValueError(
            "floor plane is perpendicular to the camera's x axis: the camera is rolled by 90 degrees"
        )
    ax, ay, az = (across / norm).astype(np.float32)
    width = ax * points.x + ay * points.y + az * points.z
    return height, width


def remove_floor(valid: np.ndarray, height_mm: np.ndarray, tolerance_mm: float) -> np.ndarray:
    """The valid mask without the floor: points less than ``tolerance_mm`` above the floor."""
    return valid & (height_mm >= tolerance_mm)
