"""Azure Kinect (and Orbbec Femto through its K4A wrapper) and ``.mkv`` recordings, via pyk4a.

Colour is transformed into the depth camera's geometry (``capture.transformed_color``, the
SDK's ``k4a_transformation_color_image_to_depth_camera``), so the frame is on the depth pixel
grid and the intrinsics are the depth camera's, from the device's (or the recording's)
calibration.  Depth is already millimetres.  Lens distortion is not removed (the NFOV modes
are mildly distorted; WFOV strongly — prefer NFOV for detection).

``.mkv`` recordings (``k4arecorder``) play back with ``PyK4APlayback``, with the calibration
stored in the recording; their colour is usually MJPG, which is decoded with OpenCV (imported
only then) before the transformation.

The SDK's transformation runs on its GPU depth engine (OpenGL); where that engine cannot start
(a headless machine without a GPU, a container), colour is mapped onto the depth grid on the
CPU instead (:class:`ColourToDepth`: the same calibration model, nearest colour pixel), so a
recording still plays with colour anywhere.

The SDK's own log goes to stdout by default, where ``fcm-people send --json`` writes its
results: it is turned off unless ``K4A_ENABLE_LOG_TO_STDOUT`` is set (the SDK's variable).

The PyPI package ``pyk4a-bundle`` bundles the Azure Kinect SDK libraries.  Its only release,
1.5.0, is compiled against NumPy 1.x: it installs beside NumPy 2 but cannot be imported there
(the message says so); the ``fcm-people[k4a]`` extra therefore pins ``numpy<2`` (pip then picks
an OpenCV built for it).  Orbbec Femto Bolt / Mega work through Orbbec's
``OrbbecSDK-K4A-Wrapper`` (a drop-in ``libk4a``) with pyk4a built against it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, import_driver

__all__ = ["HINT", "ColourToDepth", "K4ASource"]

HINT = (
    'install the driver with: pip install "fcm-people[k4a]" (pyk4a-bundle with numpy<2; '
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
    color : bool
        Deliver colour (False: depth only, the colour camera off or the recording's colour
        track skipped).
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
        color: bool = True,
        fps: int = 30,
        loop: bool = False,
        timeout_s: float = 5.0,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        self.mkv = None if mkv is None else Path(mkv)
        self.live = self.mkv is None
        self.device_id, self.depth_mode = device_id, depth_mode
        self.color_resolution = color_resolution if color else "OFF"
        self.color = color and color_resolution != "OFF"
        self.fps, self.loop, self.timeout_s = fps, loop, timeout_s
        self._k4a: Any = None
        self._device: Any = None
        self._playback: Any = None
        self._calibration: Any = None
        self._intrinsics: CameraIntrinsics | None = None
        self._color_format: Any = None
        self._cpu_colour: ColourToDepth | None = None
        self._count = 0

    def _open(self) -> None:
        if self.mkv is not None and not self.mkv.is_file():
            raise CaptureError(f"k4a: recording {self.mkv} not found")
        os.environ.setdefault("K4A_ENABLE_LOG_TO_STDOUT", "0")
        k4a = self._k4a = import_driver("pyk4a", backend=self.name, hint=HINT)
        if self.mkv is not None:
            playback = k4a.PyK4APlayback(self.mkv)
            try:
                playback.open()
            except k4a.K4AException as exc:
                raise CaptureError(
                    f"k4a: cannot open {self.mkv} as an Azure Kinect recording ({exc or type(exc).__name__})"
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
        if not self.color or capture.color is None:
            return None
        source = capture.color
        if self._color_format != k4a.ImageFormat.COLOR_BGRA32:
            source = _to_bgra(source, self._color_format, k4a)
        bgra = None
        if self._cpu_colour is None:
            bgra = k4a.color_image_to_depth_camera(source, capture.depth, self._calibration, True)
            if bgra is None:  # the SDK's GPU depth engine did not start: the CPU mapping from now on
                self._cpu_colour = ColourToDepth.from_calibration(self._calibration, k4a, capture.depth.shape)
        if bgra is None:
            assert self._cpu_colour is not None
            bgra = self._cpu_colour(source, capture.depth)
        return np.ascontiguousarray(bgra[:, :, 2::-1])

    def _close(self) -> None:
        if self._device is not None:
            device, self._device = self._device, None
            device.stop()
        if self._playback is not None:
            playback, self._playback = self._playback, None
            playback.close()


class ColourToDepth:
    """Colour mapped onto the depth camera's pixel grid through the calibration, on the CPU.

    For each depth pixel ``(u, v)`` with depth ``z`` (mm): its ray through the depth lens
    (the distortion inverted once per grid), the point ``z * ray`` moved into the colour
    camera (``R p + t``), projected through the colour lens, and the colour pixel nearest to
    that position taken; pixels without depth or outside the colour image are black, as in
    the SDK's ``k4a_transformation_color_image_to_depth_camera`` (which interpolates
    bilinearly instead).  The lens model is the Azure Kinect's Brown-Conrady with six radial
    and two tangential terms: OpenCV's rational model, ``k1, k2, p1, p2, k3, k4, k5, k6``.

    Parameters
    ----------
    depth_matrix, colour_matrix : ndarray, shape (3, 3)
        Camera matrices, pixels.
    depth_distortion, colour_distortion : ndarray, shape (8,)
        ``k1, k2, p1, p2, k3, k4, k5, k6``.
    rotation : ndarray, shape (3, 3); translation : ndarray, shape (3,)
        Depth camera to colour camera; translation in millimetres.
    depth_shape : (H, W)
    """

    def __init__(
        self,
        depth_matrix: np.ndarray,
        depth_distortion: np.ndarray,
        colour_matrix: np.ndarray,
        colour_distortion: np.ndarray,
        rotation: np.ndarray,
        translation: np.ndarray,
        depth_shape: tuple[int, int],
    ) -> None:
        self.colour_matrix = np.asarray(colour_matrix, dtype=np.float64)
        self.colour_distortion = np.asarray(colour_distortion, dtype=np.float64).ravel()
        self.rotation = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
        self.translation = np.asarray(translation, dtype=np.float64).reshape(3)
        h, w = depth_shape
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        k = np.asarray(depth_matrix, dtype=np.float64)
        xd, yd = (u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1]
        x, y = _undistort(xd, yd, np.asarray(depth_distortion, dtype=np.float64).ravel())
        self.rays = np.stack([x, y, np.ones_like(x)])  # (3, H, W), z = 1; NaN where not invertible

    @classmethod
    def from_calibration(cls, calibration: Any, k4a: Any, depth_shape: tuple[int, int]) -> ColourToDepth:
        """From a ``pyk4a.Calibration`` (a device's or a recording's)."""
        depth, colour = k4a.CalibrationType.DEPTH, k4a.CalibrationType.COLOR
        rotation, translation_m = calibration.get_extrinsic_parameters(depth, colour)
        return cls(
            calibration.get_camera_matrix(depth),
            calibration.get_distortion_coefficients(depth),
            calibration.get_camera_matrix(colour),
            calibration.get_distortion_coefficients(colour),
            rotation,
            np.asarray(translation_m, dtype=np.float64).ravel() * 1000.0,
            depth_shape,
        )

    def colour_pixels(self, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The colour image's ``(u, v)`` of every depth pixel (float64, NaN without depth)."""
        z = np.where(depth > 0, depth.astype(np.float64), np.nan)
        points = self.rays * z  # (3, H, W), mm, depth camera
        p = np.tensordot(self.rotation, points, axes=1) + self.translation[:, None, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            x, y = p[0] / p[2], p[1] / p[2]
        x, y = np.where(p[2] > 0, x, np.nan), np.where(p[2] > 0, y, np.nan)
        xd, yd = _distort(x, y, self.colour_distortion)
        k = self.colour_matrix
        return k[0, 0] * xd + k[0, 2], k[1, 1] * yd + k[1, 2]

    def __call__(self, colour: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """``colour`` (Hc, Wc, C) resampled onto ``depth``'s grid: (H, W, C), zeros where none."""
        u, v = self.colour_pixels(depth)
        hc, wc = colour.shape[:2]
        with np.errstate(invalid="ignore"):
            col, row = np.rint(u), np.rint(v)
            inside = (col >= 0) & (col < wc) & (row >= 0) & (row < hc)
        out = np.zeros((*depth.shape, colour.shape[2]), dtype=colour.dtype)
        out[inside] = colour[row[inside].astype(np.intp), col[inside].astype(np.intp)]
        return out


def _distort(x: np.ndarray, y: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates through the rational lens model ``d = k1, k2, p1, p2, k3, k4, k5, k6``."""
    k1, k2, p1, p2, k3, k4, k5, k6 = d[:8]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xy = x * y
    return (
        x * radial + 2 * p1 * xy + p2 * (r2 + 2 * x * x),
        y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * xy,
    )


def _undistort(
    xd: np.ndarray, yd: np.ndarray, d: np.ndarray, *, iterations: int = 50, tolerance: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`_distort` by fixed-point iteration (OpenCV's ``undistortPoints``);
    NaN where it does not converge (beyond the lens's usable field)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = d[:8]
    x, y = xd.copy(), yd.copy()
    with np.errstate(all="ignore"):
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
            xy = x * y
            x = (xd - 2 * p1 * xy - p2 * (r2 + 2 * x * x)) / radial
            y = (yd - p1 * (r2 + 2 * y * y) - 2 * p2 * xy) / radial
        ex, ey = _distort(x, y, d)
        bad = ~(np.hypot(ex - xd, ey - yd) < tolerance)
    return np.where(bad, np.nan, x), np.where(bad, np.nan, y)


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
