"""Tests of ``service.core.colour``: CIEDE2000 against Sharma 2005, memberships (eq 8), the LUT."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from service.core import colour
from service.core.colour import (
    CATEGORICAL_COLOUR_NAMES,
    CATEGORICAL_LAB,
    CATEGORICAL_RGB,
    build_membership_lut,
    ciede2000,
    colour_memberships,
    fuzzy_colour_histogram,
    lut_flat_index,
    srgb_to_lab,
)

# Bounds on max per-bin |LUT histogram - exact histogram| for the default 64-level table, from the
# measurement recorded beside ``DEFAULT_LUT_LEVELS``: random 1000-pixel domains 0.0005 (bound with
# margin 0.002), PennFudan person masks 0.0074 (bound 0.01).
LUT_BOUND_RANDOM = 0.002
LUT_BOUND_CLOTHING = 0.01

# Sharma, Wu & Dalal (2005), Color Res. Appl. 30(1):21-30, Table 1: the 34 CIEDE2000 test pairs,
# copied from /work/shared/data/ciede2000_sharma2005/sharma2005_ciede2000_pairs.csv (itself parsed
# from colour-science's colour/difference/tests/test_delta_e.py at commit 0177be6a).
# pair, L1, a1, b1, L2, a2, b2, dE00
SHARMA_2005 = np.array(
    [
        [1, 50.0000, 2.6772, -79.7751, 50.0000, 0.0000, -82.7485, 2.0425],
        [2, 50.0000, 3.1571, -77.2803, 50.0000, 0.0000, -82.7485, 2.8615],
        [3, 50.0000, 2.8361, -74.0200, 50.0000, 0.0000, -82.7485, 3.4412],
        [4, 50.0000, -1.3802, -84.2814, 50.0000, 0.0000, -82.7485, 1.0000],
        [5, 50.0000, -1.1848, -84.8006, 50.0000, 0.0000, -82.7485, 1.0000],
        [6, 50.0000, -0.9009, -85.5211, 50.0000, 0.0000, -82.7485, 1.0000],
        [7, 50.0000, 0.0000, 0.0000, 50.0000, -1.0000, 2.0000, 2.3669],
        [8, 50.0000, -1.0000, 2.0000, 50.0000, 0.0000, 0.0000, 2.3669],
        [9, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0009, 7.1792],
        [10, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0010, 7.1792],
        [11, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0011, 7.2195],
        [12, 50.0000, 2.4900, -0.0010, 50.0000, -2.4900, 0.0012, 7.2195],
        [13, 50.0000, -0.0010, 2.4900, 50.0000, 0.0009, -2.4900, 4.8045],
        [14, 50.0000, -0.0010, 2.4900, 50.0000, 0.0010, -2.4900, 4.8045],
        [15, 50.0000, -0.0010, 2.4900, 50.0000, 0.0011, -2.4900, 4.7461],
        [16, 50.0000, 2.5000, 0.0000, 50.0000, 0.0000, -2.5000, 4.3065],
        [17, 50.0000, 2.5000, 0.0000, 73.0000, 25.0000, -18.0000, 27.1492],
        [18, 50.0000, 2.5000, 0.0000, 61.0000, -5.0000, 29.0000, 22.8977],
        [19, 50.0000, 2.5000, 0.0000, 56.0000, -27.0000, -3.0000, 31.9030],
        [20, 50.0000, 2.5000, 0.0000, 58.0000, 24.0000, 15.0000, 19.4535],
        [21, 50.0000, 2.5000, 0.0000, 50.0000, 3.1736, 0.5854, 1.0000],
        [22, 50.0000, 2.5000, 0.0000, 50.0000, 3.2972, 0.0000, 1.0000],
        [23, 50.0000, 2.5000, 0.0000, 50.0000, 1.8634, 0.5757, 1.0000],
        [24, 50.0000, 2.5000, 0.0000, 50.0000, 3.2592, 0.3350, 1.0000],
        [25, 60.2574, -34.0099, 36.2677, 60.4626, -34.1751, 39.4387, 1.2644],
        [26, 63.0109, -31.0961, -5.8663, 62.8187, -29.7946, -4.0864, 1.2630],
        [27, 61.2901, 3.7196, -5.3901, 61.4292, 2.2480, -4.9620, 1.8731],
        [28, 35.0831, -44.1164, 3.7933, 35.0232, -40.0716, 1.5901, 1.8645],
        [29, 22.7233, 20.0904, -46.6940, 23.0331, 14.9730, -42.5619, 2.0373],
        [30, 36.4612, 47.8580, 18.3852, 36.2715, 50.5065, 21.2231, 1.4146],
        [31, 90.8027, -2.0831, 1.4410, 91.1528, -1.6435, 0.0447, 1.4441],
        [32, 90.9257, -0.5406, -0.9208, 88.6381, -0.8985, -0.7239, 1.5381],
        [33, 6.7747, -0.2908, -2.4247, 5.8714, -0.0985, -2.2286, 0.6377],
        [34, 2.0776, 0.0795, -1.1350, 0.9033, -0.0636, -0.5514, 0.9082],
    ]
)
LAB_1 = SHARMA_2005[:, 1:4]
LAB_2 = SHARMA_2005[:, 4:7]
DELTA_E00 = SHARMA_2005[:, 7]
PAIR_14 = 13  # row index

uint8_colours = arrays(np.uint8, st.tuples(st.integers(1, 64), st.just(3)))


@pytest.fixture(scope="module")
def lut() -> np.ndarray:
    return build_membership_lut()


# ---------------------------------------------------------------------------------------------
# CIEDE2000
# ---------------------------------------------------------------------------------------------


def test_ciede2000_sharma_2005_pairs() -> None:
    delta_E = ciede2000(LAB_1, LAB_2)
    others = np.arange(len(DELTA_E00)) != PAIR_14
    np.testing.assert_allclose(delta_E[others], DELTA_E00[others], atol=1e-4, rtol=0)
    # Pair 14 has a hue difference of exactly 180 degrees: the mean-hue branch (Sharma eq 14) is
    # decided by the last ulp of arctan2, which differs between libms (colour-science dropped this
    # pair from its test for that reason).  Either side of the discontinuity is accepted.
    assert min(abs(delta_E[PAIR_14] - 4.8045), abs(delta_E[PAIR_14] - 4.7461)) < 1e-4


def test_ciede2000_is_symmetric() -> None:
    np.testing.assert_allclose(ciede2000(LAB_1, LAB_2), ciede2000(LAB_2, LAB_1), atol=1e-12, rtol=0)


def test_ciede2000_of_identical_colours_is_zero() -> None:
    np.testing.assert_array_equal(ciede2000(LAB_1, LAB_1), np.zeros(len(LAB_1)))


def test_ciede2000_n_dimensional() -> None:
    delta_E = ciede2000(LAB_1, LAB_2)
    np.testing.assert_allclose(ciede2000(LAB_1[0], LAB_2[0]), delta_E[0])
    shape = (2, 17, 3)
    np.testing.assert_allclose(ciede2000(LAB_1.reshape(shape), LAB_2.reshape(shape)), delta_E.reshape(2, 17))
    shape = (2, 1, 17, 3)
    np.testing.assert_allclose(
        ciede2000(LAB_1.reshape(shape), LAB_2.reshape(shape)), delta_E.reshape(2, 1, 17)
    )


def test_ciede2000_broadcasts_against_the_categorical_colours() -> None:
    d = ciede2000(LAB_1[:, np.newaxis, :], CATEGORICAL_LAB)
    assert d.shape == (34, 13)
    np.testing.assert_allclose(d[5, 7], ciede2000(LAB_1[5], CATEGORICAL_LAB[7]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_ciede2000_rejects_non_finite(bad: float) -> None:
    lab = LAB_1.copy()
    lab[3, 1] = bad
    with pytest.raises(ValueError, match="NaN" if np.isnan(bad) else "finite"):
        ciede2000(lab, LAB_2)
    with pytest.raises(ValueError, match="lab2"):
        ciede2000(LAB_2, lab)


def test_ciede2000_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\).*\(34, 2\)"):
        ciede2000(LAB_1[:, :2], LAB_2)
    with pytest.raises(ValueError, match="broadcastable"):
        ciede2000(LAB_1, LAB_2[:5])
    with pytest.raises(ValueError, match="dtype"):
        ciede2000(LAB_1.astype(complex), LAB_2)


# ---------------------------------------------------------------------------------------------
# sRGB -> L*a*b*
# ---------------------------------------------------------------------------------------------


def test_srgb_to_lab_reference_values() -> None:
    lab = srgb_to_lab(np.array([[255, 255, 255], [0, 0, 0], [128, 128, 128], [255, 0, 0]], np.uint8))
    np.testing.assert_allclose(lab[0], [100.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(lab[1], [0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(lab[2], [53.585, 0.0, 0.0], atol=1e-3)
    # sRGB red under D65 (colour-science / Lindbloom: 53.24, 80.09, 67.20), within white-point rounding.
    np.testing.assert_allclose(lab[3], [53.24, 80.09, 67.20], atol=0.05)


def test_srgb_to_lab_n_dimensional() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (24, 3), dtype=np.uint8)
    lab = srgb_to_lab(rgb)
    np.testing.assert_allclose(srgb_to_lab(rgb.reshape(2, 3, 4, 3)), lab.reshape(2, 3, 4, 3))
    np.testing.assert_allclose(srgb_to_lab(rgb[0]), lab[0])


def test_srgb_to_lab_rejects_wrong_input() -> None:
    with pytest.raises(ValueError, match=r"uint8.*float64"):
        srgb_to_lab(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\).*\(4, 4\)"):
        srgb_to_lab(np.zeros((4, 4), np.uint8))


# ---------------------------------------------------------------------------------------------
# Categorical colours and memberships (eq 8)
# ---------------------------------------------------------------------------------------------


def test_categorical_colours() -> None:
    assert CATEGORICAL_COLOUR_NAMES == (
        "red", "pink", "orange", "yellow", "green", "blue", "purple",
        "brown", "white", "gray", "black", "cyan", "beige",
    )  # fmt: skip
    assert CATEGORICAL_RGB.shape == (13, 3) and CATEGORICAL_RGB.dtype == np.uint8
    named = dict(zip(CATEGORICAL_COLOUR_NAMES, CATEGORICAL_RGB.tolist(), strict=True))
    # The two values the paper's text quotes (§4.1).
    assert named["green"] == [0, 128, 0]
    assert named["gray"] == [128, 128, 128]
    assert named["beige"] == [245, 245, 220]
    np.testing.assert_allclose(CATEGORICAL_LAB, srgb_to_lab(CATEGORICAL_RGB))


@settings(max_examples=200, deadline=None)
@given(uint8_colours)
def test_memberships_are_in_unit_interval_and_sum_to_one(rgb: np.ndarray) -> None:
    mu = colour_memberships(rgb)
    assert mu.shape == (*rgb.shape[:-1], 13)
    assert np.all(mu >= 0.0) and np.all(mu <= 1.0)
    np.testing.assert_allclose(mu.sum(axis=-1), 1.0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(uint8_colours, st.floats(1.1, 4.0))
def test_nearest_colour_gets_the_largest_membership(rgb: np.ndarray, m: float) -> None:
    mu = colour_memberships(rgb, m=m)
    d = ciede2000(srgb_to_lab(rgb)[:, np.newaxis, :], CATEGORICAL_LAB)
    nearest = np.argmin(d, axis=-1)
    np.testing.assert_array_equal(mu[np.arange(len(rgb)), nearest], mu.max(axis=-1))
    # And the order of memberships is the reverse order of distances.
    assert np.all(np.diff(np.take_along_axis(mu, np.argsort(d, axis=-1), axis=-1), axis=-1) <= 1e-15)


def test_each_categorical_colour_maps_to_itself() -> None:
    mu = colour_memberships(CATEGORICAL_RGB)
    assert not np.isnan(mu).any()
    np.testing.assert_array_equal(mu, np.eye(13))


def test_memberships_n_dimensional_and_m() -> None:
    rgb = np.random.default_rng(1).integers(0, 256, (12, 3), dtype=np.uint8)
    mu = colour_memberships(rgb)
    np.testing.assert_allclose(colour_memberships(rgb.reshape(3, 4, 3)), mu.reshape(3, 4, 13))
    # Larger m is fuzzier: the largest membership decreases towards 1/13.
    assert np.all(colour_memberships(rgb, m=4.0).max(-1) < mu.max(-1))
    with pytest.raises(ValueError, match="> 1"):
        colour_memberships(rgb, m=1.0)


def test_paper_clothes_pixel() -> None:
    # §4.1's clothes pixel: with sRGB/D65/CSS colours gray, cyan and green are a near tie (see the
    # module docstring for why the paper reports green or cyan).
    d = ciede2000(srgb_to_lab(np.array([75, 162, 143], np.uint8)), CATEGORICAL_LAB)
    named = dict(zip(CATEGORICAL_COLOUR_NAMES, d, strict=True))
    assert named["gray"] == pytest.approx(23.05, abs=0.01)
    assert named["cyan"] == pytest.approx(24.32, abs=0.01)
    assert named["green"] == pytest.approx(24.88, abs=0.01)


# ---------------------------------------------------------------------------------------------
# Histogram and LUT
# ---------------------------------------------------------------------------------------------


def test_histogram_is_mean_membership() -> None:
    pixels = np.random.default_rng(2).integers(0, 256, (500, 3), dtype=np.uint8)
    h = fuzzy_colour_histogram(pixels)
    assert h.shape == (13,)
    np.testing.assert_allclose(h, colour_memberships(pixels).mean(axis=0))
    assert h.sum() == pytest.approx(1.0)


def test_histogram_rejects_empty_and_bad_input(lut: np.ndarray) -> None:
    empty = np.zeros((0, 3), np.uint8)
    with pytest.raises(ValueError, match="no pixels"):
        fuzzy_colour_histogram(empty)
    with pytest.raises(ValueError, match="no pixels"):
        fuzzy_colour_histogram(empty, lut=lut)
    with pytest.raises(ValueError, match=r"\(K, 3\).*\(2, 5, 3\)"):
        fuzzy_colour_histogram(np.zeros((2, 5, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        fuzzy_colour_histogram(np.zeros((5, 3), np.int64))
    with pytest.raises(ValueError, match="lut"):
        fuzzy_colour_histogram(np.zeros((5, 3), np.uint8), lut=lut[..., :12])


def test_lut_shape_and_centres(lut: np.ndarray) -> None:
    levels = colour.DEFAULT_LUT_LEVELS
    assert lut.shape == (levels, levels, levels, 13) and lut.dtype == np.float32
    np.testing.assert_allclose(lut.sum(axis=-1), 1.0, atol=1e-5)
    small = build_membership_lut(4)
    assert small.shape == (4, 4, 4, 13)
    # Cell (1, 2, 3) of a 4-level table spans 64..127, 128..191, 192..255: centre 95.5, 159.5, 223.5.
    centre = np.array([95.5, 159.5, 223.5]) / 255.0
    expected = colour._lab_memberships(colour._srgb01_to_lab(centre), 2.0)
    np.testing.assert_allclose(small[1, 2, 3], expected, rtol=1e-6)
    with pytest.raises(ValueError, match="levels"):
        build_membership_lut(0)


@pytest.mark.parametrize("levels", [64, 48, 256])
def test_lut_flat_index(levels: int) -> None:
    rgb = np.array([[0, 0, 0], [255, 255, 255], [3, 4, 250], [128, 7, 64]], np.uint8)
    cell = rgb.astype(int) * levels // 256
    expected = (cell[:, 0] * levels + cell[:, 1]) * levels + cell[:, 2]
    np.testing.assert_array_equal(lut_flat_index(rgb, levels=levels), expected)


def test_lut_histogram_matches_exact_on_random_pixels(lut: np.ndarray) -> None:
    rng = np.random.default_rng(3)
    for size in (1000, 20000):
        pixels = rng.integers(0, 256, (size, 3), dtype=np.uint8)
        error = np.abs(fuzzy_colour_histogram(pixels, lut=lut) - fuzzy_colour_histogram(pixels)).max()
        assert error < LUT_BOUND_RANDOM


@pytest.mark.shared_data
def test_lut_histogram_matches_exact_on_clothing(data_root: Path, lut: np.ndarray) -> None:
    cv2 = pytest.importorskip("cv2")
    root = data_root / "pennfudanped"
    images = sorted((root / "PNGImages").glob("*.png"))[::17]
    assert images, f"no images under {root}"
    for image_path in images:
        image = cv2.imread(str(image_path))[..., ::-1]
        mask = cv2.imread(str(root / "PedMasks" / f"{image_path.stem}_mask.png"), cv2.IMREAD_UNCHANGED)
        for k in np.unique(mask[mask > 0]):
            pixels = np.ascontiguousarray(image[mask == k])
            exact = fuzzy_colour_histogram(pixels)
            approx = fuzzy_colour_histogram(pixels, lut=lut)
            assert np.abs(approx - exact).max() < LUT_BOUND_CLOTHING, image_path.name
