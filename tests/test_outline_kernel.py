"""The compiled outline kernels (``service/core/_outline.pyx``) give OpenCV's and numpy's bytes:
border following against ``cv2.findContours``, dilation against ``cv2.dilate``, the area resize
against ``cv2.resize``, the mask and upper-half pass against numpy, and the whole descriptor
stage against the plain OpenCV + numpy computation on every gated domain of the real frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from service.core import _outline
from service.core.config import DetectorConfig
from service.core.contour import (
    ContourError,
    _opencv_outer_contour,
    _pad,
    dilate,
    dilated_outer_contour,
    outer_contour,
    upper_half,
)
from service.core.detector import segment_frame
from service.core.features import _resized_size, domain_shape_features, domains_shape_features
from service.core.fourier import p_type_descriptors
from service.core.frame import Frame, Intrinsics
from service.core.io import frame_from_files, frame_from_pcd

FIXTURES = Path(__file__).parent / "fixtures"


def random_mask(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Ellipses and rectangles (one or several parts, holes), sometimes eaten by noise, or noise."""
    mask = np.zeros((height, width), dtype=np.uint8)
    if rng.random() < 0.25:
        return (rng.random((height, width)) < rng.uniform(0.05, 0.95)).astype(np.uint8)
    for _ in range(int(rng.integers(1, 6))):
        centre = (int(rng.integers(0, width)), int(rng.integers(0, height)))
        if rng.random() < 0.5:
            axes = (int(rng.integers(1, width // 2 + 2)), int(rng.integers(1, height // 2 + 2)))
            cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        else:
            corner = (int(rng.integers(0, width)), int(rng.integers(0, height)))
            cv2.rectangle(mask, centre, corner, 1, -1)
    if rng.random() < 0.5:
        mask &= (rng.random((height, width)) < 0.9).astype(np.uint8)
    return mask


# --------------------------------------------------------------------------------------------
# border following
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("simplify", [False, True])
def test_mask_outline_is_opencv_on_random_masks(simplify: bool) -> None:
    # One part or several (the largest is kept), holes, one-pixel necks and diagonal links,
    # masks touching their border, single pixels; rows taken from a larger array (a box).
    rng = np.random.default_rng(1)
    several = ties = 0
    for case in range(1500):
        height, width = (int(v) for v in rng.integers(1, 60, 2))
        big = random_mask(rng, height + 4, width + 6)
        mask = big[2 : 2 + height, 3 : 3 + width]  # a view with row stride != width
        components, contour = _outline.mask_outline(mask, not simplify)
        if not mask.any():
            assert (components, contour) == (0, None)
            with pytest.raises(ContourError):
                outer_contour(mask.astype(bool), simplify=simplify)
            continue
        expected = _opencv_outer_contour(mask.astype(bool), simplify=simplify)
        if components == -2:  # two parts of the same area: OpenCV's order decides
            ties += 1
            assert contour is None
        else:
            assert components == cv2.connectedComponents(np.ascontiguousarray(mask), connectivity=8)[0] - 1
            several += components > 1
            assert contour is not None and contour.dtype == np.int32
            np.testing.assert_array_equal(contour, expected)
        np.testing.assert_array_equal(outer_contour(mask.astype(bool), simplify=simplify), expected)
        np.testing.assert_array_equal(
            outer_contour(mask.astype(bool), simplify=simplify, offset=(5, -2)),
            expected + np.array([5, -2], dtype=np.int32),
        )
        assert case % 7 or np.array_equal(outer_contour(mask, simplify=simplify), expected)  # uint8 too
    assert several > 300 and ties > 0  # both paths were exercised


def test_dilated_outline_is_opencv_dilate_and_find_contours() -> None:
    rng = np.random.default_rng(2)
    for case in range(600):
        height, width = (int(v) for v in rng.integers(1, 50, 2))
        mask = random_mask(rng, height, width)
        level = int(rng.integers(1, 256))
        levels = mask * np.uint8(level)
        if case % 3 == 0:  # grey levels around the threshold
            levels = (rng.integers(0, 256, (height, width)) * mask).astype(np.uint8)
        threshold = int(rng.integers(1, 256)) if case % 3 == 0 else level
        binary = levels >= threshold
        for size in (1, 2, 3, 4, 5, 6, 7, 9):
            margin = size + 2
            grown = dilate(_pad(binary, margin), size)
            components, contour = _outline.dilated_outline(levels, threshold, size)
            if not binary.any():
                assert (components, contour) == (0, None)
                continue
            if components == -2:
                continue
            assert components == cv2.connectedComponents(grown.view(np.uint8), connectivity=8)[0] - 1
            expected = _opencv_outer_contour(grown, simplify=False) - margin
            np.testing.assert_array_equal(contour, expected)
            np.testing.assert_array_equal(
                dilated_outer_contour(levels, threshold=threshold, dilation_px=size), expected
            )


def test_outer_contour_of_a_single_pixel_and_lines() -> None:
    for mask in (
        np.ones((1, 1), np.uint8),
        np.ones((1, 7), np.uint8),
        np.ones((7, 1), np.uint8),
        np.eye(6, dtype=np.uint8),
        np.eye(6, dtype=np.uint8)[::-1].copy(),
    ):
        for simplify in (False, True):
            np.testing.assert_array_equal(
                outer_contour(mask, simplify=simplify), _opencv_outer_contour(mask, simplify=simplify)
            )


def test_dilated_outline_checks_its_input() -> None:
    levels = np.zeros((4, 4), np.uint8)
    with pytest.raises(ValueError, match="threshold"):
        _outline.dilated_outline(levels, 0, 5)
    with pytest.raises(ValueError, match="rows must be contiguous"):
        _outline.dilated_outline(np.zeros((4, 8), np.uint8)[:, ::2], 1, 5)
    with pytest.raises(ContourError):
        dilated_outer_contour(levels, threshold=1, dilation_px=5)


# --------------------------------------------------------------------------------------------
# the area resize
# --------------------------------------------------------------------------------------------


def test_area_resize_is_opencv_bit_for_bit() -> None:
    # Masks (level 255, the kernel's whole-cell sums) and any grey levels (level 0), through
    # both of cv2.resize's forms: dsize (the whole mask) and fx, fy (a corner of it).
    rng = np.random.default_rng(3)
    handled = 0
    for case in range(4000):
        height, width = (int(v) for v in rng.integers(1, 260, 2))
        image = random_mask(rng, height, width) * np.uint8(255)
        if case % 5 == 0:
            image = cv2.dilate(image, np.ones((7, 7), np.uint8))
        grey = case % 7 == 0
        if grey:
            image = rng.integers(0, 256, (height, width)).astype(np.uint8)
        scale = [
            float(np.exp(rng.uniform(np.log(0.03), 0.0))),
            64.0 / float(rng.integers(64, 500)),
            float(rng.uniform(0.97, 1.0)),
            float(rng.choice([0.5, 0.25, 1 / 3])),  # OpenCV's integer path: not handled
        ][case % 4]
        if case % 2:
            new_width, new_height = _resized_size(image.shape, scale)
            expected = cv2.resize(image, (new_width, new_height), interpolation=cv2.INTER_AREA)
            fx, fy = new_width / width, new_height / height
            source = image
        else:
            full_width, full_height = width + int(rng.integers(0, 40)), height + int(rng.integers(0, 40))
            new_width, new_height = _resized_size((full_height, full_width), scale)
            fx, fy = new_width / full_width, new_height / full_height
            if round(width * fx) < 1 or round(height * fy) < 1:
                continue
            big = np.zeros((height, width + 5), np.uint8)
            big[:, :width] = image
            source = big[:, :width]  # a view with row stride != width
            expected = cv2.resize(source, None, fx=fx, fy=fy, interpolation=cv2.INTER_AREA)
        out = np.full(expected.shape, 7, np.uint8)
        if _outline.area_resize(source, fx, fy, 0 if grey else 255, out):
            handled += 1
            assert out.tobytes() == expected.tobytes(), (height, width, fx, fy)
        else:
            assert (out == 7).all()
    assert handled > 2500


def test_area_resize_leaves_other_cases_to_opencv() -> None:
    image = np.full((40, 30), 255, np.uint8)
    out = np.zeros((20, 15), np.uint8)
    assert not _outline.area_resize(image, 0.5, 0.5, 255, out)  # integer factors
    assert not _outline.area_resize(image, 2.0, 2.0, 255, np.zeros((80, 60), np.uint8))  # enlarging
    assert not _outline.area_resize(image, 1.0, 1.0, 255, np.zeros((40, 30), np.uint8))  # a copy
    assert not _outline.area_resize(image, 0.7, 1.3, 255, np.zeros((52, 21), np.uint8))  # mixed
    assert (out == 0).all()


# --------------------------------------------------------------------------------------------
# the mask and upper-half pass
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_upper_passes_are_numpy(dtype: type) -> None:
    rng = np.random.default_rng(4)
    labels = rng.integers(-1, 4, (90, 120)).astype(np.int32)
    heights = rng.normal(1000.0, 300.0, labels.shape).astype(dtype)
    heights[rng.random(labels.shape) < 0.01] = np.nan
    for _ in range(200):
        x0, x1 = sorted(int(v) for v in rng.integers(0, 120, 2))
        y0, y1 = sorted(int(v) for v in rng.integers(0, 90, 2))
        label = int(rng.integers(0, 4))
        box_labels, box_heights = labels[y0 : y1 + 1, x0 : x1 + 1], heights[y0 : y1 + 1, x0 : x1 + 1]
        values = box_heights[np.isfinite(box_heights)]
        # thresholds on float32 boundaries, where comparing in float64 would differ
        threshold = float(rng.choice(values)) if values.size else 1000.0
        threshold += float(rng.choice([0.0, 1e-9, -1e-9, 1e-4]))
        mask = np.empty(box_labels.shape, np.uint8)
        upper = np.empty(box_labels.shape, np.uint8)
        box = _outline.label_upper_pass(box_labels, box_heights, label, threshold, 255, mask, upper)
        inside = box_labels == label
        half = inside & (box_heights > threshold)  # numpy: a Python float is cast to the dtype
        np.testing.assert_array_equal(mask.view(bool), inside)
        np.testing.assert_array_equal(upper, half.astype(np.uint8) * 255)
        assert box == cv2.boundingRect(half.astype(np.uint8))
        upper2 = np.empty(box_labels.shape, np.uint8)
        assert _outline.mask_upper_pass(inside.view(np.uint8), box_heights, threshold, 1, upper2) == box
        np.testing.assert_array_equal(upper2.view(bool), half)


def test_upper_pass_checks_shapes() -> None:
    labels = np.zeros((5, 6), np.int32)
    heights = np.zeros((5, 6), np.float32)
    good = np.empty((5, 6), np.uint8)
    with pytest.raises(ValueError, match="shape"):
        _outline.label_upper_pass(labels, heights, 0, 0.0, 1, np.empty((5, 5), np.uint8), good)
    with pytest.raises(ValueError, match="contiguous"):
        _outline.label_upper_pass(np.zeros((5, 12), np.int32)[:, ::2], heights, 0, 0.0, 1, good, good)


# --------------------------------------------------------------------------------------------
# the whole stage on real frames
# --------------------------------------------------------------------------------------------


def plain_features(mask: np.ndarray, heights: np.ndarray, low: float, high: float, config: DetectorConfig):
    """The stage as OpenCV and numpy computed it before the kernels: the whole box's upper half
    resized by cv2 (thresholded), padded, dilated and traced by cv2; numpy's descriptors."""
    upper = upper_half(mask, heights, low, high)
    rows = np.flatnonzero(upper.any(axis=1))
    scale = 1.0
    if config.normalised_rows:
        scale = config.normalised_rows / float(rows[-1] - rows[0] + 1)
        interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        levels = upper.view(np.uint8) * np.uint8(255)
        upper = cv2.resize(levels, _resized_size(upper.shape, scale), interpolation=interpolation) >= 128
    margin = config.dilation_px + 2
    outline = _opencv_outer_contour(dilate(_pad(upper, margin), config.dilation_px), simplify=False) - margin
    features = p_type_descriptors(
        outline,
        closed=True,
        order=config.fourier_order,
        step=config.resample_step_px,
        n_segments=config.resample_points,
    )
    if config.order_weight_power:
        k = np.abs(np.r_[-config.fourier_order : 0, 1 : config.fourier_order + 1])
        features = features / np.tile(k.astype(np.float64) ** config.order_weight_power, 2)
    return features, outline


def real_frames() -> list[tuple[str, Frame]]:
    frames = [
        ("person.pcd", frame_from_pcd(FIXTURES / "person.pcd")),
        (
            "office1",
            frame_from_files(
                FIXTURES / "office1_depth_mm.png",
                FIXTURES / "office1_rgb.png",
                intrinsics=Intrinsics(525.0, 525.0, 320.0, 240.0),
            ),
        ),
    ]
    try:
        from service.datasets import data_root, depth_scenes

        frames += [(s.name, s.load()) for s in depth_scenes(data_root()) if s.name.startswith("uva:")]
    except FileNotFoundError:
        pass
    return frames


@pytest.mark.parametrize(
    "config", [DetectorConfig(), DetectorConfig.paper(), DetectorConfig(dilation_px=2, normalised_rows=20)],
    ids=["default", "paper", "small"],
)  # fmt: skip
def test_stage_is_the_plain_computation_on_real_frames(config: DetectorConfig) -> None:
    checked = 0
    frames = real_frames()
    for name, frame in frames:
        seg = segment_frame(frame, config)
        indices = [int(i) for i in seg.gated]
        boxes = [seg.box(i) for i in indices]
        stats = seg.stats
        features, masks = domains_shape_features(
            seg.labelling.labels, seg.height, boxes, stats.domain[indices],
            stats.height_min[indices], stats.height_max[indices], config,
        )  # fmt: skip
        assert features.shape == (len(indices), 4 * config.fourier_order)
        slow, slow_masks = domains_shape_features(  # int64 labels: numpy's masks, the same answers
            seg.labelling.labels.astype(np.int64), seg.height, boxes, stats.domain[indices],
            stats.height_min[indices], stats.height_max[indices], config,
        )  # fmt: skip
        assert slow.tobytes() == features.tobytes()
        assert all(np.array_equal(a, b) for a, b in zip(masks, slow_masks, strict=True))
        for row, mask, index, box in zip(features, masks, indices, boxes, strict=True):
            x0, y0, x1, y1 = box
            expected_mask = seg.labelling.labels[y0 : y1 + 1, x0 : x1 + 1] == int(stats.domain[index])
            np.testing.assert_array_equal(mask, expected_mask)
            low, high = float(stats.height_min[index]), float(stats.height_max[index])
            heights = seg.height[y0 : y1 + 1, x0 : x1 + 1]
            expected, outline = plain_features(expected_mask, heights, low, high, config)
            assert row.tobytes() == expected.tobytes(), name
            single, single_outline = domain_shape_features(expected_mask, heights, low, high, config)
            assert single.tobytes() == expected.tobytes(), name
            scale = config.normalised_rows / float(
                np.ptp(np.flatnonzero(upper_half(expected_mask, heights, low, high).any(axis=1))) + 1
            ) if config.normalised_rows else 1.0  # fmt: skip
            np.testing.assert_array_equal(single_outline, outline / scale)
            # the result contour: the kernel's border of the mask is OpenCV's
            np.testing.assert_array_equal(
                outer_contour(mask, simplify=True), _opencv_outer_contour(expected_mask, simplify=True)
            )
            checked += 1
    # the fixtures alone gate one domain (the person of person.pcd) in the default; with the UvA
    # frames of ../shared/data there are more
    assert checked >= (5 if len(frames) > 2 else 1)
