"""The live board: each robot's latest frame and result, for the live view (``service.api.view``).

Both front ends hand it every result they publish (:meth:`LiveBoard.offer`): the robot, the
frame as it arrived (wire bytes, or the function that decodes an upload) and the result JSON.
That call only stores references under a lock, replacing what the robot had pending: it never
decodes, copies or waits, so detection goes as fast with viewers as without.

One renderer thread turns a robot's pending frame into a :class:`Snapshot`: the frame's colour
(or its depth in grey, as ``?overlay=png`` draws it) downscaled to at most ``preview_px`` on
its longest side and encoded as JPEG, with the result's domains, each given its overlay kind
and label (:func:`service.core.overlay.domain_kind`, :func:`~service.core.overlay.domain_label`),
ready to send as one JSON text.  It renders a robot at most ``fps`` times a second while a
viewer watches and once a second while none does (so that a viewer who connects sees every
robot's recent frame at once); what arrives in between replaces the pending frame: latest wins.

Bounds
------
At most ``max_robots`` robots (a new robot takes the place of one silent for five minutes, else
it is not shown and ``refused`` counts its results);
per robot one pending frame (a reference to what the front end already held, released when
rendered, at the latest after a second) and one snapshot (the JPEG in base64 and the result,
some tens of kB); per robot ``_RATE_WINDOW`` arrival times.  At most ``max_viewers`` viewers
(:meth:`LiveBoard.watch`); a viewer is told that something changed, never sent a queue: each
one sends the latest snapshot of each robot when its connection is ready for more, so a slow
viewer sees fewer frames and holds nothing.

Robot statistics (:meth:`LiveBoard.status`) come from the board (results per second over the
last few seconds, the last latency, when last seen) and from the Prometheus counters of
:class:`service.metrics.ServiceMetrics` (frames received, dropped, answered with an error),
read with one ``collect()`` of its registry.
"""

from __future__ import annotations

import base64
import json
import logging
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from client import wire
from service.core.frame import Frame
from service.core.overlay import depth_to_rgb, domain_kind, domain_label
from service.recent import CachedFrame, RecentFrames

__all__ = ["LiveBoard", "Snapshot", "TooManyViewers"]

log = logging.getLogger("service.live")

Source = bytes | Callable[[], Frame]  # wire bytes, or what builds the Frame of an upload

_RATE_WINDOW = 32  # arrival times kept per robot for its rate
_RATE_SPAN_S = 5.0  # the rate is over the arrivals of the last seconds
_IDLE_INTERVAL_S = 1.0  # a robot is rendered at most this often while nobody watches
_STATUS_CACHE_S = 0.5
_JPEG_QUALITY = 80
_FORGET_S = 300.0  # a robot silent this long gives its place to a new one when the board is full
_MAX_HELD = 16  # frames held for an enrolment being named (hold)
_HELD_S = 600.0


class TooManyViewers(RuntimeError):
    """:meth:`LiveBoard.watch` past ``max_viewers``."""


@dataclass(frozen=True, eq=False)
class Snapshot:
    """One robot's latest rendered frame; ``message`` is the JSON text viewers are sent."""

    robot: str
    seq: int  # increases with every snapshot of the board
    frame_id: str
    message: str
    nbytes: int


@dataclass(frozen=True, eq=False)
class _Pending:
    source: Source
    result: bytes
    latency_ms: float | None
    published: float  # Unix time


@dataclass(eq=False)
class _Robot:
    name: str
    arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=_RATE_WINDOW))
    last_seen: float | None = None  # Unix time of the last result
    latency_ms: float | None = None
    results: int = 0
    pending: _Pending | None = None
    snapshot: Snapshot | None = None
    next_render: float = 0.0  # time.monotonic()


