"""Recorded sessions: the recorder, the replay source, and the directory format they share.

Format (version 1)
------------------
A session is a directory::

    SESSION/
      session.json        {"format": "fcm-people-session", "version": 1, "created": ISO-8601,
                           "source": "realsense", "frames": N (null while recording),
                           "metadata": {...}}
      frames.jsonl        one JSON object per frame, in capture order:
                          {"index": i, "frame_id": "...", "timestamp": seconds or null,
                           "intrinsics": [fx, fy, cx, cy], "depth": "depth/000000.png",
                           "color": "color/000000.png" or null}
      depth/000000.png    16-bit gray PNG: the depth in millimetres (0 = no reading)
      color/000000.png    8-bit RGB PNG, registered to the depth image

Numbers are written with Python's shortest round-tripping ``repr`` and the PNGs are lossless,
so a replay gives back exactly the arrays, intrinsics, timestamps and frame ids that were
recorded.  ``frames.jsonl`` is appended (and flushed) frame by frame, after the frame's PNGs
are written, so a recording cut short (power loss, Ctrl-C) replays up to its last complete
line; ``session.json`` gets the frame count when the recorder closes.  The PNGs are ordinary
files any image tool opens.  They are written and read with numpy and zlib only
(:mod:`client.capture.png`): recording and replay need neither OpenCV nor Pillow.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from ..errors import CaptureError
from .base import BaseSource, CameraIntrinsics, CapturedFrame, Pacer
from .png import PngError, read_png, write_png

__all__ = ["FORMAT", "VERSION", "SessionRecorder", "SessionSource", "is_session", "record"]

FORMAT = "fcm-people-session"
VERSION = 1
SESSION_FILE = "session.json"
FRAMES_FILE = "frames.jsonl"


def is_session(path: str | os.PathLike[str]) -> bool:
    """True if ``path`` is a session directory (it holds ``session.json``)."""
    return (Path(path) / SESSION_FILE).is_file()


class SessionRecorder:
    """Write frames into a new session directory (a context manager).

    Parameters
    ----------
    out : path
        The session directory; created, and must be empty if it exists.
    source : str
        What recorded it (goes into ``session.json``).
    metadata : mapping, optional
        JSON-serialisable extras for ``session.json`` (robot id, sensor pose, notes).
    level : int
        zlib level of the PNGs (1: fast, about 5 ms per VGA depth image; 9: smallest).
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        *,
        source: str = "",
        metadata: Mapping[str, Any] | None = None,
        level: int = 1,
    ) -> None:
        self.out = Path(out)
        self.source = source
        self.metadata = dict(metadata or {})
        self.level = level
        self.count = 0
        self._frames: Any = None
        self._created = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")

    def open(self) -> SessionRecorder:
        if self._frames is not None:
            return self
        if self.out.exists() and (not self.out.is_dir() or any(self.out.iterdir())):
            raise CaptureError(f"record: {self.out} exists and is not an empty directory")
        try:
            (self.out / "depth").mkdir(parents=True, exist_ok=True)
            (self.out / "color").mkdir(exist_ok=True)
            self._write_session(None)
            self._frames = (self.out / FRAMES_FILE).open("w", encoding="utf-8")
        except OSError as exc:
            raise CaptureError(
                f"record: cannot create the session {self.out} ({exc.strerror or exc})"
            ) from None
        return self

    def _write_session(self, frames: int | None) -> None:
        doc = {
            "format": FORMAT,
            "version": VERSION,
            "created": self._created,
            "source": self.source,
            "frames": frames,
            "metadata": self.metadata,
        }
        tmp = self.out / (SESSION_FILE + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, self.out / SESSION_FILE)

    def write(self, frame: CapturedFrame) -> None:
        """Append one frame."""
        self.open()
        name = f"{self.count:06d}.png"
        depth_rel, color_rel = f"depth/{name}", None
        try:
            write_png(self.out / depth_rel, frame.depth, level=self.level)
            if frame.color is not None:
                color_rel = f"color/{name}"
                write_png(self.out / color_rel, frame.color, level=self.level)
            line = {
                "index": self.count,
                "frame_id": frame.frame_id,
                "timestamp": frame.timestamp,
                "intrinsics": list(frame.intrinsics.as_tuple()),
                "depth": depth_rel,
                "color": color_rel,
            }
            self._frames.write(json.dumps(line, allow_nan=False) + "\n")
            self._frames.flush()
        except OSError as exc:
            raise CaptureError(
                f"record: cannot write frame {self.count} to {self.out} ({exc.strerror or exc})"
            ) from None
        self.count += 1

    def close(self) -> None:
        if self._frames is not None:
            frames, self._frames = self._frames, None
            frames.close()
            self._write_session(self.count)

    def __enter__(self) -> SessionRecorder:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def record(
    frames: Iterable[CapturedFrame],
    out: str | os.PathLike[str],
    *,
    count: int | None = None,
    source: str = "",
    metadata: Mapping[str, Any] | None = None,
) -> int:
    """Record ``frames`` (at most ``count``) into the session ``out``; returns how many."""
    with SessionRecorder(out, source=source, metadata=metadata) as recorder:
        for frame in frames:
            if count is not None and recorder.count >= count:
                break
            recorder.write(frame)
        return recorder.count


