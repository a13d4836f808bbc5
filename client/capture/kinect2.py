"""Kinect v2 (Kinect for Xbox One) via pylibfreenect2, colour registered to depth.

libfreenect2's ``Registration.apply`` undistorts the 512x424 depth image and maps the 1920x1080
colour onto it, so the frame is on the (undistorted) depth grid and the intrinsics are the IR
camera's, read from the device (``getIrCameraParams``).

Decisions (untested without a device here):

- libfreenect2 delivers images mirrored left-right; both are flipped back so that x grows to
  the right of the scene, and ``cx`` is flipped with them.
- libfreenect2 back-projects with pixel centres (``x = (col + 0.5 - cx) z / fx``); the client's
  convention is ``x = (u - cx) z / fx``, so half a pixel is subtracted from ``cx`` and ``cy``.
- Depth is float millimetres: rounded, non-finite or non-positive readings become 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, import_driver

__all__ = ["HINT", "Kinect2Source"]

HINT = (
    "pylibfreenect2 needs libfreenect2, which is not packaged by Debian: build it from "
    "https://github.com/OpenKinect/libfreenect2, then "
    "LIBFREENECT2_INSTALL_PREFIX=<prefix> pip install pylibfreenect2"
)

_PIPELINES = ("CudaPacketPipeline", "OpenCLPacketPipeline", "OpenGLPacketPipeline", "CpuPacketPipeline")


class Kinect2Source(BaseSource):
    """A Kinect v2 (``serial`` picks one of several; ``pipeline`` cpu, opengl, opencl or cuda)."""

    name = "kinect2"
    live = True

    def __init__(
        self,
        *,
        serial: str | None = None,
        pipeline: str | None = None,
        color: bool = True,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        self.serial, self.pipeline, self.color = serial, pipeline, color
        self._fl2: Any = None
        self._device: Any = None
        self._listener: Any = None
        self._registration: Any = None
        self._undistorted: Any = None
        self._registered: Any = None
        self._intrinsics: CameraIntrinsics | None = None
        self._count = 0

    def _packet_pipeline(self) -> Any:
        names: tuple[str, ...] = _PIPELINES
        if self.pipeline:
            names = (
                f"{self.pipeline.capitalize()}PacketPipeline".replace("Opengl", "OpenGL").replace(
                    "Opencl", "OpenCL"
                ),
            )
        for name in names:
            cls = getattr(self._fl2, name, None)
            if cls is None:
                continue
            try:
                return cls()
            except Exception:
                continue
        raise CaptureError(f"kinect2: no usable libfreenect2 packet pipeline among {', '.join(names)}")

    def _open(self) -> None:
        fl2 = self._fl2 = import_driver("pylibfreenect2", backend=self.name, hint=HINT)
        fn = fl2.Freenect2()
        if fn.enumerateDevices() == 0:
            raise CaptureError(
                "kinect2: no Kinect v2 found",
                "it needs a USB 3 port and its power supply; check with libfreenect2's Protonect",
            )
        serial = self.serial or fn.getDeviceSerialNumber(0)
        self._device = fn.openDevice(serial, pipeline=self._packet_pipeline())
        if self._device is None:
            raise CaptureError(f"kinect2: cannot open the Kinect v2 {serial} (in use, or no USB access?)")
        types = fl2.FrameType.Depth | (fl2.FrameType.Color if self.color else 0)
        self._listener = fl2.SyncMultiFrameListener(types)
        self._device.setIrAndDepthFrameListener(self._listener)
        if self.color:
            self._device.setColorFrameListener(self._listener)
            self._device.start()
        else:
            self._device.startStreams(rgb=False, depth=True)
        ir = self._device.getIrCameraParams()
        if self.color:
            self._registration = fl2.Registration(ir, self._device.getColorCameraParams())
        self._undistorted = fl2.Frame(512, 424, 4)
        self._registered = fl2.Frame(512, 424, 4)
        width = 512
        self._intrinsics = CameraIntrinsics(
            float(ir.fx), float(ir.fy), (width - 1) - (float(ir.cx) - 0.5), float(ir.cy) - 0.5
        )

    def _read(self) -> CapturedFrame | None:
        frames = self._listener.waitForNewFrame()
        try:
            depth_frame = frames["depth"]
            if self._registration is not None:
                self._registration.apply(frames["color"], depth_frame, self._undistorted, self._registered)
                millimetres = self._undistorted.asarray(np.float32)
                color = np.ascontiguousarray(self._registered.asarray(np.uint8)[:, ::-1, 2::-1])
            else:
                millimetres = depth_frame.asarray(np.float32)
                color = None
            timestamp = float(depth_frame.timestamp) * 1e-4  # libfreenect2 ticks are 0.1 ms
        finally:
            self._listener.release(frames)
        valid = np.isfinite(millimetres) & (millimetres > 0)
        depth = np.where(valid, np.rint(np.clip(millimetres, 0, 65535)), 0).astype(np.uint16)[:, ::-1]
        self._count += 1
        assert self._intrinsics is not None
        return CapturedFrame(
            depth=np.ascontiguousarray(depth),
            intrinsics=self._intrinsics,
            color=color,
            timestamp=timestamp,
            frame_id=f"kinect2-{self._count}",
        )

    def _close(self) -> None:
        if self._device is not None:
            device, self._device = self._device, None
            device.stop()
            device.close()