class LiveBoard:
    """The latest frame and result of each robot, and who watches them (module docstring).

    Parameters
    ----------
    max_robots : int
        Robots shown; results of further robots are counted in ``refused`` and dropped.
    fps : float
        Snapshots per second and robot at most, while a viewer watches.
    preview_px : int
        Longest side of the previews, pixels (frames are never enlarged).
    max_viewers : int
        Viewers at once (:meth:`watch`).
    metrics : service.metrics.ServiceMetrics, optional
        Its counters complete :meth:`status` (received, dropped, errors).
    """

    def __init__(
        self,
        *,
        max_robots: int = 32,
        fps: float = 10.0,
        preview_px: int = 480,
        max_viewers: int = 16,
        metrics: Any = None,
    ) -> None:
        if max_robots < 1 or fps <= 0 or preview_px < 16 or max_viewers < 1:
            raise ValueError(
                f"max_robots >= 1, fps > 0, preview_px >= 16 and max_viewers >= 1 expected, got "
                f"{max_robots}, {fps}, {preview_px}, {max_viewers}"
            )
        self.max_robots = max_robots
        self.interval_s = 1.0 / fps
        self.preview_px = preview_px
        self.max_viewers = max_viewers
        self.metrics = metrics
        self.refused = 0
        self.render_errors = 0
        self._cond = threading.Condition()
        self._robots: dict[str, _Robot] = {}
        self._listeners: dict[int, Callable[[], None]] = {}
        self._next_listener = 0
        self._seq = 0
        self._closed = False
        self._thread: threading.Thread | None = None
        self._status: tuple[float, list[dict[str, Any]]] | None = None
        self._held: OrderedDict[tuple[str, str], tuple[CachedFrame, float]] = OrderedDict()

    # -- the front ends' side ------------------------------------------------------------------

    def offer(self, robot: str, source: Source, result: bytes, *, latency_ms: float | None = None) -> None:
        """A result was published for ``robot``: keep it (and its frame) for rendering.

        ``latency_ms``: from the frame's arrival to its result's publication, when the front
        end knows it (else the result's ``total_ms`` is shown).  Never blocks on rendering.
        """
        now, wall = time.monotonic(), time.time()
        with self._cond:
            if self._closed:
                return
            slot = self._robots.get(robot)
            if slot is None:
                if len(self._robots) >= self.max_robots and not self._forget_one(wall):
                    self.refused += 1
                    return
                slot = self._robots[robot] = _Robot(robot)
            slot.arrivals.append(now)
            slot.last_seen = wall
            slot.results += 1
            if latency_ms is not None:
                slot.latency_ms = float(latency_ms)
            slot.pending = _Pending(source, result, latency_ms, wall)
            if self._thread is None:
                self._thread = threading.Thread(target=self._render_loop, name="live-render", daemon=True)
                self._thread.start()
            self._cond.notify_all()

    def _forget_one(self, wall: float) -> bool:
        """Drop the robot silent longest, if it has been for ``_FORGET_S``; under the lock."""
        oldest = min(self._robots.values(), key=lambda r: r.last_seen or 0.0)
        if wall - (oldest.last_seen or 0.0) < _FORGET_S:
            return False
        del self._robots[oldest.name]
        return True

    # -- the viewers' side ---------------------------------------------------------------------

    @contextmanager
    def watch(self, changed: Callable[[], None]) -> Iterator[None]:
        """Call ``changed()`` (from the renderer thread: keep it short) after every new snapshot,
        and when the board closes, while the ``with`` block runs; :class:`TooManyViewers` past
        ``max_viewers``."""
        with self._cond:
            if len(self._listeners) >= self.max_viewers:
                raise TooManyViewers(f"{self.max_viewers} viewers are watching already")
            key = self._next_listener
            self._next_listener += 1
            self._listeners[key] = changed
            for slot in self._robots.values():  # a new viewer gets every pending frame at once
                slot.next_render = 0.0
            self._cond.notify_all()
        try:
            yield
        finally:
            with self._cond:
                self._listeners.pop(key, None)

    @property
    def viewers(self) -> int:
        with self._cond:
            return len(self._listeners)

    @property
    def closed(self) -> bool:
        return self._closed

    def snapshots(self, after: Mapping[str, int] | None = None) -> list[Snapshot]:
        """The latest snapshot of every robot, or only those newer than ``after[robot]``."""
        after = after or {}
        with self._cond:
            shots = [r.snapshot for r in self._robots.values() if r.snapshot is not None]
        return [s for s in shots if s.seq > after.get(s.robot, -1)]

    def status(self) -> list[dict[str, Any]]:
        """Per robot: ``robot``, ``rate_hz``, ``latency_ms``, ``last_seen`` (Unix time or None),
        ``results``, ``received``, ``dropped``, ``errors``, ``frame_id`` (of the snapshot);
        sorted by robot.  Robots the metrics know but the board does not (every frame of theirs
        refused, say) are listed too.  Cached for half a second."""
        now = time.monotonic()
        with self._cond:
            cached = self._status
            if cached is not None and now - cached[0] < _STATUS_CACHE_S:
                return cached[1]
            rows: dict[str, dict[str, Any]] = {}
            for slot in self._robots.values():
                recent = [t for t in slot.arrivals if now - t <= _RATE_SPAN_S]
                rate = 0.0
                if len(recent) >= 2 and recent[-1] > recent[0]:
                    rate = (len(recent) - 1) / (recent[-1] - recent[0])
                rows[slot.name] = {
                    "robot": slot.name,
                    "rate_hz": round(rate, 2),
                    "latency_ms": None if slot.latency_ms is None else round(slot.latency_ms, 1),
                    "last_seen": slot.last_seen,
                    "results": slot.results,
                    "frame_id": None if slot.snapshot is None else slot.snapshot.frame_id,
                }
        for robot, counts in self._counts().items():
            row = rows.get(robot)
            if row is None:
                if len(rows) >= self.max_robots:
                    continue
                row = rows[robot] = {
                    "robot": robot,
                    "rate_hz": 0.0,
                    "latency_ms": None,
                    "last_seen": None,
                    "results": 0,
                    "frame_id": None,
                }
            row.update(counts)
        table = [{"received": 0, "dropped": 0, "errors": 0, **rows[name]} for name in sorted(rows)]
        with self._cond:
            self._status = (now, table)
        return table

    def _counts(self) -> dict[str, dict[str, int]]:
        """``{robot: {"received", "dropped", "errors"}}`` from the metrics' registry."""
        registry = getattr(self.metrics, "registry", None)
        if registry is None:
            return {}
        names = {
            "fcm_people_frames_received_total": "received",
            "fcm_people_frames_dropped_total": "dropped",
            "fcm_people_errors_total": "errors",
        }
        counts: dict[str, dict[str, int]] = {}
        for family in registry.collect():
            for sample in family.samples:
                key = names.get(sample.name)
                robot = sample.labels.get("robot", "")
                if key is None or not robot or robot.startswith("_"):  # _other, _invalid: no robot
                    continue
                row = counts.setdefault(robot, {})
                row[key] = row.get(key, 0) + int(sample.value)
        return counts

    def stats(self) -> dict[str, Any]:
        with self._cond:
            return {
                "robots": len(self._robots),
                "pending": sum(r.pending is not None for r in self._robots.values()),
                "bytes": sum(r.snapshot.nbytes for r in self._robots.values() if r.snapshot is not None),
                "viewers": len(self._listeners),
                "refused": self.refused,
                "render_errors": self.render_errors,
            }

    def hold(self, recent: RecentFrames, robot: str, frame_id: str) -> bool:
        """Keep ``robot``'s frame ``frame_id`` available for enrolment by reference while the
        operator names the person clicked in it; False when the frame is no longer kept.

        The first call takes the frame's entry from ``recent`` and holds it (at most
        ``_MAX_HELD`` frames, for ``_HELD_S`` seconds); every call puts the entry back into
        ``recent`` as its newest, so an enrolment sent right after finds it however many frames
        the robot sent meanwhile.
        """
        key, now = (robot, frame_id), time.monotonic()
        with self._cond:
            for old in [k for k, (_, t) in self._held.items() if now - t > _HELD_S]:
                del self._held[old]
            held = self._held.get(key)
        entry = held[0] if held is not None else recent.get(robot, frame_id)
        if entry is None:
            return False
        with self._cond:
            self._held[key] = (entry, now if held is None else held[1])
            self._held.move_to_end(key)
            while len(self._held) > _MAX_HELD:
                self._held.popitem(last=False)
        recent.put(entry)
        return True

    def close(self, timeout: float = 5.0) -> None:
        """Stop the renderer, forget every robot and tell the viewers; idempotent."""
        with self._cond:
            self._closed = True
            thread, self._thread = self._thread, None
            listeners = list(self._listeners.values())
            self._cond.notify_all()
        if thread is not None:
            thread.join(timeout)
        with self._cond:
            self._robots.clear()
            self._held.clear()
        for changed in listeners:
            changed()

    # -- the renderer --------------------------------------------------------------------------

    def _due(self, now: float) -> tuple[_Robot | None, float | None]:
        """The robot to render now, else how long to wait (None: until something arrives)."""
        wait: float | None = None
        for slot in self._robots.values():
            if slot.pending is None:
                continue
            if slot.next_render <= now:
                return slot, None
            left = slot.next_render - now
            wait = left if wait is None else min(wait, left)
        return None, wait

    def _render_loop(self) -> None:
        while True:
            with self._cond:
                while True:
                    if self._closed:
                        return
                    slot, wait = self._due(time.monotonic())
                    if slot is not None:
                        break
                    self._cond.wait(wait)
                pending, slot.pending = slot.pending, None
                watched = bool(self._listeners)
                slot.next_render = time.monotonic() + (self.interval_s if watched else _IDLE_INTERVAL_S)
                self._seq += 1
                seq = self._seq
            assert pending is not None
            try:
                snapshot = self._render(slot.name, seq, pending)
            except Exception:
                log.warning("live view: could not render a frame of %s", slot.name, exc_info=True)
                with self._cond:
                    self.render_errors += 1
                continue
            with self._cond:
                if self._closed:
                    return
                slot.snapshot = snapshot
                listeners = list(self._listeners.values())
            for changed in listeners:
                try:
                    changed()
                except Exception:  # a viewer's loop that has gone away
                    log.debug("live view: a viewer's callback failed", exc_info=True)

    def _render(self, robot: str, seq: int, pending: _Pending) -> Snapshot:
        if isinstance(pending.source, bytes | bytearray | memoryview):
            data = bytes(pending.source)
            frame = wire.decode_frame(data, max_bytes=len(data), max_pixels=1 << 31)
            depth, colour = frame.depth, frame.color
        else:
            built = pending.source()
            depth, colour = built.depth, built.color
        jpeg, (width, height) = self._preview(colour if colour is not None else depth_to_rgb(depth))
        result = json.loads(pending.result)
        domains = result.get("domains", [])
        for domain in domains:
            domain["kind"] = domain_kind(domain["is_human"], domain.get("is_target"))
            domain["label"] = domain_label(
                domain["id"],
                domain["human"],
                domain.get("target_name"),
                domain.get("target"),
                domain.get("is_target"),
            )
        latency = pending.latency_ms
        if latency is None:
            timings = result.get("timings", {})
            latency = timings.get("total_ms")
        rows, cols = depth.shape[:2]
        message = {
            "type": "frame",
            "robot": robot,
            "seq": seq,
            "frame_id": result.get("frame_id", ""),
            "width": int(cols),
            "height": int(rows),
            "has_colour": colour is not None,
            "preview": {"width": width, "height": height},
            "image": "data:image/jpeg;base64," + base64.b64encode(jpeg).decode("ascii"),
            "published": pending.published,
            "latency_ms": None if latency is None else round(float(latency), 1),
            "floor": result.get("floor"),
            "timings": result.get("timings", {}),
            "domains": domains,
        }
        text = json.dumps(message, separators=(",", ":"), allow_nan=False)
        return Snapshot(robot, seq, str(message["frame_id"]), text, len(text))

    def _preview(self, rgb: np.ndarray) -> tuple[bytes, tuple[int, int]]:
        rows, cols = rgb.shape[:2]
        scale = min(1.0, self.preview_px / max(rows, cols))
        if scale < 1.0:
            size = (max(1, round(cols * scale)), max(1, round(rows * scale)))
            rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        ok, encoded = cv2.imencode(
            ".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY]
        )
        if not ok:
            raise RuntimeError("OpenCV could not encode the preview JPEG")
        return bytes(encoded.tobytes()), (int(rgb.shape[1]), int(rgb.shape[0]))
