"""The compiled resampling (``service/core/_fourier.pyx``) gives numpy's bytes, and eqs 1-3 on a
batch of curves give every row what they give the curve alone."""

from __future__ import annotations

import numpy as np
import pytest

from service.core import _fourier
from service.core.contour import outer_contour
from service.core.fourier import descriptors_of_samples, p_type_descriptors, resample_curve


def numpy_resample(points: np.ndarray, *, closed: bool, step: float, n_segments: int):
    """``fourier._resample_xy`` in numpy, as it was before the kernel."""
    curve = np.asarray(points).astype(np.float64)
    if closed:
        curve = np.concatenate((curve, curve[:1]))
    d = curve[1:] - curve[:-1]
    seg = np.hypot(d[:, 0], d[:, 1])
    moved = seg > 0
    if not moved.all():
        curve, seg = np.concatenate((curve[:1], curve[1:][moved])), seg[moved]
    length = float(seg.sum())
    if len(seg) < 2 or length <= 0:
        raise ValueError(
            f"curve of {len(points)} points has fewer than 3 distinct points: no shape to describe"
        )
    n = n_segments if n_segments > 0 else max(round(length / step), 1)
    arc = np.empty(len(seg) + 1)
    arc[0] = 0.0
    np.cumsum(seg, out=arc[1:])
    s = np.linspace(0.0, length, n + 1)
    return np.interp(s, arc, curve[:, 0]), np.interp(s, arc, curve[:, 1])


def random_curves(rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """Pixel outlines (unit steps), random walks with repeated points, and scattered points."""
    curves = []
    for case in range(count):
        k = int(rng.integers(1, 600))
        if case % 3 == 0:
            curve = np.cumsum(rng.integers(-1, 2, (k, 2)), axis=0)
        elif case % 3 == 1:  # (short: the resampling at 0.1 px makes 10 points a pixel of length)
            curve = rng.integers(-40, 200, (int(rng.integers(1, 40)), 2))
            curve[rng.random(len(curve)) < 0.1] = curve[0]
        else:
            mask = rng.random((int(rng.integers(3, 60)), int(rng.integers(3, 60)))) < 0.7
            curve = outer_contour(mask) if mask.any() else np.zeros((1, 2))
        curves.append(np.ascontiguousarray(curve, dtype=np.int32))
    return curves


@pytest.mark.parametrize("closed", [True, False])
def test_resample_is_numpy_bit_for_bit(closed: bool) -> None:
    rng = np.random.default_rng(21)
    compared = 0
    for curve in random_curves(rng, 900):
        for step, n_segments in ((0.1, 0), (0.1, 256), (0.37, 0), (2.5, 0), (1.0, 41)):
            try:
                expected = numpy_resample(curve, closed=closed, step=step, n_segments=n_segments)
            except ValueError as error:
                try:
                    outcome = _fourier.resample(curve, closed, step, n_segments)
                except ValueError as raised:
                    assert str(raised) == str(error)
                else:
                    assert outcome is None  # a curve numpy rejects and the kernel hands back
                continue
            resampled = _fourier.resample(curve, closed, step, n_segments)
            steps = np.abs(np.diff(np.concatenate([curve, curve[:1]]) if closed else curve, axis=0))
            if (steps > 1).any():  # not a pixel outline: the caller uses numpy
                assert resampled is None
                continue
            assert resampled is not None
            x, y = resampled
            assert x.tobytes() == expected[0].tobytes() and y.tobytes() == expected[1].tobytes()
            compared += 1
    assert compared > 1500


def test_resample_writes_into_given_rows() -> None:
    curve = outer_contour(np.pad(np.ones((20, 30), bool), 2))
    assert _fourier.resample(np.ascontiguousarray(curve[::3]), True, 0.1, 256) is None  # 3-pixel steps
    samples = np.zeros((2, 3, 257))
    _fourier.resample(curve, True, 0.1, 256, samples[0, 1], samples[1, 1])
    expected = resample_curve(curve.astype(np.float64), closed=True, n_segments=256)  # numpy path
    np.testing.assert_array_equal(samples[:, 1].T, expected)
    assert not samples[:, [0, 2]].any()
    with pytest.raises(ValueError, match="outputs"):
        _fourier.resample(curve, True, 0.1, 255, samples[0, 1], samples[1, 1])


def test_batch_rows_are_the_single_curve() -> None:
    # numpy's complex absolute value, pairwise sum, division and FFT compute each row of a
    # (D, n + 1) batch as they compute the row alone.
    rng = np.random.default_rng(22)
    curves = [c for c in random_curves(rng, 200) if len(np.unique(c, axis=0)) >= 3]
    for n in (256, 64, 41):
        rows = []
        for curve in curves:
            try:
                resampled = _fourier.resample(curve, True, 0.1, n)
            except ValueError:
                continue
            if resampled is not None:
                rows.append(resampled)
        x = np.array([r[0] for r in rows])
        y = np.array([r[1] for r in rows])
        batch = descriptors_of_samples(x, y, order=20)
        for i, (xi, yi) in enumerate(rows):
            z = xi + 1j * yi
            dz = z[1:] - z[:-1]
            delta = float(np.sum(np.abs(dz))) / n
            c = np.fft.fft(dz / delta)[np.r_[-20:0, 1:21] % n] / n
            assert batch[i].tobytes() == np.concatenate([c.real, c.imag]).tobytes()


def test_p_type_descriptors_of_int32_and_float_curves_agree() -> None:
    # The kernel takes int32 outlines, numpy every other curve: the same numbers either way.
    curve = outer_contour(np.pad(np.ones((15, 9), bool), 1))
    for closed in (True, False):
        for kwargs in ({"n_segments": 256}, {"step": 0.1}):
            assert (
                p_type_descriptors(curve, closed=closed, **kwargs).tobytes()  # type: ignore[arg-type]
                == p_type_descriptors(curve.astype(np.float64), closed=closed, **kwargs).tobytes()  # type: ignore[arg-type]
            )
