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
- PCD files are read by the client's reader (:mod:`client.capture.pcd`), the one PCD reader of the
  project, with its errors turned into ``FrameError`` here.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from client.capture import pcd
from client.capture.pcd import PcdCloud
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
# PCD (the client's reader, client.capture.pcd, with the service's error and intrinsics types)
# --------------------------------------------------------------------------------------------


def read_pcd(path: PathLike) -> PcdCloud:
    """:func:`client.capture.pcd.read_pcd`, raising :class:`~service.core.frame.FrameError`."""
    try:
        return pcd.read_pcd(path)
    except pcd.PcdError as exc:
        raise FrameError(str(exc)) from None


def estimate_intrinsics(points: np.ndarray, *, min_points: int = 100, max_rms_px: float = 0.5) -> Intrinsics:
    """:func:`client.capture.pcd.estimate_intrinsics` as :class:`~service.core.frame.Intrinsics`,
    raising :class:`~service.core.frame.FrameError`."""
    try:
        camera = pcd.estimate_intrinsics(points, min_points=min_points, max_rms_px=max_rms_px)
    except pcd.PcdError as exc:
        raise FrameError(str(exc)) from None
    return Intrinsics(*camera.as_tuple())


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
