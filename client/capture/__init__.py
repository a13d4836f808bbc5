"""Frame sources: RGB-D cameras, their recordings, recorded sessions and plain files.

Every source is an iterator of :class:`CapturedFrame` and a context manager; the camera driver
is imported only when a source is opened, and a missing driver, a missing device or an
unreadable file raises one :class:`~client.errors.CaptureError` with the fix.

=============  ===============================================  ==================================
spec           source                                           driver (install)
=============  ===============================================  ==================================
``realsense``  Intel RealSense, depth aligned to colour         ``pip install "fcm-people[realsense]"``
``k4a``        Azure Kinect / Orbbec Femto, colour to depth     ``pip install "fcm-people[k4a]"``
``kinect2``    Kinect v2, libfreenect2 registration             pylibfreenect2 (source-built)
``kinect1``    Kinect v1, registered depth                      ``apt-get install libfreenect-dev``
``openni``     OpenNI2 devices, depth-to-colour registration    ``apt-get install libopenni2-dev``
``replay:P``   session dir, image pairs, PCD, .bag, .db3, .mkv,  (none; PCD: the full install)
               .oni
``rosbag:P``   ROS bag: rosbag2 .db3/.mcap, ROS 1 .bag topics   ``pip install "fcm-people[ros2]"``
=============  ===============================================  ==================================

A spec may name a device or a recording after a colon: ``realsense:SERIAL``,
``realsense:walk.bag`` (or ``.db3``), ``k4a:1``, ``k4a:walk.mkv``, ``kinect2:SERIAL``,
``kinect1:1``, ``openni:URI``, ``openni:walk.oni``.  What follows the colon is a recording when
it ends with the backend's recording suffix or names an existing file; otherwise a device.
Recordings carry their intrinsics (the camera's calibration at recording time).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, FrameSource, Pacer
from .files import ImagePairSource, PcdSource
from .session import SessionRecorder, SessionSource, is_session, record

__all__ = [
    "BACKENDS",
    "BaseSource",
    "CameraIntrinsics",
    "CaptureError",
    "CapturedFrame",
    "FrameSource",
    "ImagePairSource",
    "Pacer",
    "PcdSource",
    "SessionRecorder",
    "SessionSource",
    "is_session",
    "open_replay",
    "open_source",
    "record",
]

BACKENDS = ("realsense", "k4a", "kinect2", "kinect1", "openni", "replay")


def open_replay(
    path: str | os.PathLike[str],
    *,
    intrinsics: CameraIntrinsics | str | None = None,
    fps: float | None = None,
    realtime: bool = True,
    loop: bool = False,
    frames: int | None = None,
    depth_unit_mm: float = 1.0,
    color: bool = True,
) -> BaseSource:
    """The replay source for ``path``: a session directory, image pairs, PCD, a RealSense
    ``.bag``/``.db3``, an Azure Kinect ``.mkv`` or an OpenNI ``.oni`` (not opened yet).

    ``realtime`` paces sessions and device recordings by their timestamps; ``fps`` paces at a
    fixed rate instead (the only pacing for image files and PCD, which have no timestamps).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.exists():
        raise CaptureError(f"replay: {p} does not exist")
    if p.is_dir() and is_session(p):
        return SessionSource(p, realtime=realtime, fps=fps, loop=loop, frames=frames)
    if suffix in _RECORDINGS:
        return _recording(
            _RECORDINGS[suffix],
            p,
            realtime=realtime,
            loop=loop,
            color=color,
            frames=frames,
            intrinsics=intrinsics,
        )
    if suffix == ".pcd" or (p.is_dir() and any(p.glob("*.pcd")) and not _has_images(p)):
        return PcdSource(p, intrinsics=intrinsics, fps=fps, loop=loop, frames=frames)
    return ImagePairSource(
        p,
        intrinsics=intrinsics,
        depth_unit_mm=depth_unit_mm,
        color=color,
        fps=fps,
        loop=loop,
        frames=frames,
    )


def _has_images(path: Path) -> bool:
    return (path / "depth").is_dir() or any(path.glob("*depth*.png"))


# The recording formats each backend's SDK writes and plays back.
_RECORDINGS = {".bag": "realsense", ".db3": "realsense", ".mkv": "k4a", ".oni": "openni"}


