"""Shape features of one domain or one silhouette: upper half -> outline -> P-type descriptors.

The same functions serve detection (``Detector``) and training (silhouettes without depth), so
the descriptors a model was trained on are the ones it is applied to.

Speed: per gated domain the stage used to cost 150-400 us, nearly all of it the
overhead of some 40 numpy and OpenCV calls (a mask, the upper half, its bounding box, a copy to
grey levels, the resize, a threshold, a pad, the dilation, ``findContours``, the resampling, the
FFT).  Now one compiled pass over the box (``_outline.label_upper_pass``) gives the domain's
mask, its upper half as the grey levels the resize takes and the half's bounding box; the
resize is OpenCV's general area path reproduced over the mask's non-zero pixels
(``_outline.area_resize``: the same bytes, 3-4x faster; enlarging and integer factors stay
OpenCV's); one kernel call thresholds, dilates and traces the resized half
(``contour.dilated_outer_contour``); one resamples it (``fourier``); and the FFTs of all the
domains of a frame are one numpy call (``domains_shape_features``).  Every step gives the bytes
the plain computation gives (``tests/test_features.py``, ``tests/test_outline_kernel.py``,
``tests/test_fourier_kernel.py``).

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.2, eqs 1-3: the shape feature (P-type descriptors
       of the upper-half contour).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

from . import _fourier, _outline
from .config import DetectorConfig
from .contour import ContourError, dilated_outer_contour, shape_outline, upper_half
from .fourier import descriptors_of_samples, p_type_descriptors

__all__ = [
    "domain_shape_features",
    "domains_shape_features",
    "outline_features",
    "resize_mask",
    "silhouette_shape_features",
]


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
    return _weighted(features, config)


def _weighted(features: np.ndarray, config: DetectorConfig) -> np.ndarray:
    if config.order_weight_power:
        features = features / _order_weights(config.fourier_order, config.order_weight_power)
    return features


def _resized_size(shape: tuple[int, ...], scale: float) -> tuple[int, int]:
    """``(width, height)`` of a ``shape`` mask resized by ``scale``."""
    return max(round(shape[1] * scale), 1), max(round(shape[0] * scale), 1)


def resize_mask(mask: np.ndarray, scale: float) -> np.ndarray:
    """A boolean mask resized by ``scale``: area interpolation (linear when enlarging), then a
    0.5 threshold, which keeps thin parts when shrinking."""
    levels = np.ascontiguousarray(mask).view(np.uint8) * np.uint8(255)
    return _resize_levels(levels, scale) >= 128


def _resize_levels(levels: np.ndarray, scale: float) -> np.ndarray:
    """``resize_mask`` before its threshold: the grey levels of a 0/255 ``uint8`` mask resized."""
    new_width, new_height = _resized_size(levels.shape, scale)
    if scale < 1:
        resized = np.empty((new_height, new_width), dtype=np.uint8)
        if _outline.area_resize(
            levels, new_width / levels.shape[1], new_height / levels.shape[0], 255, resized
        ):
            return resized
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    return cv2.resize(levels, (new_width, new_height), interpolation=interpolation)


def _resize_top_left(mask: np.ndarray, scale: float, rows: int, cols: int) -> np.ndarray:
    """``resize_mask(mask, scale)`` cut to a top-left part holding all its True pixels, for a
    ``mask`` that is False outside ``mask[:rows, :cols]``: only that corner of ``mask`` is resized.

    Speed: ``cv2.resize`` with ``INTER_AREA`` costs ~3 ns per source pixel (50 us for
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
    levels = np.ascontiguousarray(mask).view(np.uint8) * np.uint8(255)
    return _resize_levels_top_left(levels, scale, rows, cols) >= 128


def _resize_levels_top_left(levels: np.ndarray, scale: float, rows: int, cols: int) -> np.ndarray:
    """``_resize_top_left`` before its threshold, for the 0/255 ``uint8`` levels of the mask (a
    view whose rows are contiguous will do: the corner is passed to OpenCV without a copy)."""
    height, width = levels.shape
    new_width, new_height = _resized_size(levels.shape, scale)
    fx, fy = new_width / width, new_height / height
    rows = min(height, rows + math.ceil(1 / fy) + 2)
    cols = min(width, cols + math.ceil(1 / fx) + 2)
    if (rows, cols) == (height, width):
        return _resize_levels(levels, scale)
    corner = levels[:rows, :cols]
    # the size cv2.resize makes for fx, fy: saturate_cast<int>, i.e. rounded half to even
    size = (round(rows * fy), round(cols * fx))
    if size == corner.shape:
        # cv2.resize copies an image whose size would not change, whatever fx and fy say.
        return _resize_levels(levels, scale)
    if scale < 1:
        resized = np.empty(size, dtype=np.uint8)
        if _outline.area_resize(corner, fx, fy, 255, resized):
            return resized
    interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    return cv2.resize(corner, None, fx=fx, fy=fy, interpolation=interpolation)


def _upper_levels(
    domain_mask: np.ndarray, height_mm: np.ndarray, height_min: float, height_max: float, level: int
) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """``upper_half`` as ``uint8`` (``level`` inside, 0 outside) and its bounding box
    ``(left, top, width, height)`` (zeros when empty), in one kernel pass where the arrays allow."""
    threshold = 0.5 * (height_min + height_max)
    mask = domain_mask.view(np.uint8) if domain_mask.dtype == np.bool_ else None
    if (
        mask is not None
        and height_mm.shape == mask.shape
        and height_mm.dtype in (np.float32, np.float64)
        and height_mm.ndim == 2
        and mask.strides[1] == 1
        and height_mm.strides[1] == height_mm.itemsize
        # a Python float is cast to the heights' dtype, as numpy compares (NEP 50)
        and (type(threshold) is float or np.result_type(height_mm.dtype, threshold) == height_mm.dtype)
    ):
        upper = np.empty(mask.shape, dtype=np.uint8)
        box = _outline.mask_upper_pass(mask, height_mm, float(threshold), level, upper)
        return upper, box
    half = np.ascontiguousarray(upper_half(domain_mask, height_mm, height_min, height_max))
    upper = half.view(np.uint8) * np.uint8(level)
    left, top, width, height = cv2.boundingRect(half.view(np.uint8))
    return upper, (left, top, width, height)


def _upper_level(config: DetectorConfig) -> int:
    """The value of the upper half's pixels in ``_upper_levels``: 255 where they are resized
    (the grey levels ``cv2.resize`` takes), else 1 (a mask)."""
    return 255 if config.normalised_rows and config.contour == "closed" else 1


def _shape_outline(
    domain_mask: np.ndarray,
    upper: np.ndarray,
    box: tuple[int, int, int, int],
    config: DetectorConfig,
) -> tuple[np.ndarray, float]:
    """The outline that feeds the descriptors (int32, in the pixels it was traced in) and the
    scale of those pixels, from the upper half made by ``_upper_levels`` (``_upper_level``)."""
    left, top, box_width, box_height = box
    if box_height == 0:
        raise ContourError("upper half is empty: no contour")
    scale = config.normalised_rows / float(box_height) if config.normalised_rows else 1.0
    if config.contour == "open":
        half = upper.view(bool)
        if config.normalised_rows:
            half, domain_mask = resize_mask(half, scale), resize_mask(domain_mask, scale)
        outline = shape_outline(domain_mask, half, dilation_px=config.dilation_px, kind="open")
    elif config.normalised_rows:
        resized = _resize_levels_top_left(upper, scale, top + box_height, left + box_width)
        outline = dilated_outer_contour(resized, threshold=128, dilation_px=config.dilation_px)
    else:
        corner = upper[top : top + box_height, left : left + box_width]
        outline = dilated_outer_contour(corner, threshold=1, dilation_px=config.dilation_px)
        outline += np.array([left, top], dtype=outline.dtype)
    return outline, scale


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
    upper, box = _upper_levels(domain_mask, height_mm, height_min, height_max, _upper_level(config))
    outline, scale = _shape_outline(domain_mask, upper, box, config)
    return outline_features(outline, config), outline / scale


def domains_shape_features(
    labels: np.ndarray,
    height_mm: np.ndarray,
    boxes: Sequence[tuple[int, int, int, int]],
    domains: Sequence[int],
    height_min: Sequence[float],
    height_max: Sequence[float],
    config: DetectorConfig,
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The descriptors of several domains of one labelling, and their masks, as
    ``domain_shape_features`` of each gives them.

    Parameters
    ----------
    labels : ndarray of int, shape (H, W)
        The labelling (``Labelling.labels``: int32, which one kernel pass reads).
    height_mm : ndarray of float32 or float64, shape (H, W)
        Every pixel's height (``Labelling.height``).
    boxes : sequence of (x0, y0, x1, y1)
        Each domain's inclusive pixel box.
    domains : sequence of int
        Each domain's label.
    height_min, height_max : sequences of float
        Each domain's height extent, mm (its upper half lies above their mean).
    config : DetectorConfig

    Returns
    -------
    features : ndarray of float64, shape (D, 4N)
        One row per domain, equal to ``domain_shape_features(mask, height, lo, hi, config)[0]``
        with ``mask = labels[box] == domain``.
    masks : tuple of ndarray of bool
        Each domain's mask inside its box.

    Notes
    -----
    One kernel pass per box makes both the mask and the upper half (``_outline.label_upper_pass``),
    and with a fixed number of resampled points the FFTs of all domains are one numpy call on
    a ``(D, n + 1)`` batch (numpy computes each row as it computes one curve: checked bit for bit).
    """
    if labels.ndim != 2 or labels.shape != height_mm.shape:
        raise ValueError(
            f"labels and heights must be (H, W) of one shape, got {labels.shape} and {height_mm.shape}"
        )
    # the kernel reads int32 labels and float heights (the labelling's); others make numpy masks
    one_pass = labels.dtype == np.int32 and height_mm.dtype in (np.float32, np.float64)
    count = len(boxes)
    if not count == len(domains) == len(height_min) == len(height_max):
        raise ValueError(
            f"{count} boxes, {len(domains)} domains, {len(height_min)} and {len(height_max)} extents"
        )
    order = config.fourier_order
    if count == 0:
        return np.zeros((0, 4 * order)), ()
    n = config.resample_points
    closed = config.contour == "closed"
    level = _upper_level(config)
    samples = np.empty((2, count, n + 1)) if n > 0 else None
    rows: list[np.ndarray] = []
    masks = []
    for i, ((x0, y0, x1, y1), label, low, high) in enumerate(
        zip(boxes, domains, height_min, height_max, strict=True)
    ):
        heights = height_mm[y0 : y1 + 1, x0 : x1 + 1]
        if one_pass:
            mask = np.empty((y1 - y0 + 1, x1 - x0 + 1), dtype=np.uint8)
            upper = np.empty_like(mask)
            threshold = 0.5 * (float(low) + float(high))
            box = _outline.label_upper_pass(
                labels[y0 : y1 + 1, x0 : x1 + 1], heights, int(label), threshold, level, mask, upper
            )
            domain_mask = mask.view(bool)
        else:
            domain_mask = labels[y0 : y1 + 1, x0 : x1 + 1] == label
            upper, box = _upper_levels(domain_mask, heights, float(low), float(high), level)
        masks.append(domain_mask)
        outline, _ = _shape_outline(domain_mask, upper, box, config)
        if samples is None:
            rows.append(outline_features(outline, config))
        elif _fourier.resample(np.ascontiguousarray(outline, dtype=np.int32), closed,
                               config.resample_step_px, n, samples[0, i], samples[1, i]) is None:  # fmt: skip
            raise AssertionError("an outline traced here steps more than one pixel")  # pragma: no cover
    if samples is None:
        features = np.array(rows)
    else:
        features = _weighted(descriptors_of_samples(samples[0], samples[1], order=order), config)
    return features, tuple(masks)


def silhouette_shape_features(mask: np.ndarray, config: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Descriptors and outline of a binary silhouette (no depth): height is the negated row."""
    if mask.ndim != 2 or not mask.any():
        raise ValueError(f"silhouette must be a non-empty 2-D mask, got shape {mask.shape}")
    rows = np.flatnonzero(mask.any(axis=1))
    height = -np.arange(mask.shape[0], dtype=np.float64)[:, None] * np.ones((1, mask.shape[1]))
    return domain_shape_features(mask.astype(bool), height, -float(rows[-1]), -float(rows[0]), config)
