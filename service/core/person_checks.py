"""Physical checks of a person candidate, after the size gate (the default pipeline).

The paper's gate (§2.1) keeps every domain of a person's size; on real frames most of those are
clutter.  Four checks a person passes whatever their pose, each measured on the real depth
frames of ``../shared/data`` (every gated domain of the labelled set, 60 people among 620 domains;
``docs/quality.md`` has the tables and the command):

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
- **Not too deep** (``check_depth_ratio``): a person's body is less than half as deep, along
  the horizontal viewing direction, as it is tall; a chair seen from its side, a table top or a
  shelf is about as deep as it is tall.  A domain the view cuts at the bottom is taller than
  what is seen, so it gets a looser limit.  Measured on the labelled frames (the 53 people the
  other checks keep): whole people at most 0.40, people cut at the bottom at most 0.51; the
  false humans it removes 0.49-0.99 (whole) and 0.77-1.07 (cut).

A domain failing a check is set aside like one the size gate drops; the reason is kept
(``Segmentation.set_aside``) for the evaluation's stage attribution.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1: the size gate these checks follow (the checks
       are this project's, see ``docs/pipeline.md``).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from . import _person
from .backproject import ray_factors
from .candidates import head_rule_args
from .config import DetectorConfig
from .frame import FloorPlane, Intrinsics
from .heads import across_axis
from .labelling import Labelling, in_dtype

__all__ = ["depth_ratio", "person_checks", "solidity"]

# The reasons of the kernel's codes (``_person.check_domains``: 0 passes).
_REASONS = {1: "not solid", 2: "floating", 3: "no head"}
_TOO_DEEP = "too deep"
# The depth ratio is measured on every ``_RATIO_STEP``-th row and column of a domain (its
# percentiles move by < 0.01 on the labelled frames; a quarter of the cost).
_RATIO_STEP = 2


def solidity(mask: np.ndarray, closing_px: int) -> float:
    """Pixels of ``mask`` over pixels of its closing by a ``closing_px`` square (1 = no hole).

    The closing is OpenCV's (``morphologyEx(MORPH_CLOSE)`` of the mask framed by
    ``closing_px`` zero pixels, the square anchored at its centre), computed by the bit-packed
    kernel of ``_person.pyx`` (the OpenCV computation it replaced, ~65 us per gated domain,
    is its reference in ``tests/person_reference.py``).
    """
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {mask.shape}")
    if closing_px < 1:
        raise ValueError(f"closing_px must be >= 1, got {closing_px}")
    pixels, closed = _person.mask_closing(np.asarray(mask).astype(np.uint8, copy=False), int(closing_px))
    return float(pixels) / max(closed, 1)


def person_checks(
    labelling: Labelling,
    candidates: np.ndarray,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: FloorPlane | None,
    config: DetectorConfig,
) -> dict[int, str]:
    """The candidates (indices into ``labelling.stats``) that fail a check, with the reason:
    ``"not solid"``, ``"floating"``, ``"no head"`` or ``"too deep"``; the others pass.

    The checks run in that order, each only on the domains that passed the ones before, all
    in one call of the compiled ``_person.check_domains`` (one pass over each domain's box for
    the mask and its closing, one down its columns for the top profile, the head rule on the
    profile).  The floating check's conditions on the domain's statistics (lowest point above
    ``check_support_m``, not cut by the view at the bottom) are evaluated here, at once for
    every candidate.  Before the kernel, the checks cost 0.5-1.8 ms a frame on the bench frames
    (OpenCV's closing ~65 us and the numpy head rule ~0.3 ms per domain).
    """
    failed: dict[int, str] = {}
    if not (
        config.check_solidity is not None
        or config.check_head
        or config.check_support_m is not None
        or config.check_depth_ratio is not None
    ):
        return failed
    if len(candidates) == 0:
        return failed
    stats = labelling.stats
    floating = config.check_support_m is not None and floor is not None
    ku, kv = ray_factors(depth.shape, intrinsics)
    reasons = _person.check_domains(
        labelling.labels,
        labelling.height,
        np.ascontiguousarray(depth),
        ku.reshape(-1),
        kv.reshape(-1),
        across_axis(floor),
        np.ascontiguousarray(candidates, dtype=np.int64),
        in_dtype(stats.domain, np.int64),
        in_dtype(stats.box, np.int64),
        in_dtype(stats.height_min, np.float64),
        1000.0 * config.check_support_m if floating else math.nan,  # type: ignore[operator]
        labelling.reading_box[3] - config.border_px,
        -1.0 if config.check_solidity is None else float(config.check_solidity),
        config.check_closing_px,
        config.check_head,
        head_rule_args(config),
        config.check_hidden_px,
        float(config.check_hidden_mm),
        float(config.check_hidden_share),
    )
    for index, reason in zip(candidates.tolist(), reasons.tolist(), strict=True):
        if reason:
            failed[index] = _REASONS[reason]
    if config.check_depth_ratio is not None:
        whole, cut = config.check_depth_ratio
        bottom = labelling.reading_box[3] - config.border_px
        for index in candidates.tolist():
            if index in failed:
                continue
            limit = cut if int(stats.box[index][3]) >= bottom else whole
            if depth_ratio(labelling, index, depth, ku, kv, floor) > limit:
                failed[index] = _TOO_DEEP
        failed = {index: failed[index] for index in candidates.tolist() if index in failed}  # in order
    return failed


def depth_ratio(
    labelling: Labelling,
    index: int,
    depth: np.ndarray,
    ku: np.ndarray,
    kv: np.ndarray,
    floor: FloorPlane | None,
) -> float:
    """Domain ``index``'s extent along the horizontal viewing direction (the floor normal
    crossed with the across axis; the camera's z without a floor), 5th to 95th percentile of its
    points (every ``_RATIO_STEP``-th row and column), over its height (along the floor normal,
    as the size gate measures it); nan for a domain without height.

    The positions and their percentiles come from the compiled ``_person.depth_spread`` (one
    pass over the box and one selection of the four ranks the percentiles read, 30-70 us for a
    person's domain; the numpy version it
    replaced, ~0.45 ms a frame, is its reference in ``tests/person_reference.py``).
    """
    stats = labelling.stats
    x0, y0, x1, y1 = stats.box[index].tolist()
    height = float(stats.height_m[index])
    along = _viewing_axis(floor)
    low, high, count = _person.depth_spread(
        labelling.labels,
        np.ascontiguousarray(depth),
        np.ascontiguousarray(ku, dtype=np.float32).reshape(-1),
        np.ascontiguousarray(kv, dtype=np.float32).reshape(-1),
        along[0],
        along[1],
        along[2],
        int(stats.domain[index]),
        x0,
        y0,
        x1,
        y1,
        _RATIO_STEP,
    )
    if count < 2 or not height > 0:
        return math.nan
    return float(high - low) / height


@lru_cache(maxsize=8)
def _viewing_axis(floor: FloorPlane | None) -> tuple[float, float, float]:
    """The horizontal viewing direction: the floor's unit normal crossed with the across axis,
    normalised (float64); the camera's z without a floor.  Cached like ``heads.across_axis``
    (numpy's cross product of two 3-vectors costs ~80 us)."""
    if floor is None:
        return (0.0, 0.0, 1.0)
    up = np.array([floor.a, floor.b, floor.c], dtype=np.float64)
    along = np.cross(up / np.linalg.norm(up), np.asarray(across_axis(floor), dtype=np.float64))
    along /= np.linalg.norm(along)
    return (float(along[0]), float(along[1]), float(along[2]))
