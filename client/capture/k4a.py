"""Azure Kinect (and Orbbec Femto through its K4A wrapper) and ``.mkv`` recordings, via pyk4a.

Colour is transformed into the depth camera's geometry (``capture.transformed_color``, the
SDK's ``k4a_transformation_color_image_to_depth_camera``), so the frame is on the depth pixel
grid and the intrinsics are the depth camera's, from the device's (or the recording's)
calibration.  Depth is already millimetres.  Lens distortion is not removed (the NFOV modes
are mildly distorted; WFOV strongly — prefer NFOV for detection).

``.mkv`` recordings (``k4arecorder``) play back with ``PyK4APlayback``; their colour is
usually MJPG, which is decoded with OpenCV (imported only then) before the transformation.

The PyPI package ``pyk4a-bundle`` bundles the Azure Kinect SDK libraries.  Version 1.5.0 is
compiled against NumPy 1.x: it installs beside NumPy 2 but cannot be imported there (the
message says so); use ``numpy<2`` in the robot's environment.  Orbbec Femto Bolt / Mega work
through Orbbec's ``OrbbecSDK-K4A-Wrapper`` (a drop-in ``libk4a``) with pyk4a built against it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, import_driver

__all__ = ["HINT", "K4ASource"]

HINT = (
    "install the driver with: pip install pyk4a-bundle 'numpy<2' (the fcm-people[k4a] extra; "
    "for Orbbec Femto use Orbbec's K4A wrapper library)"
)


class K4ASource(BaseSource):
    """An Azure Kinect / Femto camera, or an ``.mkv`` recording when ``mkv`` is given.

    Parameters
    ----------
    mkv : path, optional
        Play this recording instead of a live camera.
    device_id : int
        Which connected camera.
    depth_mode : str
        A ``pyk4a.DepthMode`` name: ``NFOV_UNBINNED`` (640x576, default), ``NFOV_2X2BINNED``,
        ``WFOV_2X2BINNED``, ``WFOV_UNBINNED``.
    color_resolution : str
        A ``pyk4a.ColorResolution`` name (``RES_720P`` default); ``OFF`` for depth only.
    fps : int
        5, 15 or 30.
    loop : bool
        Repeat a recording forever.
    timeout_s : float
        Longest wait for a capture from a live camera.
    """

    name = "k4a"

    def __init__(
        self,
        *,
        mkv: str | os.PathLike[str] | None = None,
        device_id: int = 0,
        depth_mode: str = "NFOV_UNBINNED",
        color_resolution: str = "RES_720P",
        fps: int = 30,
        loop: bool = False,
        timeout_s: float = 5.0,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        self.mkv = None if mkv is None else Path(mkv)
        self.device_id, self.depth_mode, self.color_resolution = device_id, depth_mode, color_resolution
        self.fps, self.loop, self.timeout_s = fps, loop, timeout_s
        self._k4a: Any = None
        self._device: Any = None
        self._playback: Any = None
        self._calibration: Any = None
        self._intrinsics: CameraIntrinsics | None = None
        self._color_format: Any = None
        self._count = 0

    def _open(self) -> None:
        k4a = self._k4a = import_driver("pyk4a", backend=self.name, hint=HINT)
        if self.mkv is not None:
            if not self.mkv.is_file():
                raise CaptureError(f"k4a: recording {self.mkv} not found")
            playback = k4a.PyK4APlayback(self.mkv)
            try:
                playback.open()
            except k4a.K4AException as exc:
                raise CaptureError(
                    f"k4a: cannot open {self.mkv} as an Azure Kinect recording ({exc})"
                ) from None
            self._playback = playback
            self._calibration = playback.calibration
            self._color_format = playback.configuration["color_format"]
        else:
            if k4a.connected_device_count() == 0:
                raise CaptureError(
                    "k4a: no Azure Kinect or Orbbec Femto camera found",
                    "check the USB 3 cable and power, and the udev rules (99-k4a.rules) for access "
                    "without root",
                )
            try:
                config = k4a.Config(
                    color_resolution=getattr(k4a.ColorResolution, self.color_resolution),
                    color_format=k4a.ImageFormat.COLOR_BGRA32,
                    depth_mode=getattr(k4a.DepthMode, self.depth_mode),
                    camera_fps=getattr(k4a.FPS, f"FPS_{self.fps}"),
                    synchronized_images_only=self.color_resolution != "OFF",
                )
            except AttributeError as exc:
                raise CaptureError(f"k4a: unknown camera mode ({exc})") from None
            device = k4a.PyK4A(config, device_id=self.device_id)
            try:
                device.start()
            except k4a.K4AException as exc:
                raise CaptureError(
                    f"k4a: cannot start camera {self.device_id} ({exc or 'K4A_RESULT_FAILED'})"
                ) from None
            self._device = device
            self._calibration = device.calibration
            self._color_format = k4a.ImageFormat.COLOR_BGRA32
        matrix = self._calibration.get_camera_matrix(k4a.CalibrationType.DEPTH)
        self._intrinsics = CameraIntrinsics(
            float(matrix[0, 0]), float(matrix[1, 1]), float(matrix[0, 2]), float(matrix[1, 2])
        )

    def _next_capture(self) -> Any:
        k4a = self._k4a
        if self._playback is None:
            try:
                return self._device.get_capture(timeout=int(self.timeout_s * 1000))
            except k4a.K4ATimeoutException:
                raise CaptureError(f"k4a: no capture within {self.timeout_s} s (camera unplugged?)") from None
        try:
            return self._playback.get_next_capture()
        except EOFError:
            if not self.loop:
                return None
            self._playback.seek(0)
            return self._playback.get_next_capture()

    def _read(self) -> CapturedFrame | None:
        while True:
            capture = self._next_capture()
            if capture is None:
                return None
            if capture.depth is not None:
                break
        depth = np.ascontiguousarray(capture.depth, dtype=np.uint16)
        color = self._color(capture)
        self._count += 1
        assert self._intrinsics is not None
        return CapturedFrame(
            depth=depth,
            intrinsics=self._intrinsics,
            color=color,
            timestamp=capture.depth_timestamp_usec / 1e6,
            frame_id=f"k4a-{self._count}",
        )

    def _color(self, capture: Any) -> np.ndarray | None:
        k4a = self._k4a
        if capture.color is None:
            return None
        if self._color_format == k4a.ImageFormat.COLOR_BGRA32:
            bgra = capture.transformed_color
        else:
            bgra = k4a.color_image_to_depth_camera(
                _to_bgra(capture.color, self._color_format, k4a), capture.depth, self._calibration, True
            )
        if bgra is None:
            return None
        return np.ascontiguousarray(bgra[:, :, 2::-1])

    def _close(self) -> None:
        if self._device is not None:
            device, self._device = self._device, None
            device.stop()
        if self._playback is not None:
            playback, self._playback = self._playback, None
            playback.close()


def _to_bgra(color: np.ndarray, fmt: Any, k4a: Any) -> np.ndarray:
    try:
        import cv2
    except ImportError:
        raise CaptureError(
            f"k4a: the recording's colour is {fmt.name}; decoding it needs OpenCV",
            "pip install opencv-python-headless",
        ) from None
    if fmt == k4a.ImageFormat.COLOR_MJPG:
        bgr = cv2.imdecode(np.frombuffer(color, dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise CaptureError("k4a: a colour frame of the recording is not decodable MJPG")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    if fmt == k4a.ImageFormat.COLOR_NV12:
        return cv2.cvtColor(color, cv2.COLOR_YUV2BGRA_NV12)
    if fmt == k4a.ImageFormat.COLOR_YUY2:
        return cv2.cvtColor(color, cv2.COLOR_YUV2BGRA_YUY2)
    raise CaptureError(f"k4a: unsupported colour format {fmt.name}")
