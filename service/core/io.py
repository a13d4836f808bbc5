"""Readers for the files users keep: depth and colour images, and organized PCD clouds.

Every reader returns arrays in the conventions of :mod:`service.core.frame` (depth ``uint16``
millimetres with 0 = no reading, colour ``uint8`` RGB) and raises
:class:`~service.core.frame.FrameError` naming the file (or the upload), what was expected and
what was found.  Nothing here imports a web framework.

Notes
-----
- Images are decoded by OpenCV with ``IMREAD_UNCHANGED`` so that 16-bit depth keeps its values.
  Files are read into memory and decoded with ``cv2.imdecode``, the same code path as uploaded
  bytes; this also works for paths OpenCV's ``imread`` cannot open (non-ASCII on Windows).
  ``IMREAD_UNCHANGED`` ignores EXIF orientation, which is what registered colour needs.
- PCD files are parsed by pypcd4 (``ascii``, ``binary`` and ``binary_compressed``).  PCL writes a
  float-typed ``rgb`` field in ASCII files as the decimal *integer* of its bit pattern; pypcd4 would
  read that as a float value and lose the colour, so that column is re-read from the text here.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pypcd4 import PointCloud

from service.core.frame import FloorPlane, Frame, FrameError, Intrinsics

__all__ = [
    "PcdCloud",
    "decode_color_image",
    "decode_depth_image",
    "estimate_intrinsics",
    "frame_from_files",
    "frame_from_pcd",
    "read_color_image",
    "read_depth_image",
    "read_pcd",
]

PathLike = str | os.PathLike[str]

DEPTH_EXPECTED = "16-bit single-channel PNG or TIFF, millimetres"
COLOR_EXPECTED = "8-bit colour or gray image (PNG, JPEG, TIFF, ...)"

_INTEGER_TOKEN = re.compile(r"^\d+$")


# --------------------------------------------------------------------------------------------
# images
# --------------------------------------------------------------------------------------------


def _describe(image: np.ndarray) -> str:
    channels = 1 if image.ndim == 2 else image.shape[2]
    bits = {np.dtype(np.uint8): "8-bit", np.dtype(np.uint16): "16-bit"}.get(image.dtype, str(image.dtype))
    return f"{channels}-channel {bits} image of shape {image.shape}"


def _read_bytes(path: PathLike, expected: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise FrameError(f"{os.fspath(path)}: file not found (expected {expected})") from None
    except OSError as exc:
        raise FrameError(
            f"{os.fspath(path)}: cannot read file ({exc.strerror or exc}); expected {expected}"
        ) from None


def _decode(data: bytes, name: str, expected: str) -> np.ndarray:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise FrameError(f"{name}: expected image bytes ({expected}), got {type(data).__name__}")
    if len(data) == 0:
        raise FrameError(f"{name}: expected {expected}, found an empty file")
    try:
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise FrameError(f"{name}: expected {expected}, found data OpenCV cannot decode ({exc})") from None
    if image is None:
        raise FrameError(
            f"{name}: expected {expected}, found {len(data)} bytes that OpenCV cannot decode "
            "(not an image, or truncated)"
        )
    return np.asarray(image)


def decode_depth_image(data: bytes, name: str = "depth") -> np.ndarray:
    """Decode an encoded depth image held in memory (for instance an HTTP upload).

    Parameters
    ----------
    data : bytes
        The bytes of a 16-bit single-channel PNG or TIFF holding millimetres.
    name : str, optional
        What to call the data in error messages (a file or form-field name).

    Returns
    -------
    depth : ndarray of uint16, shape (H, W)
        Depth in millimetres, 0 = no reading.

    Raises
    ------
    FrameError
        If the bytes are not a decodable image, or the image is not 16-bit single-channel
        (8-bit, colour, float or signed images are refused rather than guessed at).
    """
    image = _decode(data, name, DEPTH_EXPECTED)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2 or image.dtype != np.uint16:
        hint = ""
        if image.dtype.kind == "f":
            hint = " (float depth, metres? save round(z * 1000) as uint16)"
        elif image.ndim == 2 and image.dtype == np.uint8:
            hint = " (8-bit depth has lost its millimetres)"
        elif image.ndim == 3 and image.dtype == np.uint8:
            hint = " (a colour image?)"
        raise FrameError(f"{name}: expected {DEPTH_EXPECTED}, found a {_describe(image)}{hint}")
    return np.ascontiguousarray(image)


def decode_color_image(data: bytes, name: str = "color") -> np.ndarray:
    """Decode an encoded colour image held in memory (for instance an HTTP upload).

    Parameters
    ----------
    data : bytes
        The bytes of an 8-bit image in any format OpenCV reads (PNG, JPEG, TIFF, ...).
    name : str, optional
        What to call the data in error messages.

    Returns
    -------
    color : ndarray of uint8, shape (H, W, 3)
        RGB (converted from OpenCV's BGR).  Gray images are replicated to three channels; an
        alpha channel is dropped.

    Raises
    ------
    FrameError
        If the bytes are not a decodable image, or the image is not 8-bit with 1, 3 or 4 channels.
    """
    image = _decode(data, name, COLOR_EXPECTED)
    if image.dtype != np.uint8:
        raise FrameError(f"{name}: expected {COLOR_EXPECTED}, found a {_describe(image)}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    raise FrameError(f"{name}: expected {COLOR_EXPECTED}, found a {_describe(image)}")


def read_depth_image(path: PathLike) -> np.ndarray:
    """Read a depth image file: 16-bit single-channel PNG or TIFF in millimetres.

    Parameters
    ----------
    path : str or os.PathLike
        The image file.

    Returns
    -------
    depth : ndarray of uint16, shape (H, W)
        Depth in millimetres, 0 = no reading.

    Raises
    ------
    FrameError
        If the file is missing or unreadable, or is not a 16-bit single-channel image; the
        message names the file, what was expected and what was found.
    """
    return decode_depth_image(_read_bytes(path, DEPTH_EXPECTED), name=os.fspath(path))


def read_color_image(path: PathLike) -> np.ndarray:
    """Read a colour image file as RGB.

    Parameters
    ----------
    path : str or os.PathLike
        The image file (8-bit PNG, JPEG, TIFF, ...; gray or BGRA accepted).

    Returns
    -------
    color : ndarray of uint8, shape (H, W, 3)
        RGB order.

    Raises
    ------
    FrameError
        If the file is missing or unreadable, or is not an 8-bit image with 1, 3 or 4 channels.
    """
    return decode_color_image(_read_bytes(path, COLOR_EXPECTED), name=os.fspath(path))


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
            raise FrameError(f"PcdCloud: points shape {self.points.shape} does not match depth {(h, w)}")
        if self.color is not None and self.color.shape != (h, w, 3):
            raise FrameError(f"PcdCloud: color shape {self.color.shape} does not match depth {(h, w)}")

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
        raise FrameError(f"{os.fspath(path)}: ASCII PCD has {len(tokens)} data lines, header says {n} points")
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
    FrameError
        If the file is missing or cannot be parsed, the cloud is unorganized (``HEIGHT 1``), a
        coordinate field is missing, or the colour field is not a 4-byte packed value.
    """
    name = os.fspath(path)
    if not Path(path).is_file():
        raise FrameError(f"{name}: file not found (expected an organized PCD file)")
    try:
        pc = PointCloud.from_path(Path(path))
    except Exception as exc:  # pypcd4 raises pydantic, numpy, lzf and struct errors alike
        raise FrameError(f"{name}: cannot parse as a PCD file ({type(exc).__name__}: {exc})") from None
    meta = pc.metadata
    h, w = int(meta.height), int(meta.width)
    if h <= 1:
        raise FrameError(
            f"{name}: organized PCD expected (height > 1, one point per depth pixel), "
            f"found an unorganized cloud of {meta.points} points (WIDTH {w}, HEIGHT {h})"
        )
    if meta.points != h * w or len(pc.pc_data) != h * w:
        raise FrameError(
            f"{name}: header says WIDTH {w} x HEIGHT {h} = {h * w} points, "
            f"POINTS {meta.points}, found {len(pc.pc_data)}"
        )
    fields = pc.fields
    missing = [c for c in ("x", "y", "z") if c not in fields]
    if missing:
        raise FrameError(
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
            raise FrameError(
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
        raise FrameError(f"estimate_intrinsics: degenerate cloud, {axis}/z is constant over the valid points")
    design = np.stack([coord, np.ones_like(coord)], axis=1)
    (f, c), *_ = np.linalg.lstsq(design, pixel, rcond=None)
    rms = float(np.sqrt(np.mean((pixel - (f * coord + c)) ** 2)))
    return float(f), float(c), rms


def estimate_intrinsics(points: np.ndarray, *, min_points: int = 100, max_rms_px: float = 0.5) -> Intrinsics:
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
    Intrinsics
        ``fx, fy, cx, cy`` in pixels.

    Raises
    ------
    FrameError
        If the shape is wrong, there are fewer than ``min_points`` valid points, the fit is
        degenerate or gives a non-positive focal length, or the residual exceeds ``max_rms_px``.

    Notes
    -----
    PCL's Kinect clouds fit to about 1e-5 px RMS; intrinsics are not stored in PCD files.
    """
    pts = np.asarray(points)
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[0] < 2 or pts.shape[1] < 2:
        raise FrameError(
            f"estimate_intrinsics: expected an organized cloud of shape (H, W, 3), got {pts.shape}"
        )
    pts = pts.astype(np.float64)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & (z > 0)
    count = int(valid.sum())
    if count < min_points:
        raise FrameError(f"estimate_intrinsics: needs at least {min_points} valid points, found {count}")
    v, u = np.nonzero(valid)
    fx, cx, rms_u = _fit_axis(x[valid] / z[valid], u.astype(np.float64), "x")
    fy, cy, rms_v = _fit_axis(y[valid] / z[valid], v.astype(np.float64), "y")
    if not (fx > 0 and fy > 0):
        raise FrameError(
            f"estimate_intrinsics: fit gives non-positive focal lengths fx={fx:.4g}, fy={fy:.4g}; "
            "the cloud is not in the camera frame (x right, y down, z forward)"
        )
    if max(rms_u, rms_v) > max_rms_px:
        raise FrameError(
            f"estimate_intrinsics: the cloud is not a pinhole projection of its pixel grid "
            f"(RMS residual {rms_u:.3g} px in u, {rms_v:.3g} px in v, limit {max_rms_px} px); "
            "pass the intrinsics explicitly"
        )
    return Intrinsics(fx, fy, cx, cy)


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------


def _frame(depth: np.ndarray, color: np.ndarray | None, what: str, **kwargs: Any) -> Frame:
    if color is not None and color.shape[:2] != depth.shape:
        raise FrameError(
            f"{what}: colour must be registered to depth with the same size, "
            f"got depth {depth.shape} (H, W) and colour {color.shape[:2]} (H, W)"
        )
    return Frame(depth=depth, color=color, **kwargs)


def frame_from_files(
    depth_path: PathLike,
    color_path: PathLike | None = None,
    *,
    intrinsics: Intrinsics,
    floor: FloorPlane | None = None,
    frame_id: str = "",
) -> Frame:
    """Build a frame from a depth image file and an optional registered colour image file.

    Parameters
    ----------
    depth_path : str or os.PathLike
        16-bit single-channel PNG or TIFF in millimetres.
    color_path : str or os.PathLike, optional
        8-bit colour image registered to the depth image (same height and width).
    intrinsics : Intrinsics
        Pinhole intrinsics of the depth image.
    floor : FloorPlane, optional
        The floor in the camera frame.
    frame_id : str, optional
        Identifier carried into the results.

    Returns
    -------
    Frame

    Raises
    ------
    FrameError
        From the readers, or if the colour and depth sizes differ (both shapes are named).
    """
    depth = read_depth_image(depth_path)
    color = read_color_image(color_path) if color_path is not None else None
    what = (
        f"{os.fspath(depth_path)} + {os.fspath(color_path)}"
        if color_path is not None
        else os.fspath(depth_path)
    )
    return _frame(depth, color, what, intrinsics=intrinsics, floor=floor, frame_id=frame_id)


def frame_from_pcd(
    path: PathLike,
    *,
    intrinsics: Intrinsics | None = None,
    floor: FloorPlane | None = None,
    frame_id: str = "",
) -> Frame:
    """Build a frame from an organized PCD file.

    Parameters
    ----------
    path : str or os.PathLike
        Organized PCD with ``x y z`` and optionally ``rgb`` / ``rgba``.
    intrinsics : Intrinsics, optional
        When None, estimated from the cloud with :func:`estimate_intrinsics`.
    floor : FloorPlane, optional
        The floor in the camera frame.
    frame_id : str, optional
        Identifier carried into the results.

    Returns
    -------
    Frame
        Depth ``round(z * 1000)`` mm and colour (or None) from the cloud.

    Raises
    ------
    FrameError
        From :func:`read_pcd`, or from :func:`estimate_intrinsics` when no intrinsics are given
        and the cloud is not a pinhole projection.
    """
    cloud = read_pcd(path)
    if intrinsics is None:
        try:
            intrinsics = estimate_intrinsics(cloud.points)
        except FrameError as exc:
            raise FrameError(f"{os.fspath(path)}: {exc}") from None
    return _frame(
        cloud.depth, cloud.color, os.fspath(path), intrinsics=intrinsics, floor=floor, frame_id=frame_id
    )
