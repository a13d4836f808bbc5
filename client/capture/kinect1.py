"""Kinect v1 (Kinect for Xbox 360) via libfreenect's Python binding, registered depth.

``freenect.DEPTH_REGISTERED`` gives depth in millimetres already mapped onto the 640x480 RGB
image by libfreenect's registration, which it computes from the calibration stored in the
device.  The intrinsics of that image come from the same calibration: libfreenect's
``freenect_camera_to_world`` (called through ctypes, because the Python binding does not
expose it) is ``x = (u - 320) * 2 * reference_pixel_size * z / reference_distance``, so
``fx = fy = reference_distance / (2 * reference_pixel_size)`` (about 580 px) and
``cx, cy = 320, 240``.  Untested without a device here.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, import_driver

__all__ = ["HINT", "Kinect1Source"]

HINT = (
    "install libfreenect, then its Python binding: apt-get install libfreenect-dev, "
    'pip install "fcm-people[kinect1]" (pip builds freenect against it; Debian has no python3-freenect)'
)

_DEVICE_CAMERA = 0x02


def _libfreenect() -> Any:
    for name in (
        ctypes.util.find_library("freenect"),
        "libfreenect.so.0.5",
        "libfreenect.so.0",
        "libfreenect.so",
    ):
        if not name:
            continue
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    raise CaptureError("kinect1: the libfreenect shared library cannot be loaded", HINT)


def device_intrinsics(index: int = 0) -> CameraIntrinsics:
    """The registered-depth intrinsics of Kinect ``index`` from its stored calibration."""
    lib = _libfreenect()
    lib.freenect_camera_to_world.argtypes = [
        ctypes.c_void_p,
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_int,
        ctypes.POINTER(ctypes.c_double),
        ctypes.POINTER(ctypes.c_double),
    ]
    ctx, dev = ctypes.c_void_p(), ctypes.c_void_p()
    if lib.freenect_init(ctypes.byref(ctx), None) < 0:
        raise CaptureError("kinect1: libfreenect cannot be initialised (no USB access?)")
    try:
        lib.freenect_select_subdevices(ctx, _DEVICE_CAMERA)
        if lib.freenect_num_devices(ctx) <= index:
            raise CaptureError(
                f"kinect1: no Kinect v1 number {index} found",
                "plug in its USB cable and power supply; check with freenect-glview",
            )
        if lib.freenect_open_device(ctx, ctypes.byref(dev), index) < 0:
            raise CaptureError(f"kinect1: cannot open Kinect {index} (in use, or no USB access?)")
        try:
            wx, wy = ctypes.c_double(), ctypes.c_double()
            lib.freenect_camera_to_world(dev, 320 + 100, 240 + 100, 1000, ctypes.byref(wx), ctypes.byref(wy))
        finally:
            lib.freenect_close_device(dev)
    finally:
        lib.freenect_shutdown(ctx)
    if not (wx.value > 0 and wy.value > 0):
        raise CaptureError("kinect1: the device returned no registration calibration")
    return CameraIntrinsics(100 * 1000 / wx.value, 100 * 1000 / wy.value, 320.0, 240.0)


class Kinect1Source(BaseSource):
    """A Kinect v1 (``index`` picks one of several)."""

    name = "kinect1"
    live = True

    def __init__(self, *, index: int = 0, color: bool = True, frames: int | None = None) -> None:
        super().__init__(frames=frames)
        self.index, self.color = index, color
        self._fn: Any = None
        self._intrinsics: CameraIntrinsics | None = None
        self._count = 0

    def _open(self) -> None:
        self._fn = import_driver("freenect", backend=self.name, hint=HINT)
        self._intrinsics = device_intrinsics(self.index)

    def _read(self) -> CapturedFrame | None:
        fn = self._fn
        got = fn.sync_get_depth(self.index, fn.DEPTH_REGISTERED)
        if got is None:
            raise CaptureError(f"kinect1: no depth from Kinect {self.index} (unplugged?)")
        depth, timestamp = got
        color = None
        if self.color:
            video = fn.sync_get_video(self.index, fn.VIDEO_RGB)
            if video is None:
                raise CaptureError(f"kinect1: no colour from Kinect {self.index} (unplugged?)")
            color = np.ascontiguousarray(video[0], dtype=np.uint8)
        self._count += 1
        assert self._intrinsics is not None
        return CapturedFrame(
            depth=np.ascontiguousarray(depth, dtype=np.uint16),
            intrinsics=self._intrinsics,
            color=color,
            timestamp=float(timestamp) / 1000.0,  # libfreenect's 32-bit frame counter, ~ms
            frame_id=f"kinect1-{self._count}",
        )

    def _close(self) -> None:
        if self._fn is not None:
            self._fn.sync_stop()
