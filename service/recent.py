"""The recently detected frames, kept so that a target can be enrolled *by reference*.

An operator sees a robot's result, points at a person (``robot``, ``frame_id``, ``domain_id``)
and the service learns that person's clothes from what it kept of the frame, without the
frame being sent again or detected again (:meth:`service.targets.TargetRegistry.enrol_references`).

What is kept of a frame (:class:`CachedFrame`)
---------------------------------------------
Every gated domain's id, human membership, decision and pixel count (so that a reference to a
non-human or a missing domain gets a precise error) and, for each *human* domain of a frame
with colour, what its fuzzy colour histogram needs:

- the histogram itself, when detection computed it anyway (targets are loaded and the frame has
  colour): 13 floats, no extra work;
- otherwise a copy of the colour image inside the domain's box and the domain's mask there
  (the mask is already computed by detection); the histogram is computed at enrolment, the
  same way detection computes it (:meth:`service.core.detector.Detector.colour_histogram`);
- for the ``parts`` target method (``DetectorConfig.target_method``, what enrolment learns),
  the same with the body-part features when detection computed them, else the body-part
  labels (uint8, one byte a pixel of the box) beside the copy, from which enrolment computes
  them (:meth:`~service.core.detector.Detector.domain_part_features`).
  Entries are never changed once cached.

Computing every human histogram eagerly would cost about 1.9 ms per 47k-pixel person per frame
when no target is loaded (a 9 ms detection); copying the box costs a few hundredths of a ms and
about 0.3 MB per person (``python bench/bench_targets.py`` prints both).  Frames without colour
are kept as "no colour" (a few hundred bytes) so that enrolment can say so; frames with an
empty frame id are not kept (nothing could refer to them).

Bounds
------
At most ``max_frames`` frames per robot (HTTP detections are robot ``"http"``) and at most
``max_bytes`` in all; past either, the oldest frames go first (of that robot, or of any robot).
Each frame counts its arrays' bytes plus :data:`ENTRY_OVERHEAD`, so the number of frames (and of
robots) is bounded by ``max_bytes / ENTRY_OVERHEAD`` too.  A frame detected again under the same
robot and frame id replaces the earlier one.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from service.core.detector import Analysis
from service.core.frame import Frame

__all__ = ["ENTRY_OVERHEAD", "CachedDomain", "CachedFrame", "RecentFrames"]

ENTRY_OVERHEAD = 1024  # bytes counted per frame besides its arrays (objects, keys, metadata)
_DOMAIN_OVERHEAD = 128


@dataclass(frozen=True, eq=False)
class CachedDomain:
    """One gated domain of a cached frame; ``histogram`` or ``crop`` + ``mask`` for human ones."""

    human: float
    is_human: bool
    pixel_count: int
    histogram: np.ndarray | None = None
    crop: np.ndarray | None = None  # (h, w, 3) uint8 colour of the domain's box, a copy
    mask: np.ndarray | None = None  # (h, w) bool, the domain inside its box
    part_features: np.ndarray | None = None  # the body-part features, when detection computed them
    part_labels: np.ndarray | None = None  # (h, w) uint8 body parts (with ``crop``) otherwise

    @property
    def nbytes(self) -> int:
        arrays = (self.histogram, self.crop, self.mask, self.part_features, self.part_labels)
        return _DOMAIN_OVERHEAD + sum(a.nbytes for a in arrays if a is not None)


@dataclass(frozen=True, eq=False)
class CachedFrame:
    """What is kept of one detected frame."""

    robot: str
    frame_id: str
    has_colour: bool
    domains: tuple[CachedDomain, ...]
    detected_at: float = field(default_factory=time.time)  # Unix time

    @property
    def nbytes(self) -> int:
        return ENTRY_OVERHEAD + sum(d.nbytes for d in self.domains)


def cached_frame(robot: str, frame: Frame, analysis: Analysis) -> CachedFrame:
    """The entry for ``frame`` from :meth:`~service.core.detector.Detector.detect_kept`'s output."""
    colour = frame.color
    domains: list[CachedDomain] = []
    for i, domain in enumerate(analysis.detection.domains):
        histogram = crop = mask = parts = labels = None
        if domain.is_human and colour is not None:
            histogram = analysis.histograms[i] if analysis.histograms else None
            parts = analysis.part_features[i] if analysis.part_features else None
            needed = parts if analysis.target_method == "parts" else histogram
            if needed is None:  # what enrolment of the detector's method needs, from the box
                x0, y0, x1, y1 = domain.box
                crop = np.array(colour[y0 : y1 + 1, x0 : x1 + 1], dtype=np.uint8, copy=True)
                mask = analysis.masks[i]
                labels = None if parts is not None or not analysis.part_labels else analysis.part_labels[i]
        domains.append(
            CachedDomain(
                domain.human, domain.is_human, domain.pixel_count, histogram, crop, mask, parts, labels
            )
        )
    return CachedFrame(robot, frame.frame_id, colour is not None, tuple(domains))


