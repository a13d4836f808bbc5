"""Organized PCD clouds: reading them, and recovering the intrinsics of their pixel grid.

The one PCD reader of the project: the client replays PCD files with it (``replay:FILE.pcd``)
and the service reads them through :mod:`service.core.io`, which turns :class:`PcdError` into its
``FrameError``.  Depth is ``round(z * 1000)`` millimetres (uint16, 0 = no reading), colour
``uint8`` RGB, as the wire frame carries them.

Notes
-----
PCD files are parsed by pypcd4 (``ascii``, ``binary`` and ``binary_compressed``).  PCL writes a
float-typed ``rgb`` field in ASCII files as the decimal *integer* of its bit pattern; pypcd4 would
read that as a float value and lose the colour, so that column is re-read from the text here.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pypcd4 import PointCloud

from .base import CameraIntrinsics

__all__ = ["PcdCloud", "PcdError", "estimate_intrinsics", "read_pcd"]

PathLike = str | os.PathLike[str]

_INTEGER_TOKEN = re.compile(r"^\d+$")


class PcdError(ValueError):
    """A PCD file that cannot be read as an organized cloud, or a cloud whose intrinsics cannot
    be recovered; the message names the file and what was expected."""


# --------------------------------------------------------------------------------------------
# PCD
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PcdCloud:
    """An organized point cloud read from a PCD file.

    Attributes
    ----------
    points : ndarray of float32, shape (H, W, 3)
        x, y, z in metres in the camera frame (x right, y down, z forward); NaN where invalid.
    depth : ndarray of uint16, shape (H, W)
        ``round(z * 1000)`` in millimetres; 0 where z is NaN, not positive or over 65535 mm.
    color : ndarray of uint8, shape (H, W, 3), or None
        RGB unpacked from an ``rgb`` or ``rgba`` field, or None when the file has neither.
    """

    points: np.ndarray
    depth: np.ndarray
    color: np.ndarray | None = None

    def __post_init__(self) -> None:
        h, w = self.depth.shape
        if self.points.shape != (h, w, 3):
            raise PcdError(f"PcdCloud: points shape {self.points.shape} does not match depth {(h, w)}")
        if self.color is not None and self.color.shape != (h, w, 3):
            raise PcdError(f"PcdCloud: color shape {self.color.shape} does not match depth {(h, w)}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return (int(self.depth.shape[0]), int(self.depth.shape[1]))


def _depth_mm(z: np.ndarray) -> np.ndarray:
    """``round(z * 1000)`` as uint16; 0 where NaN, non-positive or beyond 65535 mm.

    The product is taken in float32, as ``tools/pcd_to_png.py`` does, so that PCDs and the PNGs
    exported from them agree exactly (float64 differs by 1 mm at a few exact-half cases).
    """
    with np.errstate(invalid="ignore", over="ignore"):
        mm = np.round(z.astype(np.float32) * np.float32(1000.0))
        valid = np.isfinite(mm) & (mm > 0) & (mm <= 65535)
    return np.where(valid, mm, 0).astype(np.uint16)


def _unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """PCL packing: ``r = (v >> 16) & 255``, ``g = (v >> 8) & 255``, ``b = v & 255`` (alpha dropped)."""
    v = packed.astype(np.uint32, copy=False)
    rgb = np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], axis=-1)
    return rgb.astype(np.uint8)


def _ascii_packed_column(path: PathLike, column: int, n: int) -> np.ndarray:
    """Re-read a packed colour column of an ASCII PCD as uint32 bit patterns.

    PCL writes float ``rgb`` as the integer value of its bits; other writers print the float.
    Integer tokens are taken as bit patterns, anything else as a float32 whose bits are the colour.
    """
    with open(path, "rb") as fp:
        for raw in fp:
            if raw.strip().upper().startswith(b"DATA"):
                break
        tokens = [line.split()[column] for line in fp.read().decode("ascii").splitlines() if line.strip()]
    if len(tokens) != n:
        raise PcdError(f"{os.fspath(path)}: ASCII PCD has {len(tokens)} data lines, header says {n} points")
    out = np.empty(n, dtype=np.uint32)
    for i, token in enumerate(tokens):
        if _INTEGER_TOKEN.match(token):
            out[i] = int(token) & 0xFFFFFFFF
        else:
            out[i] = np.array(float(token), dtype=np.float32).view(np.uint32)
    return out


def read_pcd(path: PathLike) -> PcdCloud:
    """Read an organized PCD file (``ascii``, ``binary`` or ``binary_compressed``).

    Parameters
    ----------
    path : str or os.PathLike
        The PCD file.  Fields ``x y z`` are required; a packed ``rgb`` or ``rgba`` field (4 bytes,
        stored as float32 as PCL does, or as uint32) gives the colour.  Other fields are ignored.

    Returns
    -------
    PcdCloud
        Points in metres, depth in millimetres and colour (or None), all of shape (H, W, ...).

    Raises
    ------
    PcdError
        If the file is missing or cannot be parsed, the cloud is unorganized (``HEIGHT 1``), a
        coordinate field is missing, or the colour field is not a 4-byte packed value.
    """
    name = os.fspath(path)
    if not Path(path).is_file():
        raise PcdError(f"{name}: file not found (expected an organized PCD file)")
    try:
        pc = PointCloud.from_path(Path(path))
    except Exception as exc:  # pypcd4 raises pydantic, numpy, lzf and struct errors alike
        raise PcdError(f"{name}: cannot parse as a PCD file ({type(exc).__name__}: {exc})") from None
    meta = pc.metadata
    h, w = int(meta.height), int(meta.width)
    if h <= 1:
        raise PcdError(
            f"{name}: organized PCD expected (height > 1, one point per depth pixel), "
            f"found an unorganized cloud of {meta.points} points (WIDTH {w}, HEIGHT {h})"
        )
    if meta.points != h * w or len(pc.pc_data) != h * w:
        raise PcdError(
            f"{name}: header says WIDTH {w} x HEIGHT {h} = {h * w} points, "
            f"POINTS {meta.points}, found {len(pc.pc_data)}"
        )
    fields = pc.fields
    missing = [c for c in ("x", "y", "z") if c not in fields]
    if missing:
        raise PcdError(
            f"{name}: PCD fields x y z required, missing {' '.join(missing)} (found {' '.join(fields)})"
        )
    data = pc.pc_data
    points = np.stack([np.asarray(data[c], dtype=np.float32).reshape(h, w) for c in "xyz"], axis=-1)
    points = np.ascontiguousarray(points)

    color = None
    for cname in ("rgb", "rgba"):
        if cname not in fields:
            continue
        column = np.asarray(data[cname])
        if column.dtype.itemsize != 4:
            raise PcdError(
                f"{name}: field {cname} must be one packed 4-byte value (F 4 or U 4), found {column.dtype}"
            )
        if meta.data.value == "ascii" and column.dtype.kind == "f":
            packed = _ascii_packed_column(path, fields.index(cname), h * w)
        else:
            packed = np.ascontiguousarray(column).view(np.uint32)
        color = _unpack_rgb(packed.reshape(h, w))
        break
    return PcdCloud(points=points, depth=_depth_mm(points[..., 2]), color=color)


# --------------------------------------------------------------------------------------------
# intrinsics
# --------------------------------------------------------------------------------------------


def _fit_axis(coord: np.ndarray, pixel: np.ndarray, axis: str) -> tuple[float, float, float]:
    """Fit ``pixel = f * coord + c`` by least squares; return ``f, c`` and the RMS residual (px)."""
    spread = float(np.ptp(coord))
    if spread < 1e-9:
        raise PcdError(f"estimate_intrinsics: degenerate cloud, {axis}/z is constant over the valid points")
    design = np.stack([coord, np.ones_like(coord)], axis=1)
    (f, c), *_ = np.linalg.lstsq(design, pixel, rcond=None)
    rms = float(np.sqrt(np.mean((pixel - (f * coord + c)) ** 2)))
    return float(f), float(c), rms


def estimate_intrinsics(
    points: np.ndarray, *, min_points: int = 100, max_rms_px: float = 0.5
) -> CameraIntrinsics:
    """Recover pinhole intrinsics from an organized cloud.

    Fits ``u = fx * x / z + cx`` and ``v = fy * y / z + cy`` (the inverse of
    ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``) by least squares over the valid points,
    where ``u`` is the column and ``v`` the row of the point in the organized cloud.

    Parameters
    ----------
    points : ndarray, shape (H, W, 3)
        Organized cloud in the camera frame; NaN, infinite or non-positive z marks invalid points.
    min_points : int, optional
        Fewest valid points accepted.
    max_rms_px : float, optional
        Largest RMS residual, in pixels, of either fit; above it the cloud is not a pinhole
        projection of its own pixel grid (for instance it was transformed or resampled).

    Returns
    -------
    CameraIntrinsics
        ``fx, fy, cx, cy`` in pixels.

    Raises
    ------
    PcdError
        If the shape is wrong, there are fewer than ``min_points`` valid points, the fit is
        degenerate or gives a non-positive focal length, or the residual exceeds ``max_rms_px``.

    Notes
    -----
    PCL's Kinect clouds fit to about 1e-5 px RMS; intrinsics are not stored in PCD files.
    """
    pts = np.asarray(points)
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[0] < 2 or pts.shape[1] < 2:
        raise PcdError(
            f"estimate_intrinsics: expected an organized cloud of shape (H, W, 3), got {pts.shape}"
        )
    pts = pts.astype(np.float64)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & (z > 0)
    count = int(valid.sum())
    if count < min_points:
        raise PcdError(f"estimate_intrinsics: needs at least {min_points} valid points, found {count}")
    v, u = np.nonzero(valid)
    fx, cx, rms_u = _fit_axis(x[valid] / z[valid], u.astype(np.float64), "x")
    fy, cy, rms_v = _fit_axis(y[valid] / z[valid], v.astype(np.float64), "y")
    if not (fx > 0 and fy > 0):
        raise PcdError(
            f"estimate_intrinsics: fit gives non-positive focal lengths fx={fx:.4g}, fy={fy:.4g}; "
            "the cloud is not in the camera frame (x right, y down, z forward)"
        )
    if max(rms_u, rms_v) > max_rms_px:
        raise PcdError(
            f"estimate_intrinsics: the cloud is not a pinhole projection of its pixel grid "
            f"(RMS residual {rms_u:.3g} px in u, {rms_v:.3g} px in v, limit {max_rms_px} px); "
            "pass the intrinsics explicitly"
        )
    return CameraIntrinsics(fx, fy, cx, cy)
