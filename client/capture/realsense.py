"""Intel RealSense cameras (D400, L500, D500 series) and their recordings, via pyrealsense2.

Depth is aligned to the colour stream with ``rs.align(rs.stream.color)``, so depth and colour
share the colour camera's pixel grid and the intrinsics are the colour stream's (read from the
aligned depth frame's stream profile).  Without colour, the depth stream's own intrinsics.
Depth units are converted to millimetres with the device's depth scale (D400: 1 mm already;
L515: 0.25 mm).  Lens distortion is not removed (D400 colour is close to distortion-free).

A recording plays back through the same path: ``.bag`` (rosbag1: the RealSense Viewer and
``rs-record`` of librealsense up to 2.55) or ``.db3`` (rosbag2: what ``rs.recorder`` writes from
2.56 on, which refuses ``.bag``).  The depth scale and the intrinsics come from the recording.
Recordings always play at their recorded pace: librealsense's pipeline plays into a one-frame
queue and drops a frame that is not read before the next one arrives, so a reader that keeps
up with the camera's rate gets every frame, and "as fast as possible" would lose frames
instead (``realtime`` is accepted for symmetry and ignored).  Playback is held until the
first read.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, import_driver

__all__ = ["HINT", "RECORDING_SUFFIXES", "RealSenseSource"]

HINT = "install the driver with: pip install pyrealsense2 (the fcm-people[realsense] extra)"

RECORDING_SUFFIXES = (".bag", ".db3")

_POLL_MS = 100  # playback: how often the end of the recording is checked while waiting


class RealSenseSource(BaseSource):
    """A RealSense camera, or a recording (``.bag`` or ``.db3``) when ``bag`` is given.

    Parameters
    ----------
    bag : path, optional
        Play this recording (``.bag`` or ``.db3``) instead of a live camera.
    serial : str, optional
        The camera's serial number when several are connected.
    width, height, fps : int
        Stream mode of both streams (live cameras).
    color : bool
        Also stream colour (registered to depth through ``rs.align``).
    realtime : bool
        Ignored: recordings play at their recorded pace (see the module docstring).
    loop : bool
        Repeat a recording forever.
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
        self.live = self.bag is None
        self.serial, self.width, self.height, self.fps = serial, width, height, fps
        self.color, self.realtime, self.loop, self.timeout_s = color, realtime, loop, timeout_s
        self._rs: Any = None
        self._pipeline: Any = None
        self._align: Any = None
        self._playback: Any = None
        self._pending: CapturedFrame | None = None
        self._pending_number = -1
        self._delivered_number = self._first_number = -1
        self._scale_mm = 1.0

    def _open(self) -> None:
        rs = self._rs = import_driver("pyrealsense2", backend=self.name, hint=HINT)
        config = rs.config()
        if self.bag is not None:
            if not self.bag.is_file():
                raise CaptureError(f"realsense: recording {self.bag} not found")
            config.enable_device_from_file(str(self.bag), repeat_playback=self.loop)
            if self.color:
                config.enable_all_streams()
            else:  # depth alone: no syncer holding a frame back for a colour partner
                config.enable_stream(rs.stream.depth)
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
            if self.bag is not None:
                config.resolve(self._pipeline).get_device().as_playback().set_real_time(True)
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
            # Held until the first read: the pipeline plays into a one-frame queue, and a frame
            # not read before the next one arrives is lost.
            self._playback = device.as_playback()
            self._playback.pause()
        self._scale_mm = float(device.first_depth_sensor().get_depth_scale()) * 1000.0
        streams = {s.stream_type() for s in profile.get_streams()}
        if rs.stream.depth not in streams:
            raise CaptureError(f"realsense: {self.bag or 'the device'} has no depth stream")
        self._align = rs.align(rs.stream.color) if self.color and rs.stream.color in streams else None

    def _read(self) -> CapturedFrame | None:
        if self._playback is None:
            while True:
                ok, frames = self._pipeline.try_wait_for_frames(int(self.timeout_s * 1000))
                if not ok:
                    raise CaptureError(f"realsense: no frame within {self.timeout_s} s (camera unplugged?)")
                converted = self._convert(frames)
                if converted is not None:
                    return converted[1]
        # A recording: the pipeline's syncer emits a set for every new frame of either stream,
        # each paired with the other stream's latest (depth 2 with colour 1, then depth 2 with
        # colour 2).  One set per depth frame is delivered, the one whose colour is closest in
        # time, and none whose colour is more than half a frame away (its own colour frame was
        # lost), so every depth frame read comes once, with the colour recorded with it.
        if self._playback.current_status() == self._rs.playback_status.paused:
            self._playback.resume()
        while True:
            ok, frames = self._wait_recording(self._pipeline)
            if not ok:
                pending, self._pending = self._pending, None
                return None if pending is None else self._deliver(pending)
            converted = self._convert(frames)
            if converted is None:
                continue
            number, frame = converted
            held = self._pending_number if self._pending is not None else -1
            wrapped = self.loop and number <= self._first_number
            if (number <= self._delivered_number or number < held) and not wrapped:
                continue  # librealsense re-emits frames around a pause: never one twice or backwards
            if frame.extra["colour_gap_s"] > frame.extra["half_period_s"]:
                continue  # its own colour frame was dropped: the colour is another frame's
            if number == self._pending_number and self._pending is not None:
                if frame.extra["colour_gap_s"] <= self._pending.extra["colour_gap_s"]:
                    self._pending = frame
                continue
            pending, self._pending, self._pending_number = self._pending, frame, number
            if pending is not None:
                return self._deliver(pending)

    def _deliver(self, frame: CapturedFrame) -> CapturedFrame:
        number = int(frame.frame_id.removeprefix("rs-"))
        if self._first_number < 0:
            self._first_number = number
        self._delivered_number = number
        return frame

    def _convert(self, frames: Any) -> tuple[int, CapturedFrame] | None:
        """The depth frame's number and the frame (copied out of librealsense's buffers), or
        None for a set without depth (or without colour when colour is aligned)."""
        rs = self._rs
        if self._align is not None:
            frames = self._align.process(frames)
        depth_frame = frames.get_depth_frame()
        color_frame = frames.get_color_frame() if self._align is not None else None
        if not depth_frame or (self._align is not None and not color_frame):
            return None
        intr = depth_frame.profile.as_video_stream_profile().get_intrinsics()
        depth = np.array(depth_frame.get_data(), dtype=np.uint16, copy=True)
        if abs(self._scale_mm - 1.0) > 1e-6:
            depth = np.clip(np.rint(depth * self._scale_mm), 0, 65535).astype(np.uint16)
        number = int(depth_frame.get_frame_number())
        gap = abs(color_frame.get_timestamp() - depth_frame.get_timestamp()) / 1000.0 if color_frame else 0.0
        return number, CapturedFrame(
            depth=depth,
            intrinsics=CameraIntrinsics(float(intr.fx), float(intr.fy), float(intr.ppx), float(intr.ppy)),
            color=_rgb(rs, color_frame) if color_frame else None,
            timestamp=float(depth_frame.get_timestamp()) / 1000.0,
            frame_id=f"rs-{number}",
            extra={"colour_gap_s": gap, "half_period_s": 0.5 / max(int(depth_frame.profile.fps()), 1)},
        )

    def _wait_recording(self, pipeline: Any) -> tuple[bool, Any]:
        """The pipeline's next set; a recording ends when its playback has stopped."""
        waited = 0
        while True:
            ok, frames = pipeline.try_wait_for_frames(_POLL_MS)
            if ok:
                return ok, frames
            waited += _POLL_MS
            stopped = self._playback.current_status() == self._rs.playback_status.stopped
            if stopped or waited >= self.timeout_s * 1000:
                return False, None

    def _close(self) -> None:
        self._playback = self._pending = None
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
