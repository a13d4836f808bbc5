"""Person candidates: the 50 mm domains edited where they are known to miscount people.

The paper's labelling (§2.1) gives one domain per connected surface.  Two of its known
failures are fixed here, between the labelling and the size gate (the paper's pipeline,
``DetectorConfig.paper()``, skips this stage):

- **A head cut from its torso** (:func:`rejoin_heads`).  Close to the camera the chin overhangs
  the neck, so the 50 mm rule separates the face from the chest (the paper's Fig. 9(a); UvA
  frame 00000).  A head-sized domain whose lower edge rests on a larger domain just below it,
  within ``rejoin_gap_px`` pixels and ``rejoin_step_mm`` in depth, is merged into it.
- **Several people in one domain** (:func:`split_people`).  People standing shoulder to
  shoulder, or touching, form one domain too wide for one person.  The domain's *top profile*
  (``heads.py``) shows each person's head as a peak; a peak counts as a head when it is
  head-wide near its top and shoulder-wide ``shoulder_drop_m`` below it (a raised arm is
  narrow at both).  A domain with two or more heads, ``head_min_gap_m`` apart with a valley
  of ``split_valley_drop_m`` between them, is cut halfway between each two heads.

Both edit the labelling in place (the label image) and return new statistics: a rejoined
head's label keeps no pixel (its count is 0, so it never passes the gate); the parts of a
split domain after the first take new labels ``n_domains, n_domains + 1, ...``.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1: the domains these candidates are made from (the
       splitting and joining are this project's, see ``docs/pipeline.md``).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from . import _person
from .backproject import ray_factors
from .config import DetectorConfig
from .floor import floor_axes
from .frame import FloorPlane, Intrinsics
from .heads import HeadRule, across_axis
from .labelling import DomainStats, Labelling, in_dtype

__all__ = ["head_rule", "head_rule_args", "person_candidates", "rejoin_heads", "split_people"]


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
    head's top).  The contacts of each head are found by the compiled
    ``_person.head_contacts`` (the numpy version it replaced, ~0.15 ms per head in 25 numpy
    calls, is its reference in ``tests/person_reference.py``).
    """
    stats = labelling.stats
    heads = _head_sized(stats, config)
    if len(heads) == 0:
        return labelling
    labels = labelling.labels
    rows = labels.shape[0]
    depth = np.ascontiguousarray(depth)
    merged_into: dict[int, int] = {}
    owned = False  # whether stats holds this function's copies (merged in place)
    for head in heads.tolist():
        x0, y0, x1, y1 = stats.box[head].tolist()
        if y1 + 1 >= rows:
            continue
        columns, torso, contacts = _person.head_contacts(
            labels, depth, head, x0, y0, x1, y1, config.rejoin_gap_px, float(config.rejoin_step_mm)
        )
        if torso < 0:
            continue
        torso = merged_into.get(torso, torso)
        if (
            contacts >= config.rejoin_min_contact * columns
            and stats.pixel_count[torso] > stats.pixel_count[head]
            and stats.height_max[torso] <= stats.height_max[head]
        ):
            _person.relabel(labels, head, torso, x0, y0, x1, y1)
            stats = _merge_stats(stats, head, torso, in_place=owned)
            owned = True
            merged_into[head] = torso
    if not merged_into:
        return labelling
    # (dataclasses.replace costs ~10 us in the pipeline; the same object)
    return Labelling(labelling.labels, labelling.height, labelling.n_readings, labelling.reading_box, stats)


def _head_sized(stats: DomainStats, config: DetectorConfig) -> np.ndarray:
    """Labels of the domains that could be a detached head (see :func:`rejoin_heads`): at
    least ``rejoin_min_pixels`` pixels, height and width (``(max - min) / 1000.0``) in the
    ranges, ``2 * pixels >= box area``.  One compiled pass over the statistics
    (``_person.head_sized``): the numpy expressions took ~15 us on office1's 4028 domains, ~3
    times that in the pipeline, where the labelling has just evicted the interpreter's caches."""
    (h_low, h_high), (w_low, w_high) = config.rejoin_head_height_m, config.rejoin_head_width_m
    return _person.head_sized(
        *stats.kernel_arrays(),
        int(config.rejoin_min_pixels),
        float(h_low),
        float(h_high),
        float(w_low),
        float(w_high),
    )


