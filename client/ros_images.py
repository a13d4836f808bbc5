"""ROS image messages as numpy arrays, and their pairing by header stamp.

Shared by the ROS bag replay (:mod:`client.capture.rosbag`) and the service's ROS 2 front end
(:mod:`service.ros2`).  The messages are ``rosbags`` message objects (``sensor_msgs/msg/Image``
and ``sensor_msgs/msg/CameraInfo`` of ROS 2, or of ROS 1 as ``rosbags`` reads them from a
``.bag``); nothing here imports ``rosbags`` itself.

Conventions (REP 118 and ``sensor_msgs/image_encodings``)
--------------------------------------------------------
- Depth ``16UC1`` (or ``mono16``) is millimetres, 0 = no reading; ``32FC1`` is metres, NaN,
  infinity and values <= 0 = no reading, rounded to the nearest millimetre (values past
  65.535 m become 0: out of range).
- Colour ``rgb8`` / ``bgr8`` (and ``rgba8`` / ``bgra8``, alpha dropped) becomes RGB ``uint8``.
- ``step`` may pad rows; ``is_bigendian`` is honoured for 16- and 32-bit pixels.
- Intrinsics are ``K`` of ``CameraInfo`` (``k`` in ROS 2, ``K`` in ROS 1): fx = K[0],
  fy = K[4], cx = K[2], cy = K[5], in pixels of the image the info describes.  An all-zero
  ``K`` (an uncalibrated camera) is refused, never guessed.  Lens distortion is ignored: depth
  registered to colour (``aligned_depth_to_color``) is already rectified by the driver.

Every malformed message raises :class:`RosImageError` (a ``ValueError``) saying what was expected
and what was found.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

__all__ = [
    "COLOR_ENCODINGS",
    "DEPTH_ENCODINGS",
    "ApproximateSync",
    "RosImageError",
    "camera_info_intrinsics",
    "image_to_depth_mm",
    "image_to_rgb",
    "stamp_ns",
]

DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
COLOR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")


class RosImageError(ValueError):
    """A ROS image or camera-info message that cannot become a frame."""


def stamp_ns(header: Any) -> int:
    """The header's stamp in nanoseconds (ROS 2 ``sec``/``nanosec``, ROS 1 ``secs``/``nsecs``)."""
    stamp = header.stamp
    sec = getattr(stamp, "sec", None)
    if sec is None:
        return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)
    return int(sec) * 1_000_000_000 + int(stamp.nanosec)


