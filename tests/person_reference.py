"""The person candidates, the size gate and the person checks in numpy and OpenCV as they
were before their loops were compiled (``service/core/candidates.py``, ``person_checks.py``
and ``gating.py`` at f41acd0, with the numpy top profile and head rule that ``heads.py``
keeps): the reference that ``tests/test_person_kernel.py`` holds the compiled stages to on
every real frame and on synthetic scenes.

Do not change it: it is what "the same answers" means.
"""

# ruff: noqa
# mypy: ignore-errors

from __future__ import annotations

import dataclasses
import itertools
import math

import cv2
import numpy as np

from service.core.backproject import ray_factors

# the head rule's arguments and the relabelling of cut domains were not compiled: the service's own
from service.core.candidates import _relabel_parts, head_rule
from service.core.config import DetectorConfig
from service.core.frame import FloorPlane, Intrinsics
from service.core.heads import TopProfile, across_axis, head_columns, top_profile
from service.core.labelling import DomainStats, Labelling


def person_candidates(
    labelling: Labelling,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: FloorPlane | None,
    config: DetectorConfig,
) -> Labelling:
    """Rejoin detached heads, then split domains that hold several people (as configured)."""
    if config.rejoin_heads:
        labelling = rejoin_heads(labelling, depth, config)
    if config.split_people:
        labelling = split_people(labelling, depth, intrinsics, floor, config)
    return labelling


# --------------------------------------------------------------------------------------------
# heads
# --------------------------------------------------------------------------------------------


def rejoin_heads(labelling: Labelling, depth: np.ndarray, config: DetectorConfig) -> Labelling:
    """Merge every head-sized domain into the larger domain its lower edge rests on.

    A head is a domain of at least ``rejoin_min_pixels`` pixels, ``rejoin_head_height_m`` tall
    and ``rejoin_head_width_m`` wide (ranges, metres), filling at least half of its pixel box.
    Below each of its columns' lowest pixels, the first pixel within ``rejoin_gap_px`` rows
    whose depth differs by less than ``rejoin_step_mm`` is a contact; the domain with
    most contacts is the torso when it holds at least ``rejoin_min_contact`` of the head's
    columns, has more pixels than the head and reaches no higher (its top is not above the
    head's top).
    """
    stats = labelling.stats
    heads = _head_sized(stats, config)
    if len(heads) == 0:
        return labelling
    labels = labelling.labels
    rows = labels.shape[0]
    merged_into: dict[int, int] = {}
    for head in heads.tolist():
        x0, y0, x1, y1 = (int(v) for v in stats.box[head])
        if y1 + 1 >= rows:
            continue
        inside = labels[y0 : y1 + 1, x0 : x1 + 1] == head
        columns = np.flatnonzero(inside.any(axis=0))
        lowest = y0 + (inside.shape[0] - 1 - np.argmax(inside[::-1, columns], axis=0))
        below = lowest[None, :] + np.arange(1, config.rejoin_gap_px + 1)[:, None]
        in_image = below < rows
        below = np.minimum(below, rows - 1)
        cols = (x0 + columns)[None, :].repeat(len(below), axis=0)
        found = np.where(in_image, labels[below, cols], -1)
        # the first pixel below each column, within rejoin_gap_px rows, of another domain at
        # about the head's depth (background seen between chin and chest is skipped)
        step = np.abs(
            depth[below, cols].astype(np.int32) - depth[lowest, x0 + columns].astype(np.int32)[None, :]
        )
        hit = (found >= 0) & (found != head) & (step < config.rejoin_step_mm)
        first = np.argmax(hit, axis=0)
        has = hit[first, np.arange(len(columns))]
        if not has.any():
            continue
        contact = found[first, np.arange(len(columns))][has]
        values, counts = np.unique(contact, return_counts=True)
        torso = int(values[np.argmax(counts)])
        torso = merged_into.get(torso, torso)
        if (
            counts.max() >= config.rejoin_min_contact * len(columns)
            and stats.pixel_count[torso] > stats.pixel_count[head]
            and stats.height_max[torso] <= stats.height_max[head]
        ):
            labels[y0 : y1 + 1, x0 : x1 + 1][inside] = torso
            stats = _merge_stats(stats, head, torso)
            merged_into[head] = torso
    if not merged_into:
        return labelling
    return dataclasses.replace(labelling, labels=labels, stats=stats)


