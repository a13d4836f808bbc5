"""Back-projection, floor removal and the exact 50 mm 3D-neighbour labelling (paper §2.1).

Two 4-neighbour pixels are joined when both have a reading, neither lies on the floor, and
their 3D Euclidean distance is below ``max_distance_mm``; a domain is a connected component of
that graph.  This is computed exactly (no edge is dropped or approximated) by a compiled kernel
(``_segment.pyx``) in two passes over the pixels:

1. each pixel is back-projected (``X = (u - cx) z / fx``, ``Y = (v - cy) z / fy``, ``Z = z``,
   mm; x right, y down, z forward), its height above the floor computed, and it is joined to
   its left and upper neighbours by union-find when they are closer than the limit;
2. the forest becomes domain labels, numbered by their first pixel in raster order, and every
   domain's pixel count, pixel box, extents along the up and across axes (the size gate's
   height and width, §2.1) and the sums of its points (for its centroid) are reduced.

The edge test is the one of the numpy labelling this kernel replaced, in float32: for two
pixels of one row, which share ``kv`` (``y = kv z``), ``dx^2 + (1 + kv^2) dz^2``; for two of
one column ``dy^2 + (1 + ku^2) dz^2``.  ``tests/test_labelling.py`` checks the partition
against a pixel-by-pixel flood fill in float64, and heights and statistics against numpy.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1: labelling of the depth image into domains whose
       neighbouring pixels differ by at most 50 mm.
.. [2] The paper's ref. [12], O. Hori, Labeling, in *Digital Image Processing*, CG-ARTS, 2004, pp.
       181-182.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _segment
from .backproject import ray_factors
from .floor import floor_axes
from .frame import FloorPlane, Intrinsics
from .kernels import require_kernel

__all__ = ["DomainStats", "Labelling", "in_dtype", "label_domains"]

_KERNEL_VERSION = 5
require_kernel(_segment, _KERNEL_VERSION)


def in_dtype(array: np.ndarray, dtype: type) -> np.ndarray:
    """``array`` in ``dtype``, the array itself when it already is (what the kernels take)."""
    return array if array.dtype == dtype else array.astype(dtype)


@dataclass(frozen=True, eq=False)
class DomainStats:
    """Per-domain measurements, each array parallel to ``domain`` (the domains' labels).

    ``box`` is int ``(n, 4)`` ``[x0, y0, x1, y1]`` inclusive pixel bounds; ``height_min`` ..
    ``width_max`` the extents (mm, float64) along the up and across axes
    (:func:`service.core.floor.floor_axes`); ``point_sum`` the sums of the domain's camera-frame
    points (mm, ``(n, 3)`` float64, x, y, z), so its centroid is ``point_sum / pixel_count``.
    """

    domain: np.ndarray
    pixel_count: np.ndarray
    box: np.ndarray
    height_min: np.ndarray
    height_max: np.ndarray
    width_min: np.ndarray
    width_max: np.ndarray
    point_sum: np.ndarray

    def __len__(self) -> int:
        return len(self.domain)

    @property
    def height_m(self) -> np.ndarray:
        return (self.height_max - self.height_min) / 1000.0

    @property
    def width_m(self) -> np.ndarray:
        return (self.width_max - self.width_min) / 1000.0

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``pixel_count``, ``box``, ``height_min``, ``height_max``, ``width_min``, ``width_max``
        as the compiled selections of ``_person.pyx`` take them: int64 and float64 (the
        labelling's own dtypes, so no copy; the kernels read strided arrays, such as the
        extents' columns of one ``(n, 4)`` array)."""
        return (
            in_dtype(self.pixel_count, np.int64),
            in_dtype(self.box, np.int64),
            in_dtype(self.height_min, np.float64),
            in_dtype(self.height_max, np.float64),
            in_dtype(self.width_min, np.float64),
            in_dtype(self.width_max, np.float64),
        )

    def subset(self, index: np.ndarray) -> DomainStats:
        """The measurements of ``index`` (positions into these arrays), in that order."""
        index = np.asarray(index, dtype=np.intp)
        return DomainStats(
            domain=self.domain[index],
            pixel_count=self.pixel_count[index],
            box=self.box[index],
            height_min=self.height_min[index],
            height_max=self.height_max[index],
            width_min=self.width_min[index],
            width_max=self.width_max[index],
            point_sum=self.point_sum[index],
        )


@dataclass(frozen=True, eq=False)
class Labelling:
    """The domains of one frame.

    ``labels`` is int32 ``(H, W)``: the domain of every pixel, ``0 .. n_domains-1`` numbered by
    first pixel in raster order, ``-1`` where there is no reading or the floor was removed.
    ``height`` is float32 ``(H, W)``: every pixel's height in mm, above the floor when there is
    one, else along the camera's -y.  ``n_readings`` counts the pixels with a reading in range
    (on the floor or not) and ``reading_box`` their bounding box ``(x0, y0, x1, y1)`` (all -1
    without any): registered depth images often have no reading along their borders, so a
    person cut by the view is cut at this box.  ``stats`` measures every domain (``stats.domain`` is
    ``arange(n_domains)``).
    """

    labels: np.ndarray
    height: np.ndarray
    n_readings: int
    reading_box: tuple[int, int, int, int]
    stats: DomainStats

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.labels.shape[0]), int(self.labels.shape[1]))

    @property
    def n_domains(self) -> int:
        return len(self.stats)

    def domain_mask(self, domain: int, box: tuple[int, int, int, int]) -> np.ndarray:
        """Boolean mask of one domain inside the pixel box ``(x0, y0, x1, y1)`` (inclusive)."""
        x0, y0, x1, y1 = box
        return self.labels[y0 : y1 + 1, x0 : x1 + 1] == domain


