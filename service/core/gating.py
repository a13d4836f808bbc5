"""Size gating of domains (paper §2.1).

"The domains within an area of height 0.5 m - 1.9 m (in the y direction) and width
0.3 m - 1.5 m (in the x direction) were to be detected as persons."  A domain's height is its
extent along the up direction (the floor normal, or -y without a floor) and its width its
extent across the view (see ``floor.floor_axes``); both come with the labelling
(``labelling.DomainStats``).
"""

from __future__ import annotations

import numpy as np

from .config import DetectorConfig
from .labelling import DomainStats

__all__ = ["size_gate"]


def size_gate(stats: DomainStats, config: DetectorConfig, image_shape: tuple[int, int]) -> np.ndarray:
    """Indices into ``stats`` of the domains whose size may be a person's (§2.1), largest first
    (ties in the order of ``stats``).

    Domains cut by the image border get the relaxed minimum of ``config`` along the cut axis
    (see ``DetectorConfig.min_height_when_cut_m``); the maxima always hold.  Domains with fewer
    than ``config.min_pixels`` pixels never pass.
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