def _head_sized(stats: DomainStats, config: DetectorConfig) -> np.ndarray:
    """Labels of the domains that could be a detached head (see :func:`rejoin_heads`)."""
    (h_low, h_high), (w_low, w_high) = config.rejoin_head_height_m, config.rejoin_head_width_m
    height, width = stats.height_m, stats.width_m
    box_area = (stats.box[:, 2] - stats.box[:, 0] + 1) * (stats.box[:, 3] - stats.box[:, 1] + 1)
    return np.flatnonzero(
        (stats.pixel_count >= config.rejoin_min_pixels)
        & (height >= h_low)
        & (height <= h_high)
        & (width >= w_low)
        & (width <= w_high)
        & (2 * stats.pixel_count >= box_area)
    )


def _merge_stats(stats: DomainStats, source: int, target: int) -> DomainStats:
    """``stats`` with domain ``source`` folded into ``target`` (``source`` left empty)."""
    count, box = stats.pixel_count.copy(), stats.box.copy()
    low_h, high_h = stats.height_min.copy(), stats.height_max.copy()
    low_w, high_w = stats.width_min.copy(), stats.width_max.copy()
    sums = stats.point_sum.copy()
    count[target] += count[source]
    box[target, :2] = np.minimum(box[target, :2], box[source, :2])
    box[target, 2:] = np.maximum(box[target, 2:], box[source, 2:])
    low_h[target] = min(low_h[target], low_h[source])
    high_h[target] = max(high_h[target], high_h[source])
    low_w[target] = min(low_w[target], low_w[source])
    high_w[target] = max(high_w[target], high_w[source])
    sums[target] += sums[source]
    count[source] = 0
    sums[source] = 0.0
    return DomainStats(
        domain=stats.domain,
        pixel_count=count,
        box=box,
        height_min=low_h,
        height_max=high_h,
        width_min=low_w,
        width_max=high_w,
        point_sum=sums,
    )


# --------------------------------------------------------------------------------------------
# several people in one domain
# --------------------------------------------------------------------------------------------


def split_people(
    labelling: Labelling,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: FloorPlane | None,
    config: DetectorConfig,
) -> Labelling:
    """Cut every domain that shows two or more heads into one domain per person.

    Candidates are the domains of at least ``min_pixels`` pixels covering at least twice
    ``split_min_person_area_m2`` (pixels times their footprint at the domain's mean depth),
    ``shoulder_drop_m`` to ``max_height_m`` tall and ``split_min_width_m`` (at least two
    shoulder widths) to ``split_max_width_m`` wide.  See the module docstring for the rule and
    :func:`service.core.heads.head_columns` for what counts as a head.
    """
    stats = labelling.stats
    width = stats.width_m
    height = stats.height_m
    # the area the domain covers, seen from the camera: pixels times the pixel's footprint at the
    # domain's mean depth (m^2); one person's head and shoulders cover at least ~0.25 m^2
    count = np.maximum(stats.pixel_count, 1)
    mean_z_m = stats.point_sum[:, 2] / count / 1000.0
    area_m2 = stats.pixel_count * (mean_z_m / intrinsics.fx) * (mean_z_m / intrinsics.fy)
    candidates = np.flatnonzero(
        (stats.pixel_count >= config.min_pixels)
        & (area_m2 >= 2 * config.split_min_person_area_m2)
        & (height >= config.shoulder_drop_m)
        & (height <= config.max_height_m)
        & (width >= max(config.split_min_width_m, 2 * config.shoulder_width_m))
        & (width <= config.split_max_width_m)
    )
    if len(candidates) == 0:
        return labelling
    labels = labelling.labels
    ku, kv = ray_factors(depth.shape, intrinsics)
    axis = across_axis(floor)
    parts: list[tuple[int, list[np.ndarray]]] = []
    for domain in candidates.tolist():
        x0, y0, x1, y1 = (int(v) for v in stats.box[domain])
        inside = labels[y0 : y1 + 1, x0 : x1 + 1] == domain
        cuts = _cut_columns(top_profile(inside, labelling.height, depth, x0, y0, ku, kv, axis), config)
        if cuts:
            edges = [0, *cuts, inside.shape[1]]
            masks = []
            for left, right in itertools.pairwise(edges):
                part = np.zeros_like(inside)
                part[:, left:right] = inside[:, left:right]
                masks.append(part)
            if all(np.count_nonzero(m) >= config.min_pixels for m in masks):
                parts.append((domain, masks))
    if not parts:
        return labelling
    return _relabel_parts(labelling, depth, intrinsics, floor, parts)


