"""Shape features of one domain or one silhouette: upper half -> outline -> P-type descriptors.

The same function serves detection (``Detector``) and training (silhouettes without depth), so
the descriptors a model was trained on are the ones it is applied to.
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import DetectorConfig
from .contour import ContourError, shape_outline, upper_half
from .fourier import p_type_descriptors

__all__ = ["domain_shape_features", "outline_features", "resize_mask", "silhouette_shape_features"]


def outline_features(outline: np.ndarray, config: DetectorConfig) -> np.ndarray:
    """P-type descriptors of an outline made by ``contour.shape_outline`` under ``config``,
    each ``c(k)`` divided by ``|k| ** config.order_weight_power``."""
    features = p_type_descriptors(
        outline,
        closed=config.contour == "closed",
        order=config.fourier_order,
        step=config.resample_step_px,
        n_segments=config.resample_points,
    )
    if config.order_weight_power:
        order = config.fourier_order
        k = np.abs(np.concatenate([np.arange(-order, 0), np.arange(1, order + 1)]))
        features = features / np.tile(k.astype(np.float64) ** config.order_weight_power, 2)
    return features


def resize_mask(mask: np.ndarray, scale: float) -> np.ndarray:
    """A boolean mask resized by ``scale``: area interpolation (linear when enlarging), then a
    0.5 threshold, which keeps thin parts when shrinking."""
    size = (max(round(mask.shape[1] * scale), 1), max(round(mask.shape[0] * scale), 1))
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    levels = np.ascontiguousarray(mask).view(np.uint8) * np.uint8(255)
    return cv2.resize(levels, size, interpolation=interpolation) >= 128


def domain_shape_features(
    domain_mask: np.ndarray,
    height_mm: np.ndarray,
    height_min: float,
    height_max: float,
    config: DetectorConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors ``(4N,)`` and outline ``(K, 2)`` (pixels of the mask) of a domain given its
    per-pixel heights.

    With ``config.normalised_rows`` the masks are first resized so that the upper half spans
    that many rows (the outline is returned in the original pixels).
    """
    upper = upper_half(domain_mask, height_mm, height_min, height_max)
    rows = np.flatnonzero(upper.any(axis=1))
    if len(rows) == 0:
        raise ContourError("upper half is empty: no contour")
    scale = 1.0
    if config.normalised_rows:
        scale = config.normalised_rows / float(rows[-1] - rows[0] + 1)
        upper = resize_mask(upper, scale)
        # Only the open outline needs the rest of the domain (to find the cut).
        domain_mask = resize_mask(domain_mask, scale) if config.contour == "open" else upper
    outline = shape_outline(domain_mask, upper, dilation_px=config.dilation_px, kind=config.contour)
    return outline_features(outline, config), outline / scale


def silhouette_shape_features(mask: np.ndarray, config: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors and outline of a binary silhouette (no depth): height is the negated row."""
    if mask.ndim != 2 or not mask.any():
        raise ValueError(f"silhouette must be a non-empty 2-D mask, got shape {mask.shape}")
    rows = np.flatnonzero(mask.any(axis=1))
    height = -np.arange(mask.shape[0], dtype=np.float64)[:, None] * np.ones((1, mask.shape[1]))
    return domain_shape_features(mask.astype(bool), height, -float(rows[-1]), -float(rows[0]), config)
