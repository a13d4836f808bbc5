"""Frames for the live view's tests: ``tests/fixtures/person.pcd``'s depth with a colour image
painted at run time (the person's pixels a noisy navy blue, the rest flat grey), so that the
person has clothes to enrol and nothing derived from a dataset is needed."""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from client import wire
from service.core.frame import Frame
from service.core.io import frame_from_pcd
from service.core.loading import load_detector

__all__ = ["NAVY", "human_contour", "painted", "painted_frame", "person_point"]

REPO = Path(__file__).resolve().parents[1]
NAVY = (30, 45, 120)


@lru_cache(maxsize=1)
def _person() -> tuple[Frame, np.ndarray, tuple[int, int, int, int], np.ndarray]:
    """person.pcd's frame, its person's mask, box and contour."""
    frame = frame_from_pcd(REPO / "tests" / "fixtures" / "person.pcd")
    analysis = load_detector(REPO / "models").analyse(frame)
    (human,) = [d for d in analysis.detection.domains if d.is_human]
    x0, y0, x1, y1 = human.box
    mask = np.zeros(frame.shape, bool)
    mask[y0 : y1 + 1, x0 : x1 + 1] = analysis.masks[human.id]
    return frame, mask, human.box, human.contour


def painted_frame(frame_id: str, seed: int = 0) -> Frame:
    """person.pcd with the person painted a noisy navy (seeded), the rest grey."""
    frame, mask, _, _ = _person()
    rng = np.random.default_rng(seed)
    colour = np.full((*frame.shape, 3), 60, np.uint8)
    noise = rng.integers(-12, 13, (int(mask.sum()), 3))
    colour[mask] = np.clip(np.array(NAVY) + noise, 0, 255).astype(np.uint8)
    return replace(frame, color=colour, frame_id=frame_id)


def painted(frame_id: str, seed: int = 0) -> bytes:
    """:func:`painted_frame` as wire bytes."""
    frame = painted_frame(frame_id, seed)
    return wire.encode_frame(
        frame.depth,
        intrinsics=frame.intrinsics,
        color=frame.color,
        floor_plane=frame.floor,
        frame_id=frame_id,
    )


def person_point() -> tuple[float, float]:
    """A pixel inside the person's upper body (frame coordinates): the mask pixel nearest the
    middle of the box's upper third."""
    _, mask, (x0, y0, x1, y1), _ = _person()
    ys, xs = np.nonzero(mask)
    cx, cy = (x0 + x1) / 2, y0 + (y1 - y0) / 3
    i = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))
    return float(xs[i]), float(ys[i])


def human_contour() -> np.ndarray:
    """The person's contour as detection returns it (int ``(K, 2)`` ``[x, y]``)."""
    return _person()[3].copy()
