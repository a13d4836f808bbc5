"""Size gating of domains (paper §2.1).

"The domains within an area of height 0.5 m - 1.9 m (in the y direction) and width
0.3 m - 1.5 m (in the x direction) were to be detected as persons."  A domain's height is its
extent along the up direction (the floor normal, or -y without a floor) and its width its
extent across the view (see ``floor.floor_axes``); both come with the labelling
(``labelling.DomainStats``).

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1: the domains kept by their size (width and height
       in metres).
"""

from __future__ import annotations

import numpy as np

from . import _person
from .config import DetectorConfig
from .labelling import DomainStats

__all__ = ["gate_reasons", "size_gate"]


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
    # one compiled pass over the statistics (_person.size_gate): the numpy rules cost
    # 0.025 ms on their own and ~0.07 ms in the pipeline, where the labelling has just evicted
    # the interpreter's caches; _failures is the numpy definition (gate_reasons, the tests)
    cut = config.min_height_when_cut_m
    cut_width = config.min_width_when_cut_m
    view_x0, view_y0, view_x1, view_y1 = view_box
    return _person.size_gate(
        *stats.kernel_arrays(),
        view_x0,
        view_y0,
        view_x1,
        view_y1,
        config.border_px,
        config.min_pixels,
        config.min_height_m,
        config.min_height_m if cut is None else min(cut, config.min_height_m),
        config.max_height_m,
        config.min_width_m,
        config.min_width_m if cut_width is None else min(cut_width, config.min_width_m),
        config.max_width_m,
    )


def gate_reasons(
    stats: DomainStats, config: DetectorConfig, view_box: tuple[int, int, int, int], indices: np.ndarray
) -> list[str]:
    """Why :func:`size_gate` drops each of ``indices``: the failed rules joined by ``", "``
    (``"too few pixels"``, ``"too short"``, ``"too tall"``, ``"too narrow"``, ``"too wide"``),
    ``""`` for a domain that passes."""
    failures = _failures(stats, config, view_box)
    return [", ".join(name for name, failed in failures.items() if failed[i]) for i in np.asarray(indices)]


def _failures(
    stats: DomainStats,
    config: DetectorConfig,
    view_box: tuple[int, int, int, int],
    index: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Each rule of the size gate and the domains (bool per domain, or per entry of ``index``
    when given) that fail it."""
    if index is None:
        index = np.arange(len(stats))
    pixel_count, box = stats.pixel_count[index], stats.box[index]
    height = (stats.height_max[index] - stats.height_min[index]) / 1000.0
    width = (stats.width_max[index] - stats.width_min[index]) / 1000.0
    view_x0, view_y0, view_x1, view_y1 = view_box
    x0, y0, x1, y1 = box.T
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
        "too few pixels": pixel_count < config.min_pixels,
        "too short": height < min_height,
        "too tall": height > config.max_height_m,
        "too narrow": width < min_width,
        "too wide": width > config.max_width_m,
    }
