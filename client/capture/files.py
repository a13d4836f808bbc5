"""Replay of ordinary files: depth/colour image pairs and organized PCD clouds.

Image pairs
-----------
A directory laid out one of two ways (colour optional, matched by name):

- ``DIR/depth/NAME.png`` with ``DIR/color/NAME.*`` or ``DIR/rgb/NAME.*`` (Open3D, TUM-style);
- ``DIR/NAME_depth*.png`` with ``DIR/NAME_rgb.*`` or ``DIR/NAME_color.*`` (``fcm-people``'s
  fixtures and ``tools/pcd_to_png.py``);

or one depth image file (its colour found by the same rules).  Depth is a 16-bit image of
``depth_unit_mm`` millimetres per unit (1 by default; TUM's 1/5000 m is 0.2); colour must be
registered to it (same size).  Image files carry no intrinsics: give them.  Images are read with
OpenCV when it is installed; without it, PNGs with the client's own decoder (JPEG, TIFF and
others then need OpenCV).  The decoder first came first, but on PNGs filtered Average or Paeth
(most writers' choice) it takes about 1 s per VGA image against OpenCV's 10 ms.

PCD
---
Organized ``.pcd`` clouds (one file, or a directory of them) are read by the service's own
reader (``service.core.io``: pypcd4 + its intrinsics estimate), so PCD replay needs the full
``fcm-people`` install; without it the source says so.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, Pacer
from .png import PngError, decode_png

__all__ = ["ImagePairSource", "PcdSource", "find_image_pairs"]

_IMAGE_EXT = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".ppm", ".pgm", ".bmp")
_DEPTH_SUFFIX = re.compile(r"^(?P<stem>.*?)[_-]depth(?:[_-].*)?$", re.IGNORECASE)


def _colour_for(depth: Path) -> Path | None:
    name = depth.stem
    parent = depth.parent
    candidates: list[Path] = []
    if parent.name.lower() == "depth":
        for sub in ("color", "colour", "rgb", "image"):
            candidates += [parent.parent / sub / f"{name}{ext}" for ext in _IMAGE_EXT]
    match = _DEPTH_SUFFIX.match(name)
    if match:
        stem = match.group("stem")
        for tag in ("rgb", "color", "colour"):
            candidates += [parent / f"{stem}_{tag}{ext}" for ext in _IMAGE_EXT]
    return next((c for c in candidates if c.is_file()), None)


def find_image_pairs(path: str | os.PathLike[str]) -> list[tuple[Path, Path | None]]:
    """The ``(depth, colour or None)`` files under ``path`` in name order (rules in the module doc)."""
    root = Path(path)
    if root.is_file():
        return [(root, _colour_for(root))]
    if not root.is_dir():
        raise CaptureError(f"replay: {root} is neither a file nor a directory")
    depth_dir = root / "depth"
    if depth_dir.is_dir():
        depths = sorted(p for p in depth_dir.iterdir() if p.suffix.lower() in _IMAGE_EXT)
    else:
        depths = sorted(
            p for p in root.iterdir() if p.suffix.lower() in _IMAGE_EXT and _DEPTH_SUFFIX.match(p.stem)
        )
    if not depths:
        raise CaptureError(
            f"replay: no depth images in {root}",
            "expected depth/NAME.png (+ color/NAME.*) or NAME_depth.png (+ NAME_rgb.*)",
        )
    return [(d, _colour_for(d)) for d in depths]


def read_image(path: Path, what: str = "replay") -> np.ndarray:
    """An image file as numpy (colour as RGB, alpha dropped), exactly as stored (16-bit stays
    16-bit): OpenCV when it is installed, else the client's PNG reader (PNG only, and slow on
    rows filtered Average or Paeth, see :mod:`client.capture.png`).  ``what`` starts the
    :class:`CaptureError` messages."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CaptureError(f"{what}: cannot read {path} ({exc.strerror or exc})") from None
    try:
        import cv2
    except ImportError:  # a client-only install: PNGs still read
        try:
            return decode_png(data, f"{what}: {path}")
        except PngError as exc:
            raise CaptureError(
                str(exc), "other formats need OpenCV: pip install opencv-python-headless"
            ) from None
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
    if image is None:
        raise CaptureError(f"{what}: {path} is not a readable image")
    if image.ndim == 3:
        image = image[:, :, 2::-1] if image.shape[2] >= 3 else image[:, :, 0]
    return np.ascontiguousarray(image)


def read_depth(path: Path, what: str = "replay") -> np.ndarray:
    """A 16-bit single-channel depth image, or :class:`CaptureError` naming what it is instead."""
    depth = read_image(path, what)
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise CaptureError(
            f"{what}: {path} is a {depth.dtype} image of shape {depth.shape}; "
            "expected a 16-bit single-channel depth image in millimetres"
        )
    return depth


