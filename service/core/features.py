"""Shape features of one domain or one silhouette: upper half -> outline -> P-type descriptors.

The same function serves detection (``Detector``) and training (silhouettes without depth), so
the descriptors a model was trained on are the ones it is applied to.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from .config import DetectorConfig
from .contour import ContourError, shape_outline, upper_half
from .fourier import p_type_descriptors

__all__ = ["domain_shape_features", "outline_features", "resize_mask", "silhouette_shape_features"]


@lru_cache(maxsize=16)
def _order_weights(order: int, power: float) -> np.ndarray:
    """``|k| ** power`` for the feature layout of ``p_type_descriptors`` (read-only)."""
    k = np.abs(np.concatenate([np.arange(-order, 0), np.arange(1, order + 1)]))
    weights = np.tile(k.astype(np.float64) ** power, 2)
    weights.setflags(write=False)
    return weights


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
        features = features / _order_weights(config.fourier_order, config.order_weight_power)
    return features


def _resized_size(shape: tuple[int, ...], scale: float) -> tuple[int, int]:
    """``(width, height)`` of a ``shape`` mask resized by ``scale``."""
    return max(round(shape[1] * scale), 1), max(round(shape[0] * scale), 1)


def resize_mask(mask: np.ndarray, scale: float) -> np.ndarray:
    """A boolean mask resized by ``scale``: area interpolation (linear when enlarging), then a
    0.5 threshold, which keeps thin parts when shrinking."""
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    levels = np.ascontiguousarray(mask).view(np.uint8) * np.uint8(255)
    return cv2.resize(levels, _resized_size(mask.shape, scale), interpolation=interpolation) >= 128


def _resize_top_left(mask: np.ndarray, scale: float, rows: int, cols: int) -> np.ndarray:
    """``resize_mask(mask, scale)`` cut to a top-left part holding all its True pixels, for a
    ``mask`` that is False outside ``mask[:rows, :cols]``: only that corner of ``mask`` is resized.

    Speed (issue 2): ``cv2.resize`` with ``INTER_AREA`` costs ~3 ns per source pixel (50 us for
    a 119 x 119 box, 430 us for 400 x 400), while the upper half fills only the top half of its
    domain's box (median over the real gated domains; 42 % of the box's area on average).
    OpenCV computes each output pixel from its own footprint, with weights set by the scale
    factors alone.  So the corner, plus more rows and columns than one output pixel spans, is
    resized with the whole mask's factors (``fx = new_width / width``: the value ``cv2.resize``
    derives from ``dsize``): the output pixels over the corner get the same bytes, and those
    clipped by the cut cover only False pixels (0 either way).  The top and left are not cut,
    as that would shift the sampling grid.  Checked bit for bit against ``resize_mask`` on every
    gated domain of the real frames and on random masks (``tests/test_features.py``).
    """
    height, width = mask.shape
    new_width, new_height = _resized_size(mask.shape, scale)
    fx, fy = new_width / width, new_height / height
    rows = min(height, rows + math.ceil(1 / fy) + 2)
    cols = min(width, cols + math.ceil(1 / fx) + 2)
    if (rows, cols) == (height, width):
        return resize_mask(mask, scale)
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    levels = np.ascontiguousarray(mask[:rows, :cols]).view(np.uint8) * np.uint8(255)
    resized = cv2.resize(levels, None, fx=fx, fy=fy, interpolation=interpolation)
    if resized.shape == levels.shape:
        # cv2.resize copies an image whose size would not change, whatever fx and fy say.
        return resize_mask(mask, scale)
    return resized >= 128


def domain_shape_features(
    domain_mask: np.ndarray,
    height_mm: np.ndarray,
    height_min: float,
    height_max: float,
    config: DetectorConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors ``(4N,)`` and outline ``(K, 2)`` (pixels of the mask) of a domain (boolean
    ``domain_mask``) given its per-pixel heights.

    With ``config.normalised_rows`` the masks are first resized so that the upper half spans
    that many rows (the outline is returned in the original pixels).

    The closed outline depends on the upper half alone, so only the part of the box holding it
    is resized (``_resize_top_left``) or, at the camera's pixels, outlined (its bounding box,
    the outline shifted back): the same outline from about half the pixels.
    """
    upper = upper_half(domain_mask, height_mm, height_min, height_max)
    # The upper half's bounding box: one cv2 call (~2 us) where two np.any and np.flatnonzero
    # per axis cost ~10 us.
    left, top, box_width, box_height = cv2.boundingRect(np.ascontiguousarray(upper).view(np.uint8))
    if box_height == 0:
        raise ContourError("upper half is empty: no contour")
    scale = config.normalised_rows / float(box_height) if config.normalised_rows else 1.0
    if config.contour == "open":
        if config.normalised_rows:
            upper, domain_mask = resize_mask(upper, scale), resize_mask(domain_mask, scale)
        outline = shape_outline(domain_mask, upper, dilation_px=config.dilation_px, kind="open")
    elif config.normalised_rows:
        upper = _resize_top_left(upper, scale, top + box_height, left + box_width)
        outline = shape_outline(upper, upper, dilation_px=config.dilation_px, kind="closed")
    else:
        upper = upper[top : top + box_height, left : left + box_width]
        outline = shape_outline(upper, upper, dilation_px=config.dilation_px, kind="closed")
        outline += np.array([left, top], dtype=outline.dtype)
    return outline_features(outline, config), outline / scale


def silhouette_shape_features(mask: np.ndarray, config: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors and outline of a binary silhouette (no depth): height is the negated row."""
    if mask.ndim != 2 or not mask.any():
        raise ValueError(f"silhouette must be a non-empty 2-D mask, got shape {mask.shape}")
    rows = np.flatnonzero(mask.any(axis=1))
    height = -np.arange(mask.shape[0], dtype=np.float64)[:, None] * np.ones((1, mask.shape[1]))
    return domain_shape_features(mask.astype(bool), height, -float(rows[-1]), -float(rows[0]), config)