def label_domains(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: FloorPlane | None = None,
    *,
    max_distance_mm: float = 50.0,
    max_depth_mm: int = 8000,
    floor_tolerance_mm: float = 50.0,
) -> Labelling:
    """Label a depth image into domains of 3D neighbours closer than ``max_distance_mm``.

    Parameters
    ----------
    depth : ndarray of uint16, shape (H, W)
        Depth in millimetres; 0 and readings beyond ``max_depth_mm`` are no reading.
    intrinsics : Intrinsics
        Pinhole intrinsics of the depth image.
    floor : FloorPlane, optional
        Points less than ``floor_tolerance_mm`` above it are removed (§2.1) and heights are
        measured from it; without it nothing is removed and heights run along -y.
    max_distance_mm : float
        The labelling distance (§2.1: 50 mm); neighbours must be strictly closer.
    max_depth_mm : int
        Readings beyond this are ignored (at most 65535).
    floor_tolerance_mm : float
        Height below which a point is floor.

    Returns
    -------
    Labelling
        Labels, heights and the statistics of every domain.

    Raises
    ------
    ValueError
        If ``depth`` is not a 2-D uint16 array or a parameter is out of range.
    """
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype != np.uint16:
        raise ValueError(
            f"depth must be a uint16 (H, W) array, got {getattr(depth, 'dtype', type(depth).__name__)} "
            f"shape {getattr(depth, 'shape', None)}"
        )
    if not max_distance_mm > 0:
        raise ValueError(f"max_distance_mm must be > 0, got {max_distance_mm}")
    if not 0 < max_depth_mm:
        raise ValueError(f"max_depth_mm must be > 0, got {max_depth_mm}")
    if depth.size >= np.iinfo(np.int32).max:
        raise ValueError(f"depth has {depth.size} pixels: at most {np.iinfo(np.int32).max - 1}")
    depth = np.ascontiguousarray(depth)
    rows, cols = depth.shape
    ku, kv = ray_factors((rows, cols), intrinsics)
    row_scale = (1 + kv * kv).astype(np.float32).reshape(-1)
    column_scale = (1 + ku * ku).astype(np.float32).reshape(-1)
    up, across = floor_axes(floor)
    limit = np.float32(max_distance_mm) ** 2

    labels = np.empty((rows, cols), dtype=np.int32)
    height = np.empty((rows, cols), dtype=np.float32)
    n_readings, reading_box, pixel_count, box, extents, point_sum = _segment.segment(
        depth, ku.reshape(-1), kv.reshape(-1), row_scale, column_scale, up, across, floor is not None,
        float(floor_tolerance_mm), min(int(max_depth_mm), 65535), float(limit), labels, height,
    )  # fmt: skip
    wide = extents.astype(np.float64)
    return Labelling(
        labels=labels,
        height=height,
        n_readings=int(n_readings),
        reading_box=tuple(int(v) for v in reading_box),  # type: ignore[arg-type]
        stats=DomainStats(
            domain=np.arange(len(pixel_count)),
            pixel_count=pixel_count,
            box=box.astype(np.intp),
            height_min=wide[:, 0],
            height_max=wide[:, 1],
            width_min=wide[:, 2],
            width_max=wide[:, 3],
            point_sum=point_sum,
        ),
    )