def read_colour(
    path: Path, depth_path: Path, depth_shape: tuple[int, ...], what: str = "replay"
) -> np.ndarray:
    """An 8-bit colour image registered to the depth image ``depth_path`` (grey becomes RGB)."""
    colour = read_image(path, what)
    if colour.ndim == 2:
        colour = np.repeat(colour[:, :, None], 3, axis=2)
    if colour.dtype != np.uint8 or colour.shape[:2] != tuple(depth_shape):
        raise CaptureError(
            f"{what}: colour {path} is a {colour.dtype} image of shape {colour.shape}; expected an 8-bit "
            f"colour image registered to the depth image {depth_path} ({depth_shape[0]} x {depth_shape[1]})"
        )
    return colour


class ImagePairSource(BaseSource):
    """Replay depth/colour image files (see the module docstring for the layouts).

    ``intrinsics`` is required (``CameraIntrinsics`` or ``"fx,fy,cx,cy"``).  Frames have no
    timestamp; ``fps`` paces them (None: as fast as they are read).  Frame ids are the depth
    files' names.
    """

    name = "replay"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        intrinsics: CameraIntrinsics | str | Any,
        depth_unit_mm: float = 1.0,
        color: bool = True,
        fps: float | None = None,
        loop: bool = False,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        if intrinsics is None:
            raise CaptureError(
                f"replay: image files carry no intrinsics; give them for {path}",
                "--intrinsics fx,fy,cx,cy (pixels)",
            )
        if isinstance(intrinsics, str):
            try:
                intrinsics = CameraIntrinsics.parse(intrinsics)
            except ValueError as exc:
                raise CaptureError(f"replay: {exc}") from None
        self.intrinsics = CameraIntrinsics(*intrinsics)
        self.path, self.depth_unit_mm, self.color, self.loop = Path(path), depth_unit_mm, color, loop
        self.pacer = Pacer(fps=fps) if fps else None
        self.pairs: list[tuple[Path, Path | None]] = []
        self._next = 0
        self._pass = 0

    def _open(self) -> None:
        self.pairs = find_image_pairs(self.path)

    def _read(self) -> CapturedFrame | None:
        if self._next >= len(self.pairs):
            if not self.loop:
                return None
            self._next, self._pass = 0, self._pass + 1
        depth_path, color_path = self.pairs[self._next]
        self._next += 1
        depth = read_depth(depth_path)
        if self.depth_unit_mm != 1.0:
            depth = np.clip(np.rint(depth * self.depth_unit_mm), 0, 65535).astype(np.uint16)
        color = None
        if self.color and color_path is not None:
            color = read_colour(color_path, depth_path, depth.shape)
        if self.pacer is not None:
            self.pacer.wait(None)
        frame_id = depth_path.name if not self._pass else f"{depth_path.name}@{self._pass}"
        return CapturedFrame(depth=depth, intrinsics=self.intrinsics, color=color, frame_id=frame_id)


class PcdSource(BaseSource):
    """Replay organized PCD files (one file or a directory), with :mod:`client.capture.pcd`.

    Intrinsics are estimated from each cloud unless given.  Frame ids are the file names.
    """

    name = "replay"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        intrinsics: CameraIntrinsics | str | Any = None,
        fps: float | None = None,
        loop: bool = False,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        if isinstance(intrinsics, str):
            try:
                intrinsics = CameraIntrinsics.parse(intrinsics)
            except ValueError as exc:
                raise CaptureError(f"replay: {exc}") from None
        self.intrinsics = intrinsics
        self.path, self.loop = Path(path), loop
        self.pacer = Pacer(fps=fps) if fps else None
        self.files: list[Path] = []
        self._pcd: Any = None
        self._next = 0
        self._pass = 0

    def _open(self) -> None:
        try:
            from . import pcd  # pypcd4 is imported only when PCD files are replayed
        except ImportError as exc:
            raise CaptureError(
                f"replay: PCD files are read with pypcd4, which is not installed here ({exc})",
                'pip install pypcd4 (or the whole package: pip install "fcm-people")',
            ) from None
        self._pcd = pcd
        if self.path.is_dir():
            self.files = sorted(self.path.glob("*.pcd"))
        elif self.path.is_file():
            self.files = [self.path]
        if not self.files:
            raise CaptureError(f"replay: no .pcd files at {self.path}")

    def _read(self) -> CapturedFrame | None:
        if self._next >= len(self.files):
            if not self.loop:
                return None
            self._next, self._pass = 0, self._pass + 1
        path = self.files[self._next]
        self._next += 1
        pcd = self._pcd
        try:
            cloud = pcd.read_pcd(path)
            intrinsics = self.intrinsics
            if intrinsics is None:
                try:
                    intrinsics = pcd.estimate_intrinsics(cloud.points)
                except pcd.PcdError as exc:
                    raise pcd.PcdError(f"{path}: {exc}") from None
        except pcd.PcdError as exc:
            raise CaptureError(f"replay: {exc}") from None
        if self.pacer is not None:
            self.pacer.wait(None)
        return CapturedFrame(
            depth=np.ascontiguousarray(cloud.depth, dtype=np.uint16),
            intrinsics=CameraIntrinsics(*intrinsics),
            color=cloud.color,
            frame_id=path.name if not self._pass else f"{path.name}@{self._pass}",
        )