class SessionSource(BaseSource):
    """Replay a session directory written by :class:`SessionRecorder`.

    Parameters
    ----------
    path : path
        The session directory.
    realtime : bool
        Pace frames by their recorded timestamps (or ``fps``); False: as fast as they are read.
    fps : float, optional
        Pace at this rate instead of by the timestamps.
    loop : bool
        Start again at the end, forever; frame ids of later passes get a ``@pass`` suffix
        (``rs-17@2``) so that results stay matched to their frames.
    speed : float
        Time scale of timestamp pacing (2.0 = twice as fast).
    """

    name = "replay"

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        realtime: bool = True,
        fps: float | None = None,
        loop: bool = False,
        speed: float = 1.0,
        frames: int | None = None,
    ) -> None:
        super().__init__(frames=frames)
        self.path = Path(path)
        self.loop = loop
        self.pacer = Pacer(fps=fps, speed=speed) if realtime or fps else None
        self.info: dict[str, Any] = {}
        self.entries: list[dict[str, Any]] = []
        self._next = 0
        self._pass = 0

    def _open(self) -> None:
        try:
            self.info = json.loads((self.path / SESSION_FILE).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise CaptureError(
                f"replay: {self.path} is not a session directory (no {SESSION_FILE})"
            ) from None
        except (OSError, ValueError) as exc:
            raise CaptureError(f"replay: cannot read {self.path / SESSION_FILE} ({exc})") from None
        if self.info.get("format") != FORMAT or self.info.get("version") != VERSION:
            raise CaptureError(
                f"replay: {self.path / SESSION_FILE} is format {self.info.get('format')!r} version "
                f"{self.info.get('version')!r}; this client reads {FORMAT!r} version {VERSION}"
            )
        try:
            lines = (self.path / FRAMES_FILE).read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            raise CaptureError(
                f"replay: cannot read {self.path / FRAMES_FILE} ({exc.strerror or exc})"
            ) from None
        for number, line in enumerate(lines, 1):
            try:
                self.entries.append(json.loads(line))
            except ValueError:
                if number == len(lines):  # a recording cut short mid-line
                    break
                raise CaptureError(f"replay: {self.path / FRAMES_FILE} line {number} is not JSON") from None
        if not self.entries:
            raise CaptureError(f"replay: the session {self.path} has no frames")

    def _load(self, entry: dict[str, Any]) -> CapturedFrame:
        try:
            depth = read_png(self.path / entry["depth"])
            color = read_png(self.path / entry["color"]) if entry.get("color") else None
            frame = CapturedFrame(
                depth=depth,
                intrinsics=CameraIntrinsics(*(float(v) for v in entry["intrinsics"])),
                color=color,
                timestamp=None if entry.get("timestamp") is None else float(entry["timestamp"]),
                frame_id=str(entry.get("frame_id", "")),
            )
        except (OSError, PngError, KeyError, TypeError, ValueError) as exc:
            raise CaptureError(
                f"replay: frame {entry.get('index')} of {self.path} is unreadable ({exc})"
            ) from None
        return frame

    def _read(self) -> CapturedFrame | None:
        if self._next >= len(self.entries):
            if not self.loop:
                return None
            self._next, self._pass = 0, self._pass + 1
            if self.pacer is not None:
                self.pacer.restart()
        frame = self._load(self.entries[self._next])
        self._next += 1
        if self._pass:
            frame = CapturedFrame(
                depth=frame.depth,
                intrinsics=frame.intrinsics,
                color=frame.color,
                timestamp=frame.timestamp,
                frame_id=f"{frame.frame_id}@{self._pass}",
            )
        if self.pacer is not None:
            self.pacer.wait(frame.timestamp)
        return frame
