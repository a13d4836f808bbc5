"""The real person of ``tests/fixtures/person.pcd`` as the client reads it, and its domain's mask:
the frames the client-side enrolment tests paint clothes on."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from client.capture import CapturedFrame, PcdSource

REPO = Path(__file__).resolve().parents[1]
PCD = REPO / "tests" / "fixtures" / "person.pcd"

__all__ = ["PCD", "person_frame", "person_mask"]


@lru_cache(maxsize=1)
def person_frame() -> CapturedFrame:
    """The depth frame of ``person.pcd`` through the client's ``PcdSource`` (no colour)."""
    with PcdSource(PCD) as source:
        (frame,) = list(source)
    return frame


def person_mask() -> np.ndarray:
    """The person domain's exact pixels (domain 0, the one human of the frame), a new array."""
    return _person_mask().copy()


@lru_cache(maxsize=1)
def _person_mask() -> np.ndarray:
    from service.core.io import frame_from_pcd
    from service.core.loading import load_detector

    frame = frame_from_pcd(PCD)
    analysis = load_detector(REPO / "models").analyse(frame)
    human = analysis.detection.domains[0]
    assert human.is_human and not analysis.detection.domains[1].is_human
    x0, y0, x1, y1 = human.box
    mask = np.zeros(frame.shape, bool)
    mask[y0 : y1 + 1, x0 : x1 + 1] = analysis.masks[0]
    return mask
