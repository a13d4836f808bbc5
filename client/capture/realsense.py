"""Intel RealSense cameras (D400, L500, D500 series) and ``.bag`` recordings, via pyrealsense2.

Depth is aligned to the colour stream with ``rs.align(rs.stream.color)``, so depth and colour
share the colour camera's pixel grid and the intrinsics are the colour stream's (read from the
aligned depth frame's stream profile).  Without colour, the depth stream's own intrinsics.
Depth units are converted to millimetres with the device's depth scale (D400: 1 mm already;
L515: 0.25 mm).  Lens distortion is not removed (D400 colour is close to distortion-free).

A ``.bag`` recorded by the RealSense Viewer or ``rs-record`` plays back through the same path;
``realtime=False`` delivers every frame as fast as it is consumed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, import_driver

__all__ = ["HINT", "RealSenseSource"]

HINT = "install the driver with: pip install pyrealsense2 (the fcm-people[realsense] extra)"


class RealSenseSource(BaseSource):
    """A RealSense camera, or a ``.bag`` file when ``bag`` is given.

    Parameters
    ----------
    bag : path, optional
        Play this recording instead of a live camera.
    serial : str, optional
        The camera's serial number when several are connected.
    width, height, fps : int
        Stream mode of both streams (live cameras).
    color : bool
        Also stream colour (registered to depth through ``rs.align``).
    realtime : bool
        Bag playback at recorded speed (True) or as fast as frames are read (False).
    loop : bool
        Repeat a bag forever.
    timeout_s : float
        Longest wait for a frame from a live camera.
    """

    name = "realsense"

    def __init__(
        self,
        *,
        bag: str | os.PathLike[str] | None = None,
        serial: str | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        color: bool = True,
        realtime: bool = True,
        loop: bool = False,
        timeout_s: float = 5.0,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        self.bag = None if bag is None else Path(bag)
        self.serial, self.width, self.height, self.fps = serial, width, height, fps
        self.color, self.realtime, self.loop, self.timeout_s = color, realtime, loop, timeout_s
        self._rs: Any = None
        self._pipeline: Any = None
        self._align: Any = None
        self._scale_mm = 1.0

    def _open(self) -> None:
        rs = self._rs = import_driver("pyrealsense2", backend=self.name, hint=HINT)
        config = rs.config()
        if self.bag is not None:
            if not self.bag.is_file():
                raise CaptureError(f"realsense: bag file {self.bag} not found")
            config.enable_device_from_file(str(self.bag), repeat_playback=self.loop)
            config.enable_all_streams()
        else:
            devices = rs.context().query_devices()
            if len(devices) == 0:
                raise CaptureError(
                    "realsense: no RealSense camera found",
                    "plug it into a USB 3 port, check `rs-enumerate-devices`, and install the udev "
                    "rules (librealsense's 99-realsense-libusb.rules) to use it without root",
                )
            if self.serial:
                config.enable_device(self.serial)
            config.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
            if self.color:
                config.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)
        self._pipeline = rs.pipeline()
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as exc:
            self._pipeline = None
            what = f"cannot play {self.bag}" if self.bag else "cannot start the camera"
            raise CaptureError(
                f"realsense: {what} ({exc})",
                ""
                if self.bag
                else f"check the serial and that {self.width}x{self.height}@{self.fps} is supported",
            ) from None
        device = profile.get_device()
        if self.bag is not None:
            device.as_playback().set_real_time(bool(self.realtime))
        self._scale_mm = float(device.first_depth_sensor().get_depth_scale()) * 1000.0
        streams = {s.stream_type() for s in profile.get_streams()}
        if rs.stream.depth not in streams:
            raise CaptureError(f"realsense: {self.bag or 'the device'} has no depth stream")
        self._align = rs.align(rs.stream.color) if self.color and rs.stream.color in streams else None

    def _read(self) -> CapturedFrame | None:
        rs, pipeline = self._rs, self._pipeline
        while True:
            ok, frames = pipeline.try_wait_for_frames(int(self.timeout_s * 1000))
            if not ok:
                if self.bag is not None:
                    return None  # end of the recording
                raise CaptureError(f"realsense: no frame within {self.timeout_s} s (camera unplugged?)")
            if self._align is not None:
                frames = self._align.process(frames)
            depth_frame = frames.get_depth_frame()
            if not depth_frame:
                continue
            color_frame = frames.get_color_frame() if self._align is not None else None
            if self._align is not None and not color_frame:
                continue
            break
        intr = depth_frame.profile.as_video_stream_profile().get_intrinsics()
        depth = np.array(depth_frame.get_data(), dtype=np.uint16, copy=True)
        if abs(self._scale_mm - 1.0) > 1e-6:
            depth = np.clip(np.rint(depth * self._scale_mm), 0, 65535).astype(np.uint16)
        color = None
        if color_frame:
            color = _rgb(rs, color_frame)
        return CapturedFrame(
            depth=depth,
            intrinsics=CameraIntrinsics(float(intr.fx), float(intr.fy), float(intr.ppx), float(intr.ppy)),
            color=color,
            timestamp=float(frames.get_timestamp()) / 1000.0,
            frame_id=f"rs-{int(frames.get_frame_number())}",
        )

    def _close(self) -> None:
        if self._pipeline is not None:
            pipeline, self._pipeline = self._pipeline, None
            pipeline.stop()


def _rgb(rs: Any, frame: Any) -> np.ndarray:
    data = np.asanyarray(frame.get_data())
    fmt = frame.profile.format()
    if fmt == rs.format.rgb8:
        return np.array(data, dtype=np.uint8, copy=True)
    if fmt == rs.format.bgr8:
        return np.ascontiguousarray(data[:, :, ::-1])
    if fmt == rs.format.rgba8:
        return np.ascontiguousarray(data[:, :, :3])
    if fmt == rs.format.bgra8:
        return np.ascontiguousarray(data[:, :, 2::-1])
    raise CaptureError(
        f"realsense: colour format {fmt} is not supported (expected rgb8, bgr8, rgba8 or bgra8)",
        "record the colour stream as rgb8",
    )
