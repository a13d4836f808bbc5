"""Shape features of a domain (upper half -> outline -> descriptors) and the shortcuts taken for
speed: each must give exactly what the plain computation gives."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from service.core.config import DetectorConfig
from service.core.contour import outer_contour, shape_outline, upper_half
from service.core.features import (
    _resize_top_left,
    domain_shape_features,
    outline_features,
    resize_mask,
)


def random_domain(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A blob of ellipses and rectangles in a box it touches on every side (as a domain's
    bounding box is), and per-pixel heights falling down the rows, with noise."""
    height, width = (int(v) for v in rng.integers(20, 260, 2))
    mask = np.zeros((height, width), dtype=np.uint8)
    for _ in range(int(rng.integers(1, 6))):
        cx, cy = int(rng.integers(0, width)), int(rng.integers(0, height))
        if rng.random() < 0.5:
            axes = (int(rng.integers(2, width // 2 + 3)), int(rng.integers(2, height // 2 + 3)))
            cv2.ellipse(mask, (cx, cy), axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        else:
            cv2.rectangle(mask, (cx, cy), (int(rng.integers(0, width)), int(rng.integers(0, height))), 1, -1)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    mask = mask[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1].astype(bool)
    heights = -np.arange(mask.shape[0], dtype=np.float64)[:, None] * rng.uniform(2.0, 20.0)
    heights = heights + rng.normal(0.0, 3.0, mask.shape)
    return mask, heights


def plain_closed_features(
    mask: np.ndarray, heights: np.ndarray, config: DetectorConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The closed-outline features computed the plain way: the whole box resized and outlined."""
    low, high = float(heights[mask].min()), float(heights[mask].max())
    upper = upper_half(mask, heights, low, high)
    rows = np.flatnonzero(upper.any(axis=1))
    scale = 1.0
    if config.normalised_rows:
        scale = config.normalised_rows / float(rows[-1] - rows[0] + 1)
        upper = resize_mask(upper, scale)
    outline = shape_outline(upper, upper, dilation_px=config.dilation_px, kind="closed")
    return outline_features(outline, config), outline / scale


@pytest.mark.parametrize(
    "config",
    [DetectorConfig(), DetectorConfig.paper(), DetectorConfig(dilation_px=2, normalised_rows=20)],
    ids=["default", "paper", "small"],
)
def test_features_equal_the_whole_box_computation(config: DetectorConfig) -> None:
    # Only the upper half's part of the box is resized (default) or outlined (paper): the
    # descriptors and outline must be the same bytes as from the whole box.
    rng = np.random.default_rng(7)
    for _ in range(40):
        mask, heights = random_domain(rng)
        low, high = float(heights[mask].min()), float(heights[mask].max())
        if not upper_half(mask, heights, low, high).any():
            continue
        features, outline = domain_shape_features(mask, heights, low, high, config)
        expected_features, expected_outline = plain_closed_features(mask, heights, config)
        assert features.tobytes() == expected_features.tobytes()
        np.testing.assert_array_equal(outline, expected_outline)


def test_resize_top_left_is_the_corner_of_resize_mask() -> None:
    # Scale factors near 1 (the corner may keep its size: cv2.resize then copies), exact
    # ratios (OpenCV's fast area path) and the detector's 64 / rows, shrinking and enlarging.
    rng = np.random.default_rng(3)
    for case in range(3000):
        height, width = (int(v) for v in rng.integers(1, 200, 2))
        mask = rng.random((height, width)) < rng.uniform(0.05, 0.95)
        if case % 2:
            mask = cv2.dilate(mask.view(np.uint8), np.ones((5, 5), np.uint8)).view(bool)
        rows, cols = int(rng.integers(1, height + 1)), int(rng.integers(1, width + 1))
        mask[rows:] = False
        mask[:, cols:] = False
        scale = [
            float(np.exp(rng.uniform(np.log(0.05), np.log(4.0)))),
            float(rng.uniform(0.97, 1.03)),
            float(rng.choice([0.5, 0.25, 1 / 3, 2.0, 3.0, 1.0])),
            64.0 / float(rng.integers(8, height + 8)),
        ][case % 4]
        whole = resize_mask(mask, scale)
        corner = _resize_top_left(mask, scale, rows, cols)
        assert corner.shape[0] <= whole.shape[0] and corner.shape[1] <= whole.shape[1]
        np.testing.assert_array_equal(corner, whole[: corner.shape[0], : corner.shape[1]])
        assert np.count_nonzero(corner) == np.count_nonzero(whole), (height, width, rows, cols, scale)


def test_outer_contour_traces_pixels_on_the_mask_border() -> None:
    # outer_contour relies on cv2.findContours framing the image with zeros itself: a mask
    # touching every side gives the contour of the same mask padded by hand.
    rng = np.random.default_rng(5)
    for _ in range(50):
        mask, _ = random_domain(rng)
        padded = np.pad(mask, 1)
        for simplify in (False, True):
            np.testing.assert_array_equal(
                outer_contour(mask, simplify=simplify), outer_contour(padded, simplify=simplify) - 1
            )
