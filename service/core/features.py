"""Shape features of one domain or one silhouette: upper half -> outline -> P-type descriptors.

The same function serves detection (``Detector``) and training (silhouettes without depth), so
the descriptors a model was trained on are the ones it is applied to.
"""

from __future__ import annotations

import numpy as np

from .config import DetectorConfig
from .contour import shape_outline, upper_half
from .fourier import p_type_descriptors

__all__ = ["domain_shape_features", "outline_features", "silhouette_shape_features"]


def outline_features(outline: np.ndarray, config: DetectorConfig) -> np.ndarray:
    """P-type descriptors of an outline made by ``contour.shape_outline`` under ``config``."""
    return p_type_descriptors(
        outline,
        closed=config.contour == "closed",
        order=config.fourier_order,
        step=config.resample_step_px,
        n_segments=config.resample_points,
    )


def domain_shape_features(
    domain_mask: np.ndarray,
    height_mm: np.ndarray,
    height_min: float,
    height_max: float,
    config: DetectorConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors ``(4N,)`` and outline ``(K, 2)`` of a domain given its per-pixel heights."""
    upper = upper_half(domain_mask, height_mm, height_min, height_max)
    outline = shape_outline(domain_mask, upper, dilation_px=config.dilation_px, kind=config.contour)
    return outline_features(outline, config), outline


def silhouette_shape_features(mask: np.ndarray, config: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors and outline of a binary silhouette (no depth): height is the negated row."""
    if mask.ndim != 2 or not mask.any():
        raise ValueError(f"silhouette must be a non-empty 2-D mask, got shape {mask.shape}")
    rows = np.flatnonzero(mask.any(axis=1))
    height = -np.arange(mask.shape[0], dtype=np.float64)[:, None] * np.ones((1, mask.shape[1]))
    return domain_shape_features(mask.astype(bool), height, -float(rows[-1]), -float(rows[0]), config)
