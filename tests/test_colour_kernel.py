"""The compiled table gather (``service/core/_colour.pyx``): the fuzzy colour histograms with the
lookup table are the bytes numpy's selection, ``lut_flat_index`` and ``np.take`` gave."""

from __future__ import annotations

import numpy as np
import pytest

from service.core.colour import (
    _GATHER_CHUNK,
    build_membership_lut,
    domain_colour_histogram,
    fuzzy_colour_histogram,
    lut_flat_index,
)


def numpy_histogram(pixels: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """``fuzzy_colour_histogram(pixels, lut=lut)`` as numpy computed it before the kernel."""
    k = len(pixels)
    flat = lut.reshape(-1, 13)
    index = lut_flat_index(pixels, levels=lut.shape[0])
    chunk = min(k, _GATHER_CHUNK)
    rows = np.empty((chunk, 13), dtype=lut.dtype)
    ones = np.ones(chunk, dtype=lut.dtype)
    histogram = np.zeros(13)
    for start in range(0, k, chunk):
        n = min(chunk, k - start)
        np.take(flat, index[start : start + n], axis=0, out=rows[:n])
        histogram += ones[:n] @ rows[:n]
    return histogram / k


@pytest.fixture(scope="module")
def luts() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    small = build_membership_lut(levels=16)
    odd = rng.random((12, 12, 12, 13)).astype(np.float32)  # not a power of two: c * 12 // 256
    return {"16": small, "odd": odd, "float64": small.astype(np.float64), "float16": small.astype(np.float16)}


@pytest.mark.parametrize("name", ["16", "odd", "float64", "float16"])
def test_histograms_are_the_numpy_bytes(luts: dict[str, np.ndarray], name: str) -> None:
    lut = luts[name]
    rng = np.random.default_rng(1)
    for size in (1, 7, 13, 8191, 8192, 8193, 20000):
        pixels = rng.integers(0, 256, (size, 3)).astype(np.uint8)
        assert fuzzy_colour_histogram(pixels, lut=lut).tobytes() == numpy_histogram(pixels, lut).tobytes()


@pytest.mark.parametrize("name", ["16", "odd", "float64"])
def test_domain_histogram_reads_the_frame_in_place(luts: dict[str, np.ndarray], name: str) -> None:
    lut = luts[name]
    rng = np.random.default_rng(2)
    colour = rng.integers(0, 256, (240, 320, 3)).astype(np.uint8)
    for _ in range(30):
        x0, x1 = sorted(int(v) for v in rng.integers(0, 320, 2))
        y0, y1 = sorted(int(v) for v in rng.integers(0, 240, 2))
        mask = rng.random((y1 - y0 + 1, x1 - x0 + 1)) < rng.uniform(0.01, 1.0)
        if not mask.any():
            mask[0, 0] = True
        expected = numpy_histogram(colour[y0 : y1 + 1, x0 : x1 + 1][mask], lut)
        got = domain_colour_histogram(colour, (x0, y0, x1, y1), mask, lut=lut)
        assert got.tobytes() == expected.tobytes()
    # a mask of more than one chunk
    mask = np.ones((200, 300), bool)
    mask[::3] = False
    expected = numpy_histogram(colour[10:210, 5:305][mask], lut)
    assert domain_colour_histogram(colour, (5, 10, 304, 209), mask, lut=lut).tobytes() == expected.tobytes()


def test_domain_histogram_without_table_and_errors(luts: dict[str, np.ndarray]) -> None:
    colour = np.random.default_rng(3).integers(0, 256, (20, 30, 3)).astype(np.uint8)
    mask = np.zeros((5, 6), bool)
    mask[1:4, 2:5] = True
    exact = fuzzy_colour_histogram(colour[2:7, 3:9][mask])
    assert domain_colour_histogram(colour, (3, 2, 8, 6), mask).tobytes() == exact.tobytes()
    with pytest.raises(ValueError, match="no pixels"):
        domain_colour_histogram(colour, (3, 2, 8, 6), np.zeros((5, 6), bool), lut=luts["16"])
    with pytest.raises(ValueError, match="box"):
        domain_colour_histogram(colour, (3, 2, 8, 6), np.ones((4, 6), bool), lut=luts["16"])