def _cut_columns(profile: TopProfile, config: DetectorConfig) -> list[int]:
    """Box columns at which to cut a domain with top profile ``profile`` into people: between
    two neighbouring heads whose profile dips ``split_valley_drop_m`` below the lower of them,
    the column halfway between the heads along the across axis (where two shoulders touch
    when the people are of a width; the lowest column is inside the shorter one's shoulder)."""
    heads = head_columns(profile, head_rule(config), max_heads=config.split_max_people)
    top, across = profile.top, profile.across
    cuts = []
    for left, right in itertools.pairwise(heads):
        if right - left < 2:
            continue
        between = np.arange(left + 1, right)
        if top[between].min() > min(top[left], top[right]) - 1000.0 * config.split_valley_drop_m:
            continue
        halfway = 0.5 * (across[left] + across[right])
        known = between[np.isfinite(across[between])]
        if len(known):
            cuts.append(int(known[np.argmin(np.abs(across[known] - halfway))]))
    return cuts


# ---- person_checks.py ----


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
    ``"not solid"``, ``"floating"``, ``"no head"`` or ``"too deep"``; the others pass."""
    failed: dict[int, str] = {}
    if not (
        config.check_solidity is not None
        or config.check_head
        or config.check_support_m is not None
        or config.check_depth_ratio is not None
    ):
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
                continue
        if config.check_depth_ratio is not None:
            whole, cut = config.check_depth_ratio
            limit = cut if y1 >= view_bottom - config.border_px else whole
            if depth_ratio(labelling, index, depth, ku, kv, floor) > limit:
                failed[index] = "too deep"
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


# ---- gating.py ----


def size_gate(stats: DomainStats, config: DetectorConfig, view_box: tuple[int, int, int, int]) -> np.ndarray:
    """Indices into ``stats`` of the domains whose size may be a person's (§2.1), largest first
    (ties in the order of ``stats``).

    Domains cut by the view get the relaxed minimum of ``config`` along the cut axis (see
    ``DetectorConfig.min_height_when_cut_m``); the maxima always hold.  The view is
    ``view_box`` ``(x0, y0, x1, y1)``, the box of the pixels with a reading
    (``Labelling.reading_box``): registered depth images have no reading along their borders
    (16 px and more on PCL's office1, 20-45 px on the uc3m frames), so a person leaving the view
    ends there, not at the image border.  Domains with fewer than ``config.min_pixels`` pixels
    never pass.
    """
    failures = _failures(stats, config, view_box)
    keep = ~np.logical_or.reduce(list(failures.values()))
    gated = np.flatnonzero(keep)
    return gated[np.argsort(-stats.pixel_count[gated], kind="stable")]


def _failures(
    stats: DomainStats, config: DetectorConfig, view_box: tuple[int, int, int, int]
) -> dict[str, np.ndarray]:
    """Each rule of the size gate and the domains (bool per domain) that fail it."""
    height, width = stats.height_m, stats.width_m
    view_x0, view_y0, view_x1, view_y1 = view_box
    x0, y0, x1, y1 = stats.box.T
    margin = config.border_px
    cut_vertically = (y0 <= view_y0 + margin) | (y1 >= view_y1 - margin)
    cut_sideways = (x0 <= view_x0 + margin) | (x1 >= view_x1 - margin)
    min_height = np.full(len(height), config.min_height_m)
    min_width = np.full(len(width), config.min_width_m)
    if config.min_height_when_cut_m is not None:
        min_height[cut_vertically] = min(config.min_height_when_cut_m, config.min_height_m)
    if config.min_width_when_cut_m is not None:
        min_width[cut_sideways] = min(config.min_width_when_cut_m, config.min_width_m)
    return {
        "too few pixels": stats.pixel_count < config.min_pixels,
        "too short": height < min_height,
        "too tall": height > config.max_height_m,
        "too narrow": width < min_width,
        "too wide": width > config.max_width_m,
    }


# ---- candidates.rejoin_heads, the contacts below a head ----


def head_contacts(
    labels: np.ndarray, depth: np.ndarray, head: int, box: tuple[int, int, int, int], config: DetectorConfig
) -> tuple[int, int, int]:
    """``_person.head_contacts`` in numpy (``candidates.rejoin_heads`` before the kernel):
    ``(columns, torso, contacts)``, the head's box columns, the domain below it met most often
    (the smallest label of equals, -1 when none) and how often."""
    x0, y0, x1, y1 = box
    rows = labels.shape[0]
    inside = labels[y0 : y1 + 1, x0 : x1 + 1] == head
    columns = np.flatnonzero(inside.any(axis=0))
    lowest = y0 + (inside.shape[0] - 1 - np.argmax(inside[::-1, columns], axis=0))
    below = lowest[None, :] + np.arange(1, config.rejoin_gap_px + 1)[:, None]
    in_image = below < rows
    below = np.minimum(below, rows - 1)
    cols = (x0 + columns)[None, :].repeat(len(below), axis=0)
    found = np.where(in_image, labels[below, cols], -1)
    # the first pixel below each column, within rejoin_gap_px rows, of another domain at
    # about the head's depth (background seen between chin and chest is skipped)
    step = np.abs(depth[below, cols].astype(np.int32) - depth[lowest, x0 + columns].astype(np.int32)[None, :])
    hit = (found >= 0) & (found != head) & (step < config.rejoin_step_mm)
    first = np.argmax(hit, axis=0)
    has = hit[first, np.arange(len(columns))]
    if not has.any():
        return len(columns), -1, 0
    contact = found[first, np.arange(len(columns))][has]
    values, counts = np.unique(contact, return_counts=True)
    return len(columns), int(values[np.argmax(counts)]), int(counts.max())


# ---- person_checks.depth_ratio, the "too deep" check ----


def depth_ratio(labelling, index, depth, ku, kv, floor):
    """``person_checks.depth_ratio`` in numpy (before ``_person.depth_spread``)."""
    stats = labelling.stats
    x0, y0, x1, y1 = (int(v) for v in stats.box[index])
    step = 2
    inside = labelling.labels[y0 : y1 + 1 : step, x0 : x1 + 1 : step] == int(stats.domain[index])
    rows, columns = np.nonzero(inside)
    rows *= step
    columns *= step
    z = depth[y0 + rows, x0 + columns].astype(np.float64)
    keep = z > 0
    rows, columns, z = rows[keep], columns[keep], z[keep]
    height = float(stats.height_m[index])
    if len(z) < 2 or not height > 0:
        return math.nan
    if floor is None:
        along = np.array([0.0, 0.0, 1.0])
    else:
        up = np.array([floor.a, floor.b, floor.c], dtype=np.float64)
        along = np.cross(up / np.linalg.norm(up), np.asarray(across_axis(floor), dtype=np.float64))
        along /= np.linalg.norm(along)
    k_u = np.asarray(ku, dtype=np.float64).reshape(-1)[x0 + columns]
    k_v = np.asarray(kv, dtype=np.float64).reshape(-1)[y0 + rows]
    position = (along[0] * k_u + along[1] * k_v + along[2]) * z / 1000.0
    low, high = np.percentile(position, [5.0, 95.0])
    return float(high - low) / height
