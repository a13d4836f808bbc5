"""Frame sources: RGB-D cameras, their recordings, recorded sessions and plain files.

Every source is an iterator of :class:`CapturedFrame` and a context manager; the camera driver
is imported only when a source is opened, and a missing driver, a missing device or an
unreadable file raises one :class:`~client.errors.CaptureError` with the fix.

=============  ===============================================  ==================================
spec           source                                           driver (install)
=============  ===============================================  ==================================
``realsense``  Intel RealSense, depth aligned to colour         ``pip install pyrealsense2``
``k4a``        Azure Kinect / Orbbec Femto, colour to depth     ``pip install pyk4a-bundle``
``kinect2``    Kinect v2, libfreenect2 registration             pylibfreenect2 (source-built)
``kinect1``    Kinect v1, registered depth                      ``apt-get install libfreenect-dev``
``openni``     OpenNI2 devices, depth-to-colour registration    ``apt-get install libopenni2-0``
``replay:P``   session dir, image pairs, PCD, .bag, .mkv, .oni  (none; PCD: the full install)
``rosbag:P``   ROS bag: rosbag2 .db3/.mcap, ROS 1 .bag topics   ``pip install rosbags``
=============  ===============================================  ==================================

A spec may name a device or a recording after a colon: ``realsense:SERIAL``,
``realsense:walk.bag``, ``k4a:1``, ``k4a:walk.mkv``, ``kinect2:SERIAL``, ``kinect1:1``,
``openni:walk.oni``.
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
    """The replay source for ``path``: a session directory, image pairs, PCD, ``.bag``, ``.mkv``
    or ``.oni`` (not opened yet).

    ``realtime`` paces sessions and device recordings by their timestamps; ``fps`` paces at a
    fixed rate instead (the only pacing for image files and PCD, which have no timestamps).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.exists():
        raise CaptureError(f"replay: {p} does not exist")
    if p.is_dir() and is_session(p):
        return SessionSource(p, realtime=realtime, fps=fps, loop=loop, frames=frames)
    if suffix == ".bag":
        from .realsense import RealSenseSource

        return RealSenseSource(bag=p, realtime=realtime, loop=loop, color=color, frames=frames)
    if suffix == ".mkv":
        from .k4a import K4ASource

        return K4ASource(mkv=p, loop=loop, frames=frames)
    if suffix == ".oni":
        from .openni import OpenNISource

        return OpenNISource(oni=p, loop=loop, color=color, frames=frames)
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


def open_source(spec: str, **options: Any) -> BaseSource:
    """The source for a spec such as ``"realsense"`` or ``"replay:walk/"`` (not opened yet).

    Options are passed to the source: ``frames`` for all; ``fps``, ``realtime``, ``loop``,
    ``intrinsics``, ``depth_unit_mm`` for replay; ``color`` for cameras and replay; ``loop``
    and ``realtime`` also for ``realsense:FILE.bag``.  Options a source does not take are
    ignored, so a CLI can pass the same set to every backend.
    """
    kind, _, arg = str(spec).partition(":")
    kind = kind.strip().lower()
    frames = options.get("frames")
    color = options.get("color", True)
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

        if arg.lower().endswith(".bag"):
            return RealSenseSource(
                bag=arg,
                realtime=options.get("realtime", True),
                loop=options.get("loop", False),
                color=color,
                frames=frames,
            )
        return RealSenseSource(serial=arg or None, color=color, frames=frames)
    if kind == "k4a":
        from .k4a import K4ASource

        if arg.lower().endswith(".mkv"):
            return K4ASource(mkv=arg, loop=options.get("loop", False), frames=frames)
        return K4ASource(
            device_id=int(arg or 0), color_resolution="RES_720P" if color else "OFF", frames=frames
        )
    if kind == "kinect2":
        from .kinect2 import Kinect2Source

        return Kinect2Source(serial=arg or None, color=color, frames=frames)
    if kind == "kinect1":
        from .kinect1 import Kinect1Source

        return Kinect1Source(index=int(arg or 0), color=color, frames=frames)
    if kind == "openni":
        from .openni import OpenNISource

        if arg.lower().endswith(".oni"):
            return OpenNISource(oni=arg, loop=options.get("loop", False), color=color, frames=frames)
        return OpenNISource(uri=arg or None, color=color, frames=frames)
    raise CaptureError(
        f"unknown source {spec!r}",
        f"expected one of {', '.join(b for b in BACKENDS if b != 'replay')}, replay:PATH or rosbag:PATH",
    )
