"""Size gating of domains (paper §2.1).

"The domains within an area of height 0.5 m - 1.9 m (in the y direction) and width
0.3 m - 1.5 m (in the x direction) were to be detected as persons."  A domain's height is its
extent along the up direction (the floor normal, or -y without a floor) and its width its
extent across the view (see ``floor.height_and_width_axes``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import DetectorConfig
from .labelling import Labelling, Runs

__all__ = ["DomainStats", "domain_stats", "size_gate"]


@dataclass(frozen=True, eq=False)
class DomainStats:
    """Measurements of the candidate domains: those with at least ``min_pixels`` pixels and not
    provably too tall or too wide for the gate (see :func:`domain_stats`).

    ``domain`` holds their labels; every other array is parallel to it.  ``box`` is int
    ``(n, 4)`` ``[x0, y0, x1, y1]`` inclusive pixel bounds; heights and widths are the min/max
    coordinates along the up and across axes in mm.
    """

    domain: np.ndarray
    pixel_count: np.ndarray
    box: np.ndarray
    height_min: np.ndarray
    height_max: np.ndarray
    width_min: np.ndarray
    width_max: np.ndarray
    runs: Runs  # the candidates' runs, numbered as the arrays above, grouped by domain

    @property
    def height_m(self) -> np.ndarray:
        return (self.height_max - self.height_min) / 1000.0

    @property
    def width_m(self) -> np.ndarray:
        return (self.width_max - self.width_min) / 1000.0


def domain_stats(
    labelling: Labelling,
    height_mm: np.ndarray,
    width_mm: np.ndarray,
    *,
    min_pixels: int = 1,
    max_height_m: float = np.inf,
    max_width_m: float = np.inf,
) -> DomainStats:
    """Pixel counts, pixel boxes and metric extents of the domains that may pass the size gate:
    ``min_pixels`` or more pixels, and not provably taller than ``max_height_m`` or wider than
    ``max_width_m``.  Everything is reduced run by run (a noisy frame has thousands of tiny
    domains: they cost nothing).

    The proof uses the end pixels of a domain's runs, a subset of its pixels, so their extent
    is a lower bound of the domain's: a wall or a large table is set aside for the cost of its
    runs, not of its pixels.  Measured on the frames of ``bench/bench_core.py``: the pixels
    whose extents are computed fall from 222k to 61k on office1 and from 271k to under 1k on the
    empty PCL grabber frames; no domain that passes the gate is set aside (the gate's result
    is the same; ``tests/test_gating.py`` checks it on random scenes).
    """
    counts = labelling.runs.pixel_counts()
    candidates = np.flatnonzero(counts >= min_pixels)
    runs = labelling.runs.subset(candidates)  # grouped by domain: one reduceat per domain
    possible = np.ones(len(candidates), dtype=bool)
    for values, limit in ((height_mm, max_height_m), (width_mm, max_width_m)):
        if np.isfinite(limit) and len(candidates):
            possible &= _run_ends_extent_m(runs, values) <= limit
    if not possible.all():
        candidates = candidates[possible]
        runs = runs.subset(np.flatnonzero(possible))
    image_width = labelling.shape[1]
    row, col_first = runs.first // image_width, runs.first % image_width
    box = np.stack(
        [
            runs.per_domain(np.minimum, col_first),
            runs.per_domain(np.minimum, row),
            runs.per_domain(np.maximum, col_first + runs.lengths - 1),
            runs.per_domain(np.maximum, row),
        ],
        axis=1,
    )
    height_min, height_max = runs.min_max(height_mm)
    width_min, width_max = runs.min_max(width_mm)
    return DomainStats(
        domain=candidates,
        pixel_count=counts[candidates],
        box=box,
        height_min=height_min,
        height_max=height_max,
        width_min=width_min,
        width_max=width_max,
        runs=runs,
    )


def _run_ends_extent_m(runs: Runs, values: np.ndarray) -> np.ndarray:
    """Per domain of ``runs`` (grouped by domain), the extent in metres of ``values`` (mm) over
    the first and last pixels of its runs, computed as ``DomainStats.height_m`` is."""
    assert runs.domain_starts is not None
    flat = values.reshape(-1)
    at_first, at_last = flat[runs.first], flat[runs.last]
    low = np.minimum(
        np.minimum.reduceat(at_first, runs.domain_starts), np.minimum.reduceat(at_last, runs.domain_starts)
    )
    high = np.maximum(
        np.maximum.reduceat(at_first, runs.domain_starts), np.maximum.reduceat(at_last, runs.domain_starts)
    )
    return (high.astype(np.float64) - low.astype(np.float64)) / 1000.0


def size_gate(stats: DomainStats, config: DetectorConfig, image_shape: tuple[int, int]) -> np.ndarray:
    """Indices into ``stats`` of the domains whose size may be a person's (§2.1), largest first.

    Domains cut by the image border get the relaxed minimum of ``config`` along the cut axis
    (see ``DetectorConfig.min_height_when_cut_m``); the maxima always hold.
    """
    height, width = stats.height_m, stats.width_m
    rows, cols = image_shape
    x0, y0, x1, y1 = stats.box.T
    margin = config.border_px
    cut_vertically = (y0 <= margin) | (y1 >= rows - 1 - margin)
    cut_sideways = (x0 <= margin) | (x1 >= cols - 1 - margin)
    min_height = np.full(len(height), config.min_height_m)
    min_width = np.full(len(width), config.min_width_m)
    if config.min_height_when_cut_m is not None:
        min_height[cut_vertically] = min(config.min_height_when_cut_m, config.min_height_m)
    if config.min_width_when_cut_m is not None:
        min_width[cut_sideways] = min(config.min_width_when_cut_m, config.min_width_m)
    keep = (
        (stats.pixel_count >= config.min_pixels)
        & (height >= min_height)
        & (height <= config.max_height_m)
        & (width >= min_width)
        & (width <= config.max_width_m)
    )
    gated = np.flatnonzero(keep)
    return gated[np.argsort(-stats.pixel_count[gated], kind="stable")]
