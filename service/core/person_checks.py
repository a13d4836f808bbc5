"""Physical checks of a person candidate, after the size gate (the default pipeline).

The paper's gate (§2.1) keeps every domain of a person's size; on real frames most of those are
clutter.  Three checks a person passes whatever their pose, each measured on the real depth
frames of ``../shared/data`` (every gated domain of the labelled set, 60 people among 620 domains;
``docs/detection.md`` has the tables and the command):

- **A solid surface** (``check_solidity``): a person is one continuous surface, so their
  domain fills its own morphological closing (``check_closing_px`` square); sensor noise,
  curtains, plants and the ragged edges of walls are riddled with holes.  Measured: every
  person domain has solidity >= 0.97 (5th percentile 0.98); half the other domains < 0.82.
- **Standing on something** (``check_support_m``, only with a floor): a whole person reaches
  down to the floor, or to a seat; a domain whose lowest point is more than that above the floor
  floats (pictures, monitors, shelves, lamps), unless the view cuts it at the bottom or a
  nearer surface hides its lower part (someone behind a desk).
- **A head** (``check_head``): a peak of the top profile that is head-wide below its top and
  shoulder-wide lower down (``heads.py``), which front, back and side views, crouching and
  raised arms all show; chairs, cupboards and boxes are flat or wide on top.

A domain failing a check is set aside like one the size gate drops; the reason is kept
(``Segmentation.set_aside``) for the evaluation's stage attribution.
"""

from __future__ import annotations

import cv2
import numpy as np

from .backproject import ray_factors
from .config import DetectorConfig
from .frame import FloorPlane, Intrinsics
from .heads import across_axis, head_columns, top_profile
from .labelling import Labelling

__all__ = ["person_checks", "solidity"]


def solidity(mask: np.ndarray, closing_px: int) -> float:
    """Pixels of ``mask`` over pixels of its closing by a ``closing_px`` square (1 = no hole)."""
    pad = closing_px
    padded = cv2.copyMakeBorder(np.ascontiguousarray(mask).view(np.uint8), pad, pad, pad, pad,
                                cv2.BORDER_CONSTANT, value=0)  # fmt: skip
    closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, np.ones((closing_px, closing_px), np.uint8))
    return float(np.count_nonzero(mask)) / max(int(np.count_nonzero(closed)), 1)


def person_checks(
    labelling: Labelling,
    candidates: np.ndarray,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: FloorPlane | None,
    config: DetectorConfig,
) -> dict[int, str]:
    """The candidates (indices into ``labelling.stats``) that fail a check, with the reason:
    ``"not solid"``, ``"floating"`` or ``"no head"``; the others pass."""
    from .candidates import head_rule

    failed: dict[int, str] = {}
    if not (config.check_solidity is not None or config.check_head or config.check_support_m is not None):
        return failed
    stats, labels = labelling.stats, labelling.labels
    ku, kv = ray_factors(depth.shape, intrinsics)
    axis = across_axis(floor)
    rule = head_rule(config)
    _, _, _, view_bottom = labelling.reading_box
    for index in candidates.tolist():
        x0, y0, x1, y1 = (int(v) for v in stats.box[index])
        inside = labels[y0 : y1 + 1, x0 : x1 + 1] == int(stats.domain[index])
        if (
            config.check_solidity is not None
            and solidity(inside, config.check_closing_px) < config.check_solidity
        ):
            failed[index] = "not solid"
            continue
        if (
            config.check_support_m is not None
            and floor is not None
            and stats.height_min[index] > 1000.0 * config.check_support_m
            and y1 < view_bottom - config.border_px
            and not _hidden_below(inside, depth, x0, y0, config)
        ):
            failed[index] = "floating"
            continue
        if config.check_head:
            profile = top_profile(inside, labelling.height, depth, x0, y0, ku, kv, axis)
            if not head_columns(profile, rule, max_heads=1):
                failed[index] = "no head"
    return failed


def _hidden_below(inside: np.ndarray, depth: np.ndarray, x0: int, y0: int, config: DetectorConfig) -> bool:
    """Whether a nearer surface hides the domain's lower edge: below at least
    ``check_hidden_share`` of its lowest pixels, within ``check_hidden_px`` rows, a pixel reads
    ``check_hidden_mm`` nearer."""
    rows = depth.shape[0]
    columns = np.flatnonzero(inside.any(axis=0))
    lowest = y0 + inside.shape[0] - 1 - np.argmax(inside[::-1, columns], axis=0)
    image_columns = x0 + columns
    own = depth[lowest, image_columns].astype(np.int32)
    hidden = np.zeros(len(columns), dtype=bool)
    for step in range(1, config.check_hidden_px + 1):
        below = np.minimum(lowest + step, rows - 1)
        other = depth[below, image_columns].astype(np.int32)
        hidden |= (other > 0) & (other < own - config.check_hidden_mm)
    return bool(hidden.mean() >= config.check_hidden_share)
