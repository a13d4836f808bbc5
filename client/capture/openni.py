"""OpenNI2 devices (PrimeSense Carmine, Asus Xtion, Orbbec Astra, Kinect v1 through a driver)
and ``.oni`` recordings, via the ``openni`` package, with depth registered to colour.

Registration is the device's own (``IMAGE_REGISTRATION_DEPTH_TO_COLOR``), which puts depth on
the colour image's grid; OpenNI2 exposes the intrinsics as fields of view, so
``fx = W / (2 tan(hfov / 2))``, ``fy = H / (2 tan(vfov / 2))`` and ``cx, cy = W / 2, H / 2``
(exactly OpenNI's own ``convertDepthToWorld``), from the colour stream when registered.
A ``.oni`` recording stores the fields of view of its streams; one that lacks them (written
from a stream without the property) needs ``intrinsics``.  Depth in 100 µm units is converted
to millimetres.

The ``openni`` binding loads ``libOpenNI2.so`` by that name: Debian's ``libopenni2-0`` ships
only ``libOpenNI2.so.0`` (and the drivers in ``OpenNI2/Drivers`` beside it); the symlink comes
with ``libopenni2-dev``.
"""

from __future__ import annotations

import math
import os
import re
import sysconfig
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, import_driver

__all__ = ["HINT", "OpenNISource"]

HINT = (
    'install OpenNI2 and its binding: apt-get install libopenni2-dev, pip install "fcm-people[openni]" '
    "(or set OPENNI2_REDIST to the directory holding libOpenNI2.so)"
)


def _reason(exc: BaseException) -> str:
    """An ``openni`` error as text: its ``OpenNIError(status, b"message", logfile)`` arguments
    become the message (the status name when there is none), never the raw tuple."""
    args: tuple[Any, ...] = tuple(getattr(exc, "args", ()))
    if len(args) >= 2 and not isinstance(args[0], str):
        code, text = args[0], args[1]
        message = text.decode(errors="replace") if isinstance(text, bytes) else str(text or "")
        status = str(getattr(code, "name", None) or code).removeprefix("OniStatus.")
        return message.strip() or status
    return str(exc).strip() or type(exc).__name__


def _load_failure(exc: BaseException) -> str:
    """Why ``openni2.initialize`` failed, from its message (one ``PATH: reason`` line per place tried)."""
    missing, other = [], []
    for line in str(exc).splitlines()[1:]:
        place, _, why = line.strip().partition(": ")
        if not place:
            continue
        if why in ("file does not exist", "Directory does not exist"):
            missing.append(os.path.dirname(place) if why == "file does not exist" else place)
            continue
        tuple_text = re.match(r"\(\w*\.?(\w+), b?(['\"])(.*)\2, .*\)$", why)
        other.append(f"{place}: {tuple_text.group(3) if tuple_text else why}")
    if other:
        return "; ".join(other)
    if missing:
        return f"libOpenNI2.so is in none of {', '.join(dict.fromkeys(missing))}"
    return type(exc).__name__


def _library_dirs() -> list[str]:
    dirs = [os.environ[v] for v in ("OPENNI2_REDIST64", "OPENNI2_REDIST") if os.environ.get(v)]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        dirs.append(f"/usr/lib/{multiarch}")
    return [*dirs, "/usr/lib", "/usr/local/lib", "/usr/lib/OpenNI2"]


