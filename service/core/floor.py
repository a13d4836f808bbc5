"""Floor removal (paper §2.1): the axes that the floor defines.

The paper removes "the point group existing at a certain height", knowing the sensor's height.
Here the floor is a plane (given, fitted in the frame, or implied by the sensor's height, pitch
and roll, see ``FloorPlane.from_sensor_pose``); a point is floor when it lies less than
``DetectorConfig.floor_tolerance_mm`` above that plane (or below it).  The labelling kernel
(``labelling.label_domains``) measures every pixel along the two axes returned here and drops
the floor points.  Without a floor, heights are measured along the camera's -y axis from the
optical centre and nothing is removed.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1: removal of the floor before labelling.
"""

from __future__ import annotations

import numpy as np

from .frame import FloorPlane

__all__ = ["floor_axes"]


def floor_axes(floor: FloorPlane | None) -> tuple[np.ndarray, np.ndarray]:
    """The up axis ``(a, b, c, d_mm)`` and the across axis ``(ax, ay, az)``, float32.

    A point ``(x, y, z)`` (mm) lies ``a x + b y + c z + d_mm`` above the floor and
    ``ax x + ay y + az z`` across the view: the floor's unit normal and its offset in mm, and
    the camera's x axis projected onto the floor and normalised.  These are the axes of the
    size gate (§2.1: height in the y direction, width in the x direction).  Without a floor
    both are zero (the kernel then measures height as -y and width as x).

    Raises
    ------
    ValueError
        If the floor's normal is the camera's x axis (the camera rolled by 90 degrees).
    """
    if floor is None:
        return np.zeros(4, dtype=np.float32), np.zeros(3, dtype=np.float32)
    up = np.array([floor.a, floor.b, floor.c, floor.d * 1000.0]).astype(np.float32)
    across = np.array([1.0, 0.0, 0.0]) - floor.a * floor.normal
    norm = float(np.linalg.norm(across))
    if norm < 1e-6:
        raise ValueError(
            "floor plane is perpendicular to the camera's x axis: the camera is rolled by 90 degrees"
        )
    return up, (across / norm).astype(np.float32)
