"""The frame type, the frame-source protocol and what every backend shares.

A frame source is an iterator of :class:`CapturedFrame` and a context manager::

    with open_source("realsense") as source:
        for frame in source:
            ...

Opening (``__enter__`` or ``open()``) imports the driver and starts the device; a missing
driver, a missing device or an unreadable recording raises :class:`~client.errors.CaptureError`
with the install hint.  Iteration ends at the end of a recording (or after ``frames``); live
devices run until closed.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from types import ModuleType, TracebackType
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from ..errors import CaptureError
from ..numbers import parse_intrinsics
from ..wire import encode_frame

__all__ = [
    "BaseSource",
    "CameraIntrinsics",
    "CapturedFrame",
    "FrameSource",
    "Pacer",
    "import_driver",
]


class CameraIntrinsics(NamedTuple):
    """Pinhole intrinsics of the depth image, pixels: ``x = (u - cx) z / fx``."""

    fx: float
    fy: float
    cx: float
    cy: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (float(self.fx), float(self.fy), float(self.cx), float(self.cy))

    @classmethod
    def parse(cls, text: str) -> CameraIntrinsics:
        """``"fx,fy,cx,cy"`` (commas or spaces), or the nine numbers of a camera matrix ``K``
        (:func:`client.numbers.parse_intrinsics`)."""
        values = parse_intrinsics(text)
        if min(values[:2]) <= 0:
            raise ValueError(f"intrinsics: fx and fy must be positive (pixels), got {text!r}")
        return cls(*values)


@dataclass(frozen=True, eq=False)
class CapturedFrame:
    """One RGB-D frame as a camera or a recording delivers it.

    Attributes
    ----------
    depth : ndarray of uint16, shape (H, W)
        Millimetres, 0 = no reading.
    intrinsics : CameraIntrinsics
        Of the depth image, from the device's calibration (or the recording's).
    color : ndarray of uint8, shape (H, W, 3), or None
        RGB registered to the depth image (same pixel grid).
    timestamp : float or None
        Seconds on the source's clock (the device's, or the recording's); only differences
        are meaningful across sources.
    frame_id : str
        Unique within the source's run (the backend's frame counter or the recording's id).
    """

    depth: np.ndarray
    intrinsics: CameraIntrinsics
    color: np.ndarray | None = None
    timestamp: float | None = None
    frame_id: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        depth, color = self.depth, self.color
        if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype != np.uint16:
            found = f"{depth.dtype} {depth.shape}" if isinstance(depth, np.ndarray) else type(depth).__name__
            raise ValueError(f"depth: expected uint16 (H, W) millimetres, got {found}")
        if color is not None and (
            not isinstance(color, np.ndarray) or color.shape != (*depth.shape, 3) or color.dtype != np.uint8
        ):
            found = f"{color.dtype} {color.shape}" if isinstance(color, np.ndarray) else type(color).__name__
            raise ValueError(f"color: expected uint8 {(*depth.shape, 3)} registered to depth, got {found}")
        if not isinstance(self.intrinsics, CameraIntrinsics):
            object.__setattr__(self, "intrinsics", CameraIntrinsics(*self.intrinsics))

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.depth.shape[0]), int(self.depth.shape[1]))

    def to_wire(
        self,
        *,
        frame_id: str | None = None,
        floor_plane: Any = None,
        sensor_pose: Any = None,
    ) -> bytes:
        """The wire bytes of this frame (:func:`client.wire.encode_frame`)."""
        return encode_frame(
            self.depth,
            intrinsics=self.intrinsics,
            color=self.color,
            floor_plane=floor_plane,
            sensor_pose=sensor_pose,
            frame_id=self.frame_id if frame_id is None else frame_id,
            timestamp=self.timestamp,
        )


@runtime_checkable
class FrameSource(Protocol):
    """An iterator of :class:`CapturedFrame` that is also a context manager."""

    name: str

    def __enter__(self) -> FrameSource: ...
    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None: ...
    def __iter__(self) -> Iterator[CapturedFrame]: ...
    def close(self) -> None: ...


# Shared libraries the PyPI drivers load but do not ship, and the Debian package providing each.
_SYSTEM_LIBRARIES = {"libusb-1.0.so.0": "libusb-1.0-0", "libudev.so.1": "libudev1"}


def import_driver(module: str, *, backend: str, hint: str) -> ModuleType:
    """Import a camera driver, or raise one :class:`CaptureError` naming the backend and the fix.

    A driver that is installed but fails to load (a missing shared library, a NumPy ABI
    mismatch) is reported with the loader's own reason.  What the import prints to stderr
    (NumPy prints a whole traceback for an ABI mismatch) is held back and summarised.
    """
    noise = io.StringIO()
    try:
        with contextlib.redirect_stderr(noise):
            return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.split(".")[0] != module.split(".")[0]:
            raise CaptureError(
                f"{backend}: the driver module {module!r} is installed but needs {exc.name!r}", hint
            ) from None
        raise CaptureError(f"{backend}: the driver module {module!r} is not installed", hint) from None
    except Exception as exc:  # ImportError from a missing .so, AttributeError from a NumPy ABI mismatch
        if "compiled using NumPy 1.x" in noise.getvalue():
            raise CaptureError(
                f"{backend}: the driver module {module!r} is installed but was compiled against NumPy 1.x "
                f"and this environment has NumPy {np.__version__}",
                "install numpy<2 in this environment (pip install 'numpy<2')",
            ) from None
        library = re.search(r"(\S+\.so[.\d]*): cannot open shared object file", str(exc))
        if library is not None:
            package = _SYSTEM_LIBRARIES.get(library.group(1))
            hint = (
                f"install the system library {library.group(1)}"
                + (f" (Debian/Ubuntu: apt-get install {package})" if package else "")
                + f"; the driver itself: {hint}"
            )
        causes = [f"{type(exc).__name__}: {exc}"]
        cause = exc.__cause__ or exc.__context__
        while cause is not None and len(causes) < 3:
            causes.append(f"{type(cause).__name__}: {cause}")
            cause = cause.__cause__ or cause.__context__
        raise CaptureError(
            f"{backend}: the driver module {module!r} is installed but cannot be loaded "
            f"({' <- '.join(causes)})",
            hint,
        ) from None


class BaseSource:
    """Common plumbing: ``open()`` once, iterate with ``read()``, ``close()`` idempotently.

    Subclasses implement ``_open()``, ``_read() -> CapturedFrame | None`` (None at the end of
    a recording) and ``_close()``.  ``frames`` limits how many frames are delivered.
    """

    name = "source"
    live = False  # a camera delivering frames now (True), or a recording or files (False)

    def __init__(self, *, frames: int | None = None) -> None:
        if frames is not None and frames < 1:
            raise ValueError(f"frames must be positive, got {frames}")
        self.frames = frames
        self.delivered = 0
        self._opened = False
        self._closed = False

    def open(self) -> BaseSource:
        if self._closed:
            raise CaptureError(f"{self.name}: the source was closed; make a new one")
        if not self._opened:
            try:
                self._open()
            except BaseException:
                self._close_quietly()
                raise
            self._opened = True
        return self

    def __enter__(self) -> BaseSource:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def read(self) -> CapturedFrame | None:
        """The next frame, or None at the end."""
        self.open()
        if self.frames is not None and self.delivered >= self.frames:
            return None
        frame = self._read()
        if frame is not None:
            self.delivered += 1
        return frame

    def __iter__(self) -> Iterator[CapturedFrame]:
        while True:
            frame = self.read()
            if frame is None:
                return
            yield frame

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._close_quietly()

    def _close_quietly(self) -> None:
        try:
            self._close()
        except Exception:  # closing a half-opened driver must not hide the original error
            pass

    def _open(self) -> None:
        raise NotImplementedError

    def _read(self) -> CapturedFrame | None:
        raise NotImplementedError

    def _close(self) -> None:
        pass


class Pacer:
    """Real-time pacing of a replay: by the frames' timestamps, or at a fixed ``fps``.

    ``wait(timestamp)`` sleeps until the frame is due.  With ``fps`` the frames are due every
    ``1 / fps`` s; otherwise each is due ``(timestamp - first) / speed`` s after the first one
    (frames without a timestamp are not delayed).  ``restart()`` starts a new pass (looping).
    A consumer slower than real time is never made to catch up with a burst: when a frame is
    already late, the schedule moves to now.
    """

    def __init__(self, *, fps: float | None = None, speed: float = 1.0, clock: Any = time.monotonic) -> None:
        if fps is not None and not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self.fps, self.speed, self.clock = fps, speed, clock
        self._sleep = time.sleep
        self.restart()

    def restart(self) -> None:
        self._start: float | None = None
        self._first: float | None = None
        self._count = 0

    def wait(self, timestamp: float | None) -> None:
        now = self.clock()
        if self._start is None:
            self._start, self._first, self._count = now, timestamp, 1
            return
        if self.fps is not None:
            due = self._start + self._count / self.fps
        elif timestamp is None or self._first is None:
            due = now
        else:
            due = self._start + (timestamp - self._first) / self.speed
        self._count += 1
        if due > now:
            self._sleep(due - now)
        elif now - due > 0.5:  # late: re-anchor so that no burst follows
            self._start = now - (self._count - 1) / self.fps if self.fps else now
            if self.fps is None and timestamp is not None:
                self._first = timestamp