def _merge_stats(stats: DomainStats, source: int, target: int, *, in_place: bool = False) -> DomainStats:
    """``stats`` with domain ``source`` folded into ``target`` (``source`` left empty): new
    arrays, or ``stats``' own changed when ``in_place`` (for the second and later merges of
    one call, whose arrays the first merge copied).  The fold is the compiled
    ``_person.merge_into`` (counts and sums added; box and extents the smaller minimum and the
    larger maximum, as ``min``/``max`` of the two): ~25 us of numpy scalar operations per merge
    in the pipeline before."""
    if not in_place:
        stats = DomainStats(
            domain=stats.domain,
            pixel_count=np.array(stats.pixel_count, dtype=np.int64),
            box=np.array(stats.box, dtype=np.int64),
            height_min=np.array(stats.height_min, dtype=np.float64),
            height_max=np.array(stats.height_max, dtype=np.float64),
            width_min=np.array(stats.width_min, dtype=np.float64),
            width_max=np.array(stats.width_max, dtype=np.float64),
            point_sum=np.array(stats.point_sum, dtype=np.float64),
        )
    _person.merge_into(
        stats.pixel_count,
        stats.box,
        stats.height_min,
        stats.height_max,
        stats.width_min,
        stats.width_max,
        stats.point_sum,
        source,
        target,
    )
    return stats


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
    :func:`service.core.heads.head_columns` for what counts as a head.  The top profiles, the
    heads and the cuts of all candidates come from one call of the compiled
    ``_person.split_cuts`` (the numpy version, ~0.4 ms per candidate, mostly call overhead, is
    its reference in ``tests/person_reference.py``).
    """
    stats = labelling.stats
    # area: pixels times the pixel's footprint at the domain's mean depth (m^2); one person's
    # head and shoulders cover at least ~0.25 m^2.  One compiled pass over the statistics.
    candidates = _person.split_candidates(
        *stats.kernel_arrays(),
        in_dtype(stats.point_sum, np.float64),
        float(intrinsics.fx),
        float(intrinsics.fy),
        int(config.min_pixels),
        2 * config.split_min_person_area_m2,
        float(config.shoulder_drop_m),
        float(config.max_height_m),
        max(config.split_min_width_m, 2 * config.shoulder_width_m),
        float(config.split_max_width_m),
    )
    if len(candidates) == 0:
        return labelling
    labels = labelling.labels
    ku, kv = ray_factors(depth.shape, intrinsics)
    all_cuts = _person.split_cuts(
        labels,
        labelling.height,
        np.ascontiguousarray(depth),
        ku.reshape(-1),
        kv.reshape(-1),
        across_axis(floor),
        candidates,
        in_dtype(stats.box, np.int64),
        head_rule_args(config),
        config.split_max_people,
        float(config.split_valley_drop_m),
    )
    parts: list[tuple[int, list[np.ndarray]]] = []
    for domain, cuts in zip(candidates.tolist(), all_cuts, strict=True):
        if cuts:
            x0, y0, x1, y1 = stats.box[domain].tolist()
            inside = labels[y0 : y1 + 1, x0 : x1 + 1] == domain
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


def head_rule_args(config: DetectorConfig) -> tuple[float, float, float, float, float, float, float]:
    """``head_rule(config).kernel_args()`` without the dataclass (~1 us instead of ~9 in the
    pipeline)."""
    low, high = config.head_width_m
    return (
        float(config.head_depth_m),
        float(low),
        float(high),
        float(config.shoulder_drop_m),
        float(config.shoulder_width_m),
        float(config.head_min_gap_m),
        float(config.head_peak_m),
    )


def head_rule(config: DetectorConfig) -> HeadRule:
    """The head-and-shoulders rule of ``config`` (``heads.HeadRule``)."""
    return HeadRule(
        head_depth_m=config.head_depth_m,
        head_width_m=config.head_width_m,
        shoulder_drop_m=config.shoulder_drop_m,
        shoulder_width_m=config.shoulder_width_m,
        min_gap_m=config.head_min_gap_m,
        peak_m=config.head_peak_m,
    )


def _points_mm(
    depth: np.ndarray, intrinsics: Intrinsics, rows: np.ndarray, cols: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame x, y, z (float32 mm) of the pixels ``(rows, cols)``, as the kernel has them."""
    ku, kv = ray_factors(depth.shape, intrinsics)
    z = depth[rows, cols].astype(np.float32)
    return ku[0, cols] * z, kv[rows, 0] * z, z


def _relabel_parts(
    labelling: Labelling,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: FloorPlane | None,
    parts: list[tuple[int, list[np.ndarray]]],
) -> Labelling:
    """Give the parts of each split domain after the first a new label, and measure them all."""
    stats = labelling.stats
    labels = labelling.labels
    _, (ax, ay, az) = floor_axes(floor)
    n = len(stats)
    new_rows: dict[str, list] = {k: [] for k in ("count", "box", "ext", "sum")}
    replaced: dict[int, tuple] = {}
    next_label = n
    for domain, masks in parts:
        x0, y0, _, _ = (int(v) for v in stats.box[domain])
        for k, mask in enumerate(masks):
            r, c = np.nonzero(mask)
            rows, cols = r + y0, c + x0
            label = domain if k == 0 else next_label
            if k:
                next_label += 1
                labels[rows, cols] = label
            x, y, z = _points_mm(depth, intrinsics, rows, cols)
            h = labelling.height[rows, cols]
            w = x if floor is None else ax * x + ay * y + az * z
            measured = (
                len(r),
                (int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max())),
                (float(h.min()), float(h.max()), float(w.min()), float(w.max())),
                (
                    float(x.sum(dtype=np.float64)),
                    float(y.sum(dtype=np.float64)),
                    float(z.sum(dtype=np.float64)),
                ),
            )
            if k == 0:
                replaced[domain] = measured
            else:
                for key, value in zip(new_rows, measured, strict=True):
                    new_rows[key].append(value)
    count = np.concatenate([stats.pixel_count, np.array(new_rows["count"], dtype=np.int64)])
    box = np.concatenate([stats.box, np.array(new_rows["box"], dtype=stats.box.dtype).reshape(-1, 4)])
    ext = np.concatenate(
        [np.stack([stats.height_min, stats.height_max, stats.width_min, stats.width_max], axis=1),
         np.array(new_rows["ext"], dtype=np.float64).reshape(-1, 4)]
    )  # fmt: skip
    sums = np.concatenate([stats.point_sum, np.array(new_rows["sum"], dtype=np.float64).reshape(-1, 3)])
    for domain, (c, b, e, s) in replaced.items():
        count[domain], box[domain], ext[domain], sums[domain] = c, b, e, s
    return dataclasses.replace(
        labelling,
        labels=labels,
        stats=DomainStats(
            domain=np.arange(len(count)),
            pixel_count=count,
            box=box,
            height_min=ext[:, 0].copy(),
            height_max=ext[:, 1].copy(),
            width_min=ext[:, 2].copy(),
            width_max=ext[:, 3].copy(),
            point_sum=sums,
        ),
    )
