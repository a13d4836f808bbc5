"""Back-projection of a depth image to camera coordinates (paper §2, the x/y/z axes of §2).

A pixel ``(v, u)`` with depth ``z`` mm becomes ``X = (u - cx) z / fx``, ``Y = (v - cy) z / fy``,
``Z = z`` in millimetres: x right, y down, z forward.  The labelling kernel back-projects each
pixel itself with the ray factors of :func:`ray_factors`; :func:`backproject` gives the same
points as arrays, for the stages that need points of a few pixels and for tests.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2: the camera frame (x right, y down, z forward) the
       domains are measured in.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .frame import Intrinsics

__all__ = ["PointGrid", "backproject", "ray_factors"]


@dataclass(frozen=True, eq=False)
class PointGrid:
    """Camera coordinates of every pixel, each ``float32`` ``(H, W)`` in mm, the valid mask, and
    the ray factors ``ku`` ``(1, W)`` and ``kv`` ``(H, 1)`` with ``x = ku z`` and ``y = kv z``."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    valid: np.ndarray
    ku: np.ndarray
    kv: np.ndarray


@lru_cache(maxsize=16)
def ray_factors(shape: tuple[int, int], intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """``ku`` float32 ``(1, W)`` and ``kv`` float32 ``(H, 1)`` (read-only, cached): ``x = ku z``,
    ``y = kv z``."""
    height, width = shape
    ku = ((np.arange(width, dtype=np.float32) - intrinsics.cx) / intrinsics.fx)[None, :]
    kv = ((np.arange(height, dtype=np.float32) - intrinsics.cy) / intrinsics.fy)[:, None]
    ku.setflags(write=False)
    kv.setflags(write=False)
    return ku, kv


def backproject(depth: np.ndarray, intrinsics: Intrinsics, *, max_depth_mm: int = 8000) -> PointGrid:
    """Camera coordinates of a ``uint16`` depth image (mm); readings of 0 or beyond
    ``max_depth_mm`` are invalid."""
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise ValueError(f"depth must be uint16 (H, W), got dtype {depth.dtype} shape {depth.shape}")
    ku, kv = ray_factors((int(depth.shape[0]), int(depth.shape[1])), intrinsics)
    valid = (depth > 0) & (depth <= max_depth_mm)
    z = depth.astype(np.float32)
    return PointGrid(x=ku * z, y=kv * z, z=z, valid=valid, ku=ku, kv=kv)
