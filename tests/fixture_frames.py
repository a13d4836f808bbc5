"""The fixtures' real frames as the tests read them: office1 through the service's reader, and
the person of ``tests/fixtures/person.pcd`` as the client reads it, with its domain's mask (the
frames the client-side enrolment tests paint clothes on)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from client.capture import CapturedFrame, PcdSource
from service.core.frame import Frame, Intrinsics

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures"
PCD = FIXTURES / "person.pcd"
OFFICE_INTRINSICS = Intrinsics(525.0, 525.0, 320.0, 240.0)  # the Freiburg Kinect's

__all__ = ["OFFICE_INTRINSICS", "PCD", "office_frame", "person_frame", "person_mask"]


def office_frame(frame_id: str = "") -> Frame:
    """``tests/fixtures/office1``: 640x480 depth and registered colour, through the service's reader."""
    from service.core.io import frame_from_files

    return frame_from_files(
        FIXTURES / "office1_depth_mm.png",
        FIXTURES / "office1_rgb.png",
        intrinsics=OFFICE_INTRINSICS,
        frame_id=frame_id,
    )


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
    assert human.is_human and not any(d.is_human for d in analysis.detection.domains[1:])
    x0, y0, x1, y1 = human.box
    mask = np.zeros(frame.shape, bool)
    mask[y0 : y1 + 1, x0 : x1 + 1] = analysis.masks[0]
    return mask