class RecentFrames:
    """A bounded, thread-safe cache of :class:`CachedFrame` by ``(robot, frame_id)``."""

    def __init__(self, max_frames: int = 32, max_bytes: int = 64 * 1024 * 1024) -> None:
        if max_frames < 1 or max_bytes < ENTRY_OVERHEAD:
            raise ValueError(f"max_frames must be >= 1 and max_bytes >= {ENTRY_OVERHEAD}")
        self.max_frames = max_frames
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._entries: OrderedDict[tuple[str, str], tuple[CachedFrame, int]] = OrderedDict()  # oldest first
        self._per_robot: dict[str, deque[str]] = {}
        self._bytes = 0
        self.evicted = 0
        self.refused = 0  # frames larger than max_bytes on their own

    def keep(self, robot: str, frame: Frame, analysis: Analysis) -> CachedFrame | None:
        """Cache ``frame``'s entry (unless its frame id is empty); returns it."""
        if not frame.frame_id:
            return None
        entry = cached_frame(robot, frame, analysis)
        self.put(entry)
        return entry

    def put(self, entry: CachedFrame) -> None:
        size = entry.nbytes
        with self._lock:
            key = (entry.robot, entry.frame_id)
            if key in self._entries:
                self._remove(key)
            if size > self.max_bytes:
                self.refused += 1
                return
            self._entries[key] = (entry, size)
            self._bytes += size
            ids = self._per_robot.setdefault(entry.robot, deque())
            ids.append(entry.frame_id)
            while len(ids) > self.max_frames:
                self._remove((entry.robot, ids[0]))
                self.evicted += 1
            while self._bytes > self.max_bytes:
                self._remove(next(iter(self._entries)))
                self.evicted += 1

    def _remove(self, key: tuple[str, str]) -> None:
        _, size = self._entries.pop(key)
        self._bytes -= size
        ids = self._per_robot[key[0]]
        ids.remove(key[1])
        if not ids:
            del self._per_robot[key[0]]

    def get(self, robot: str, frame_id: str) -> CachedFrame | None:
        with self._lock:
            found = self._entries.get((robot, frame_id))
        return None if found is None else found[0]

    def describe(self) -> str:
        """The bounds, for error messages."""
        return (
            f"the service keeps the last {self.max_frames} detected frames with a frame id of each robot, "
            f"{self.max_bytes / (1024 * 1024):.0f} MiB in all, oldest evicted first"
        )

    def stats(self) -> dict[str, Any]:
        with self._lock:
            return {
                "frames": len(self._entries),
                "robots": len(self._per_robot),
                "bytes": self._bytes,
                "evicted": self.evicted,
                "refused": self.refused,
                "max_frames": self.max_frames,
                "max_bytes": self.max_bytes,
            }

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)
