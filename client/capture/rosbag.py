"""Replay of ROS bags: rosbag2 (``.db3`` SQLite or ``.mcap``, a file or its directory) and ROS 1 ``.bag``.

``rosbag:PATH`` with ``depth_topic`` (``--depth-topic``), optionally ``color_topic`` and
``camera_info_topic``.  The bag is read with ``rosbags`` (``pip install rosbags``, or
``fcm-people[ros2]``), which reads all three formats, messages in recorded order:

- depth ``sensor_msgs/Image`` ``16UC1`` / ``mono16`` (mm) or ``32FC1`` (m), colour ``rgb8`` /
  ``bgr8`` registered to it (same size), conversions as :mod:`client.ros_images`;
- intrinsics from the depth image's ``sensor_msgs/CameraInfo``, never guessed: by default the
  ``camera_info`` beside the depth topic (``.../aligned_depth_to_color/image_raw`` ->
  ``.../aligned_depth_to_color/camera_info``), or librealsense's recorder layout
  (``.../Depth_0/image/data`` -> ``.../Depth_0/info/camera_info``).  Depth images recorded
  before the first camera_info are skipped (``skipped_no_info`` counts them);
- depth and colour are paired by header stamp within ``slop_s`` as the service pairs live
  topics (:class:`client.ros_images.ApproximateSync`);
- pacing as the other replays: by the depth images' header stamps (``realtime``, the default),
  at a fixed ``fps``, or as fast as read; ``loop`` starts again at the end with frame ids
  ``<stamp>@<pass>``.  Frame ids are the depth stamps, ``<sec>.<nanosec>``.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import CaptureError
from ..ros_images import (
    ApproximateSync,
    RosImageError,
    camera_info_intrinsics,
    image_to_depth_mm,
    image_to_rgb,
    stamp_ns,
)
from .base import BaseSource, CameraIntrinsics, CapturedFrame, Pacer

__all__ = ["RosbagSource", "default_camera_info_topic"]

_HINT = "pip install rosbags (or pip install 'fcm-people[ros2]')"


def default_camera_info_topic(depth_topic: str, topics: set[str]) -> str | None:
    """The camera_info topic of ``depth_topic`` among ``topics`` (see the module docstring)."""
    parent = depth_topic.rstrip("/").rsplit("/", 1)[0]
    candidates = [f"{parent}/camera_info"]
    if parent.endswith("/image"):
        candidates.append(f"{parent.rsplit('/', 1)[0]}/info/camera_info")
    return next((c for c in candidates if c in topics), None)


class RosbagSource(BaseSource):
    """Frames of a ROS bag's depth (and colour) topics; see the module docstring."""

    name = "rosbag"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        depth_topic: str | None,
        color_topic: str | None = None,
        camera_info_topic: str | None = None,
        color: bool = True,
        realtime: bool = True,
        fps: float | None = None,
        loop: bool = False,
        slop_s: float = 0.05,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        if not depth_topic:
            raise CaptureError(
                f"rosbag: name the depth topic of {path}",
                "--depth-topic /camera/camera/aligned_depth_to_color/image_raw",
            )
        self.path = Path(path)
        self.depth_topic = depth_topic
        self.color_topic = color_topic if color else None
        self.camera_info_topic = camera_info_topic
        self.loop = loop
        self.slop_ns = round(slop_s * 1e9)
        self.pacer = Pacer(fps=fps) if realtime or fps else None
        self.skipped_no_info = 0
        self._reader: Any = None
        self._connections: list[Any] = []
        self._messages: Iterator[tuple[Any, int, bytes]] | None = None
        self._ready: deque[CapturedFrame] = deque()
        self._pass = 0
        self._sync: ApproximateSync[Any] | None = None
        self._intrinsics: tuple[float, float, float, float] | None = None
        self._info_shape: tuple[int, int] = (0, 0)

    def _open(self) -> None:
        try:
            from rosbags.highlevel import AnyReader
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise CaptureError("rosbag: the rosbags package is not installed", _HINT) from None
        if not self.path.exists():
            raise CaptureError(f"rosbag: {self.path} does not exist")
        try:
            self._reader = AnyReader([self.path], default_typestore=get_typestore(Stores.LATEST))
            self._reader.open()
        except Exception as exc:  # rosbags' own errors: not a bag, unknown storage, ...
            raise CaptureError(f"rosbag: cannot read {self.path} ({type(exc).__name__}: {exc})") from None
        by_topic = {c.topic: c for c in self._reader.connections}
        images = sorted(t for t, c in by_topic.items() if c.msgtype.endswith("/Image"))
        infos = sorted(t for t, c in by_topic.items() if c.msgtype.endswith("/CameraInfo"))
        for what, topic in (("depth", self.depth_topic), ("colour", self.color_topic)):
            if topic is not None and topic not in images:
                raise CaptureError(
                    f"rosbag: no {what} image topic {topic} in {self.path}",
                    f"its sensor_msgs/Image topics: {', '.join(images) or 'none'}",
                )
        info = self.camera_info_topic or default_camera_info_topic(self.depth_topic, set(infos))
        if info is None or info not in infos:
            raise CaptureError(
                f"rosbag: no camera_info for {self.depth_topic} in {self.path} "
                "(intrinsics are never guessed)",
                f"give --camera-info-topic; its sensor_msgs/CameraInfo topics: {', '.join(infos) or 'none'}",
            )
        self.camera_info_topic = info
        wanted = {self.depth_topic, info} | ({self.color_topic} if self.color_topic else set())
        self._connections = [c for c in self._reader.connections if c.topic in wanted]
        self._restart()

    def _restart(self) -> None:
        self._messages = iter(self._reader.messages(connections=self._connections))
        self._sync = ApproximateSync(self.slop_ns) if self.color_topic else None
        if self.pacer is not None:
            self.pacer.restart()

    def _close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def _deserialize(self, connection: Any, raw: bytes) -> Any:
        try:
            return self._reader.deserialize(raw, connection.msgtype)
        except Exception as exc:
            raise CaptureError(
                f"rosbag: a {connection.msgtype} message on {connection.topic} is malformed ({exc})"
            ) from None

    def _frame(self, stamp: int, depth_msg: Any, color_msg: Any | None) -> CapturedFrame:
        assert self._intrinsics is not None
        try:
            depth = image_to_depth_mm(depth_msg)
            color = None if color_msg is None else image_to_rgb(color_msg)
        except RosImageError as exc:
            raise CaptureError(f"rosbag: {exc}") from None
        if depth.shape != self._info_shape:
            raise CaptureError(
                f"rosbag: {self.camera_info_topic} describes {self._info_shape[1]} x {self._info_shape[0]} "
                f"pixels, the depth images of {self.depth_topic} have {depth.shape[1]} x {depth.shape[0]}",
                "give the depth image's own camera_info with --camera-info-topic",
            )
        if color is not None and color.shape[:2] != depth.shape:
            raise CaptureError(
                f"rosbag: colour {self.color_topic} is {color.shape[1]} x {color.shape[0]}, depth "
                f"{depth.shape[1]} x {depth.shape[0]}: colour must be registered to depth",
                "record the aligned topics (aligned_depth_to_color) or replay with --no-color",
            )
        sec, nsec = divmod(stamp, 1_000_000_000)
        frame_id = f"{sec}.{nsec:09d}" + (f"@{self._pass}" if self._pass else "")
        return CapturedFrame(
            depth=depth,
            intrinsics=CameraIntrinsics(*self._intrinsics),
            color=color,
            timestamp=stamp / 1e9,
            frame_id=frame_id,
        )

    def _next_pairs(self) -> bool:
        """Read messages until frames are ready; False at the end of the bag."""
        assert self._messages is not None
        for connection, _, raw in self._messages:
            msg = self._deserialize(connection, raw)
            if connection.topic == self.camera_info_topic:
                try:
                    self._intrinsics, self._info_shape = camera_info_intrinsics(msg)
                except RosImageError as exc:
                    raise CaptureError(f"rosbag: {self.camera_info_topic}: {exc}") from None
                continue
            stamp = stamp_ns(msg.header)
            if connection.topic == self.depth_topic:
                if self._intrinsics is None:
                    self.skipped_no_info += 1
                    continue
                if self._sync is None:
                    pairs = [(stamp, msg, None)]
                else:
                    pairs = self._sync.push_primary(stamp, msg)
            else:
                assert self._sync is not None
                pairs = self._sync.push_secondary(stamp, msg)
            for s, d, c in pairs:
                self._ready.append(self._frame(s, d, c))
            if self._ready:
                return True
        return False

    def _read(self) -> CapturedFrame | None:
        while not self._ready:
            if self._next_pairs():
                break
            if not self.loop:
                return None
            self._pass += 1
            self._restart()
            if not self._next_pairs() and not self._ready:
                return None  # a bag without a single frame: looping would spin
        frame = self._ready.popleft()
        if self.pacer is not None:
            self.pacer.wait(frame.timestamp)
        return frame