def _pixels(msg: Any, dtype: np.dtype[Any], channels: int, what: str) -> np.ndarray:
    """The ``(H, W[, C])`` pixel view of ``msg.data`` honouring ``step`` and ``is_bigendian``."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height < 1 or width < 1:
        raise RosImageError(f"{what}: image of {width} x {height} pixels is empty")
    row = width * channels * dtype.itemsize
    if step < row:
        raise RosImageError(
            f"{what}: step {step} is shorter than a row of {width} x {channels} x "
            f"{dtype.itemsize} = {row} bytes"
        )
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if data.size < step * (height - 1) + row:
        raise RosImageError(
            f"{what}: {data.size} bytes of data for {height} rows of step {step} "
            f"(expected {step * height}, encoding {msg.encoding!r}, {width} x {height})"
        )
    typed = dtype.newbyteorder(">" if int(msg.is_bigendian) else "<")
    rows = np.lib.stride_tricks.as_strided(data, shape=(height, row), strides=(step, 1))
    pixels = np.ascontiguousarray(rows).view(typed)
    shape = (height, width) if channels == 1 else (height, width, channels)
    return pixels.reshape(shape).astype(dtype.newbyteorder("="), copy=False)


def image_to_depth_mm(msg: Any) -> np.ndarray:
    """A depth ``Image`` as ``uint16`` millimetres ``(H, W)`` (0 = no reading); see the module notes."""
    encoding = str(msg.encoding)
    if encoding in ("16UC1", "mono16"):
        return _pixels(msg, np.dtype(np.uint16), 1, "depth")
    if encoding == "32FC1":
        metres = _pixels(msg, np.dtype(np.float32), 1, "depth")
        with np.errstate(invalid="ignore"):
            mm = np.rint(metres * np.float32(1000.0))
            valid = np.isfinite(mm) & (mm > 0) & (mm <= 65535)
        return np.where(valid, mm, 0).astype(np.uint16)
    raise RosImageError(
        f"depth: encoding {encoding!r} is not a depth image; expected 16UC1 (mm) or 32FC1 (m)"
    )


def image_to_rgb(msg: Any) -> np.ndarray:
    """A colour ``Image`` as RGB ``uint8`` ``(H, W, 3)``."""
    encoding = str(msg.encoding)
    if encoding not in COLOR_ENCODINGS:
        raise RosImageError(
            f"color: encoding {encoding!r} is not supported; expected one of {', '.join(COLOR_ENCODINGS)}"
        )
    channels = 4 if encoding.endswith("a8") else 3
    pixels = _pixels(msg, np.dtype(np.uint8), channels, "color")
    if encoding.startswith("bgr"):
        return np.ascontiguousarray(pixels[:, :, 2::-1])
    return np.ascontiguousarray(pixels[:, :, :3])


def camera_info_intrinsics(msg: Any) -> tuple[tuple[float, float, float, float], tuple[int, int]]:
    """``((fx, fy, cx, cy), (height, width))`` of a ``CameraInfo``; refuses an uncalibrated ``K``."""
    k = getattr(msg, "k", None)
    if k is None:
        k = getattr(msg, "K", None)
    if k is None:
        raise RosImageError("camera_info: the message has no K matrix")
    values = [float(v) for v in np.asarray(k, dtype=np.float64).reshape(-1)]
    if len(values) != 9:
        raise RosImageError(f"camera_info: K must hold 9 values, got {len(values)}")
    fx, fy, cx, cy = values[0], values[4], values[2], values[5]
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise RosImageError(
            f"camera_info: K gives fx = {fx}, fy = {fy}, cx = {cx}, cy = {cy}; the camera is not "
            "calibrated (fx and fy must be positive)"
        )
    return (fx, fy, cx, cy), (int(msg.height), int(msg.width))


T = TypeVar("T")


@dataclass(frozen=True)
class _Stamped(Generic[T]):
    stamp: int  # ns
    item: T


class ApproximateSync(Generic[T]):
    """Pair a primary stream (depth) with a secondary one (colour) by stamp, within ``slop``.

    ``message_filters``' ApproximateTime for two streams, driven by depth: each message is used
    at most once, pairs come out in stamp order, and a depth ``d`` is paired with its nearest
    colour ``c`` once no colour yet to come can be nearer (one stamped at or after ``d`` has
    arrived), unless a depth already queued is nearer to ``c`` (then ``d`` is dropped).  So with
    equal stamps a pair is emitted at once, otherwise at the next colour; unlike ApproximateTime
    it does not also wait for the next depth (which could only be nearer to ``c`` if depth ran
    faster than colour), a frame of latency less.
    A depth that no colour can match any more (every colour yet to come is later than
    ``d + slop``) is dropped (``on_drop(item, "unmatched")``).

    Queues are bounded (``queue_size`` per stream, the oldest dropped with reason ``"queue"``)
    and an out-of-order message (stamped at or before the last emitted pair) is dropped with
    ``"late"``.  ``push_primary`` / ``push_secondary`` return the pairs ready, oldest first.
    """

    def __init__(
        self,
        slop_ns: int,
        *,
        queue_size: int = 8,
        on_drop: Callable[[T, str], None] | None = None,
    ) -> None:
        if slop_ns < 0:
            raise ValueError(f"slop must be >= 0, got {slop_ns} ns")
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        self.slop_ns = slop_ns
        self.queue_size = queue_size
        self.on_drop = on_drop
        self._primary: deque[_Stamped[T]] = deque()
        self._secondary: deque[_Stamped[T]] = deque()
        self._newest_primary: int | None = None
        self._newest_secondary: int | None = None
        self._last_primary: int | None = None  # stamps of the last emitted pair
        self._last_secondary: int | None = None

    def _drop(self, entry: _Stamped[T], reason: str) -> None:
        if self.on_drop is not None:
            self.on_drop(entry.item, reason)

    def _push(self, queue: deque[_Stamped[T]], stamp: int, item: T, last: int | None) -> bool:
        entry = _Stamped(int(stamp), item)
        if (last is not None and entry.stamp <= last) or (queue and entry.stamp <= queue[-1].stamp):
            self._drop(entry, "late")
            return False
        queue.append(entry)
        while len(queue) > self.queue_size:
            self._drop(queue.popleft(), "queue")
        return True

    def push_primary(self, stamp: int, item: T) -> list[tuple[int, T, T]]:
        if self._push(self._primary, stamp, item, self._last_primary):
            self._newest_primary = int(stamp)
        return self._match()

    def push_secondary(self, stamp: int, item: T) -> list[tuple[int, T, T]]:
        if self._push(self._secondary, stamp, item, self._last_secondary):
            self._newest_secondary = int(stamp)
        return self._match()

    def _match(self) -> list[tuple[int, T, T]]:
        """``(depth stamp, depth item, colour item)`` of every settled pair."""
        out: list[tuple[int, T, T]] = []
        while self._primary:
            d = self._primary[0]
            if self._newest_secondary is None:
                return out
            # the nearest colour in the queue
            best = min(self._secondary, key=lambda c: abs(c.stamp - d.stamp), default=None)
            if best is None or abs(best.stamp - d.stamp) > self.slop_ns:
                if self._newest_secondary > d.stamp + self.slop_ns:  # no colour yet to come can match
                    self._drop(self._primary.popleft(), "unmatched")
                    continue
                return out  # wait for colour
            if self._newest_secondary < d.stamp:  # a later colour could be nearer
                return out
            # a depth already queued nearer to this colour takes it
            gap = abs(d.stamp - best.stamp)
            if any(p is not d and abs(p.stamp - best.stamp) < gap for p in self._primary):
                self._drop(self._primary.popleft(), "unmatched")
                continue
            self._primary.popleft()
            while self._secondary and self._secondary[0].stamp <= best.stamp:
                entry = self._secondary.popleft()
                if entry is not best:
                    self._drop(entry, "unmatched")
            self._last_primary, self._last_secondary = d.stamp, best.stamp
            out.append((d.stamp, d.item, best.item))
        return out

    def take_primary_alone(self) -> list[tuple[int, T]]:
        """Every queued depth message, removed (for when the colour stream has gone silent)."""
        out = [(p.stamp, p.item) for p in self._primary]
        self._primary.clear()
        if out:
            self._last_primary = out[-1][0]
        return out

    def pending(self) -> tuple[int, int]:
        """Queued ``(depth, colour)`` messages."""
        return len(self._primary), len(self._secondary)