def _recording(
    kind: str,
    path: str | os.PathLike[str],
    *,
    realtime: bool = True,
    loop: bool = False,
    color: bool = True,
    frames: int | None = None,
    intrinsics: CameraIntrinsics | str | None = None,
) -> BaseSource:
    """The source of a recording of ``kind``'s SDK; ``intrinsics`` only for a ``.oni`` that
    stores no field of view (the others always store their calibration)."""
    if kind == "realsense":
        from .realsense import RealSenseSource

        return RealSenseSource(bag=path, realtime=realtime, loop=loop, color=color, frames=frames)
    if kind == "k4a":
        from .k4a import K4ASource

        return K4ASource(mkv=path, loop=loop, color=color, frames=frames)
    from .openni import OpenNISource

    return OpenNISource(oni=path, loop=loop, color=color, frames=frames, intrinsics=intrinsics)


def _names_recording(kind: str, arg: str) -> bool:
    """Whether the text after ``kind:`` is a recording: the backend's suffix, or an existing file
    (a serial number or a device URI is neither)."""
    if not arg:
        return False
    suffixes = tuple(s for s, k in _RECORDINGS.items() if k == kind)
    if arg.lower().endswith(suffixes):
        return True
    path = Path(arg)
    if path.is_dir():
        raise CaptureError(
            f"{kind}: {arg} is a directory; expected a recording ({' or '.join(suffixes)})",
            f"replay a session directory or images with replay:{arg}",
        )
    if path.is_file():
        raise CaptureError(
            f"{kind}: {arg} is not a {kind} recording (expected {' or '.join(suffixes)})",
            f"replay other files with replay:{arg}",
        )
    return False


def open_source(spec: str, **options: Any) -> BaseSource:
    """The source for a spec such as ``"realsense"`` or ``"replay:walk/"`` (not opened yet).

    Options are passed to the source: ``frames`` and ``color`` for all; ``fps``, ``realtime``,
    ``loop``, ``intrinsics``, ``depth_unit_mm`` for replay; ``loop`` and ``realtime`` also for
    the recordings ``realsense:FILE``, ``k4a:FILE`` and ``openni:FILE``; ``intrinsics`` also for
    OpenNI (used only when it reports no field of view).  Options a source does not take are
    ignored, so a CLI can pass the same set to every backend.
    """
    kind, _, arg = str(spec).partition(":")
    kind = kind.strip().lower()
    frames = options.get("frames")
    color = options.get("color", True)
    if kind in ("realsense", "k4a", "openni") and _names_recording(kind, arg):
        given = {k: options[k] for k in ("realtime", "loop", "intrinsics") if k in options}
        return _recording(kind, arg, color=color, frames=frames, **given)
    if kind == "replay":
        if not arg:
            raise CaptureError("replay: give a path, as replay:PATH")
        keys = ("intrinsics", "fps", "realtime", "loop", "depth_unit_mm", "color")
        return open_replay(arg, frames=frames, **{k: options[k] for k in keys if k in options})
    if kind == "rosbag":  # ROS topics of any bag (client.capture.rosbag); replay:x.bag is RealSense's
        from .rosbag import RosbagSource

        wanted = ("depth_topic", "color_topic", "camera_info_topic", "color", "realtime", "fps", "loop")
        return RosbagSource(arg, frames=frames, **{k: options[k] for k in wanted if k in options})
    if kind == "realsense":
        from .realsense import RealSenseSource

        return RealSenseSource(serial=arg or None, color=color, frames=frames)
    if kind == "k4a":
        from .k4a import K4ASource

        return K4ASource(device_id=_index(kind, arg), color=color, frames=frames)
    if kind == "kinect2":
        from .kinect2 import Kinect2Source

        return Kinect2Source(serial=arg or None, color=color, frames=frames)
    if kind == "kinect1":
        from .kinect1 import Kinect1Source

        return Kinect1Source(index=_index(kind, arg), color=color, frames=frames)
    if kind == "openni":
        from .openni import OpenNISource

        return OpenNISource(uri=arg or None, color=color, frames=frames, intrinsics=options.get("intrinsics"))
    raise CaptureError(
        f"unknown source {spec!r}",
        f"expected one of {', '.join(b for b in BACKENDS if b != 'replay')}, replay:PATH or rosbag:PATH",
    )


def _index(kind: str, arg: str) -> int:
    """The device number after ``kind:`` (0 when none is given)."""
    try:
        index = int(arg or 0)
    except ValueError:
        index = -1
    if index < 0:
        suffix = " or a .mkv recording" if kind == "k4a" else ""
        raise CaptureError(
            f"{kind}: expected a device number (0, 1, ...){suffix} after the colon, got {arg!r}"
        )
    return index