class OpenNISource(BaseSource):
    """An OpenNI2 device (``uri`` picks one), or an ``.oni`` recording when ``oni`` is given.

    ``intrinsics`` (``CameraIntrinsics`` or ``"fx,fy,cx,cy"``) is used only when the device or
    recording reports no field of view; ``timeout_s`` is the longest wait for a frame.
    """

    name = "openni"

    def __init__(
        self,
        *,
        oni: str | os.PathLike[str] | None = None,
        uri: str | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        color: bool = True,
        loop: bool = False,
        intrinsics: CameraIntrinsics | str | Any = None,
        timeout_s: float = 5.0,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        if isinstance(intrinsics, str):
            try:
                intrinsics = CameraIntrinsics.parse(intrinsics)
            except ValueError as exc:
                raise CaptureError(f"openni: {exc}") from None
        self.given_intrinsics = None if intrinsics is None else CameraIntrinsics(*intrinsics)
        self.oni = None if oni is None else Path(oni)
        self.live = self.oni is None
        self.uri, self.width, self.height, self.fps = uri, width, height, fps
        self.color, self.loop, self.timeout_s = color, loop, timeout_s
        self._openni2: Any = None
        self._device: Any = None
        self._depth: Any = None
        self._colour: Any = None
        self._hundred_um = False
        self._intrinsics: CameraIntrinsics | None = None
        self._count = 0

    def _open(self) -> None:
        if self.oni is not None and not self.oni.is_file():
            raise CaptureError(f"openni: recording {self.oni} not found")
        import_driver("openni", backend=self.name, hint=HINT)
        openni2 = self._openni2 = import_driver("openni.openni2", backend=self.name, hint=HINT)
        try:
            openni2.initialize(_library_dirs())
        except Exception as exc:  # openni's InitializationError
            raise CaptureError(
                f"openni: the OpenNI2 library cannot be loaded ({_load_failure(exc)})", HINT
            ) from None
        try:
            if self.oni is not None:
                self._device = openni2.Device.open_file(str(self.oni).encode())
                self._device.playback.set_repeat_enabled(self.loop)
            elif self.uri:
                self._device = openni2.Device.open_file(self.uri.encode())
            else:
                self._device = openni2.Device.open_any()
        except openni2.OpenNIError as exc:
            what = (
                f"cannot open {self.oni or self.uri}" if (self.oni or self.uri) else "no OpenNI2 device found"
            )
            raise CaptureError(
                f"openni: {what} ({_reason(exc)})",
                ""
                if self.oni
                else "check the USB cable and the device's OpenNI2 driver (Drivers/ directory)",
            ) from None
        device = self._device
        self._depth = device.create_depth_stream()
        if self._depth is None:
            raise CaptureError(f"openni: {self.oni or 'the device'} has no depth stream")
        if self.oni is None:
            self._set_mode(self._depth, openni2.PIXEL_FORMAT_DEPTH_1_MM)
        registered = False
        if self.color and device.has_sensor(openni2.SENSOR_COLOR):
            self._colour = device.create_color_stream()
            if self.oni is None:
                self._set_mode(self._colour, openni2.PIXEL_FORMAT_RGB888)
            mode = openni2.IMAGE_REGISTRATION_DEPTH_TO_COLOR
            if device.is_image_registration_mode_supported(mode):
                device.set_image_registration_mode(mode)
                registered = True
            try:
                device.set_depth_color_sync_enabled(True)
            except openni2.OpenNIError:
                pass
        if self._colour is not None and not registered:
            self._colour = None  # unregistered colour would mislabel pixels: depth only
        self._depth.start()
        if self._colour is not None:
            self._colour.start()
        fmt = self._depth.get_video_mode().pixelFormat
        self._hundred_um = fmt == openni2.PIXEL_FORMAT_DEPTH_100_UM
        stream = self._colour if self._colour is not None else self._depth
        mode = stream.get_video_mode()
        w, h = int(mode.resolutionX), int(mode.resolutionY)
        try:
            hfov, vfov = float(stream.get_horizontal_fov()), float(stream.get_vertical_fov())
        except openni2.OpenNIError as exc:
            if self.given_intrinsics is None:
                raise CaptureError(
                    f"openni: {self.oni or 'the device'} reports no field of view ({_reason(exc)}), "
                    "so no intrinsics",
                    "give them: --intrinsics fx,fy,cx,cy (pixels)",
                ) from None
            self._intrinsics = self.given_intrinsics
        else:
            self._intrinsics = CameraIntrinsics(
                w / (2 * math.tan(hfov / 2)), h / (2 * math.tan(vfov / 2)), w / 2, h / 2
            )

    def _set_mode(self, stream: Any, fmt: Any) -> None:
        mode = stream.get_video_mode()
        mode.pixelFormat, mode.resolutionX, mode.resolutionY, mode.fps = (
            fmt,
            self.width,
            self.height,
            self.fps,
        )
        try:
            stream.set_video_mode(mode)
        except self._openni2.OpenNIError as exc:
            raise CaptureError(
                f"openni: the device refuses {self.width}x{self.height}@{self.fps} ({_reason(exc)})"
            ) from None

    def _read(self) -> CapturedFrame | None:
        if self.oni is not None and not self.loop:
            playback = self._device.playback
            if self._count >= playback.get_number_of_frames(self._depth):
                return None
        frame = self._next_frame(self._depth, "depth")
        depth = np.frombuffer(frame.get_buffer_as_uint16(), dtype=np.uint16).reshape(
            frame.height, frame.width
        )
        depth = (depth // 10).astype(np.uint16) if self._hundred_um else depth.copy()
        color = None
        if self._colour is not None:
            cframe = self._next_frame(self._colour, "colour")
            rgb = np.frombuffer(cframe.get_buffer_as_uint8(), dtype=np.uint8)
            rgb = rgb.reshape(cframe.height, cframe.width, 3)
            if rgb.shape[:2] != depth.shape:
                raise CaptureError(
                    f"openni: colour {rgb.shape[1]}x{rgb.shape[0]} and depth "
                    f"{depth.shape[1]}x{depth.shape[0]} "
                    "differ; registered streams need the same resolution"
                )
            color = rgb.copy()
        self._count += 1
        assert self._intrinsics is not None
        return CapturedFrame(
            depth=depth,
            intrinsics=self._intrinsics,
            color=color,
            timestamp=float(frame.timestamp) / 1e6,
            frame_id=f"openni-{self._count}",
        )

    def _next_frame(self, stream: Any, what: str) -> Any:
        """The stream's next frame; a :class:`CaptureError` instead of blocking past ``timeout_s``."""
        if self._openni2.wait_for_any_stream([stream], self.timeout_s) is None:
            source = f"{self.oni} (its player delivered none)" if self.oni else "the device (unplugged?)"
            raise CaptureError(f"openni: no {what} frame within {self.timeout_s} s from {source}")
        return stream.read_frame()

    def _close(self) -> None:
        for stream in (self._colour, self._depth):
            if stream is not None:
                stream.stop()
        self._colour = self._depth = None
        if self._device is not None:
            device, self._device = self._device, None
            device.close()
        if self._openni2 is not None:
            self._openni2.unload()
