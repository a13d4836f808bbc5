"""P-type Fourier descriptors of a curve (paper §2.2, eqs 1-3; Uesaka 1984).

The curve is resampled into ``n`` segments of equal length ``delta``; each point is a complex
number ``z(j) = x(j) + i y(j)`` (eq 1); ``w(j) = (z(j+1) - z(j)) / delta`` is the unit tangent of
segment ``j`` (eq 2) and ``c(k) = (1/n) sum_j w(j) exp(-2 pi i j k / n)`` for ``k = -N .. N``
(eq 3).  The features are the real and imaginary parts of ``c(k)`` for ``k = -N..-1, 1..N``:
the paper's ``4N`` numbers.  ``c(0)``, the mean tangent, is left out to make 4N (for a closed
curve it is 0).

Because ``w`` are unit tangents, the descriptors do not change under translation or scaling
of the curve.  For a closed curve a different start point multiplies ``c(k)`` by a phase, so
``contour.outer_contour`` fixes the start point (top-most, then left-most, clockwise); the open
outline's start point is the left end of the cut.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.2, eqs 1-3: the P-type Fourier descriptors of a
       contour.
.. [2] The paper's ref. [8], Y. Uesaka, A new Fourier descriptor applicable to open curves, Trans.
       IEICE 67-A(3), 1984.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import _fourier
from .kernels import require_kernel

__all__ = ["descriptors_of_samples", "p_type_descriptors", "resample_curve"]

_KERNEL_VERSION = 1
require_kernel(_fourier, _KERNEL_VERSION)

# Speed: with n = 256 the descriptors of a closed outline of ~250 pixels cost 70 us,
# most of it numpy's per-call overhead (np.diff twice, np.vstack, the whole spectrum divided by
# n, the order indices rebuilt each call) rather than arithmetic.  The functions below make the
# same floating-point operations on the same values in the same order, so the descriptors are
# bit-identical (checked on every gated domain and silhouette of the real data), with fewer and
# cheaper calls: 39 us on that outline.  With the paper's delta = 0.1 px (n ~ 10 x the outline
# length) np.fft.fft dominates, unchanged: n = 10441 = 53 x 197 takes 1.0 ms (Bluestein), n = 4611
# = 3 x 29 x 53 0.08 ms.
#
# Speed, continued: the resampling of a pixel outline (int32, steps to one of the 8 neighbours,
# as contour.py makes them) is a compiled kernel with numpy's arithmetic (``_fourier.pyx``: 3-9 us
# where numpy took ~35 us), and eqs 1-3 after it are written for a batch of curves with one
# number of segments, so that the detector makes one FFT call per frame
# (``descriptors_of_samples``).  numpy computes every row of such a batch as it computes the row
# alone (the same loops over the same values), which ``tests/test_fourier_kernel.py`` checks bit
# for bit.


@lru_cache(maxsize=16)
def _orders(order: int) -> np.ndarray:
    """``k = -N..-1, 1..N`` (int64, read-only): the orders kept as features."""
    k = np.concatenate([np.arange(-order, 0), np.arange(1, order + 1)])
    k.setflags(write=False)
    return k


def _resample_xy(
    points: np.ndarray, *, closed: bool, step: float, n_segments: int
) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``y`` of ``resample_curve`` as two ``(n + 1,)`` arrays."""
    given = np.asarray(points)
    if given.dtype == np.int32 and given.ndim == 2 and given.shape[1] == 2:
        resampled = _fourier.resample(np.ascontiguousarray(given), closed, step, n_segments)
        if resampled is not None:  # a pixel outline (steps of at most one pixel)
            return resampled
    curve = given.astype(np.float64, copy=False)
    if curve.ndim != 2 or curve.shape[1] != 2:
        raise ValueError(f"curve must have shape (K, 2) of [x, y], got {curve.shape}")
    if given.dtype.kind not in "iub" and not np.isfinite(curve).all():  # integer pixels are finite
        raise ValueError("curve has NaN or infinite coordinates")
    if closed:
        curve = np.concatenate((curve, curve[:1]))
    d = curve[1:] - curve[:-1]  # np.diff
    seg = np.hypot(d[:, 0], d[:, 1])
    moved = seg > 0
    if not moved.all():  # repeated points: drop the zero-length segments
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


def resample_curve(points: np.ndarray, *, closed: bool, step: float = 0.1, n_segments: int = 0) -> np.ndarray:
    """Points at equal arc length along a polyline: ``(n + 1, 2)`` for ``n`` segments.

    ``n = round(length / step)`` unless ``n_segments`` > 0 is given.  For a closed curve the
    last point equals the first.
    """
    return np.stack(_resample_xy(points, closed=closed, step=step, n_segments=n_segments), axis=1)


def p_type_descriptors(
    points: np.ndarray,
    *,
    closed: bool,
    order: int = 20,
    step: float = 0.1,
    n_segments: int = 0,
) -> np.ndarray:
    """The ``4 * order`` P-type Fourier features of a curve ``(K, 2)`` of ``[x, y]`` pixels.

    Layout: ``[Re c(-N..-1), Re c(1..N), Im c(-N..-1), Im c(1..N)]`` (float64).
    """
    if order < 1:
        raise ValueError(f"order N must be >= 1, got {order}")
    x, y = _resample_xy(points, closed=closed, step=step, n_segments=n_segments)
    n = len(x) - 1
    if n <= 2 * order:
        # Fewer segments than coefficients: resample finer so every c(k) is defined.
        x, y = _resample_xy(points, closed=closed, step=step, n_segments=2 * order + 1)
    return descriptors_of_samples(x[np.newaxis], y[np.newaxis], order=order)[0]


def descriptors_of_samples(x: np.ndarray, y: np.ndarray, *, order: int) -> np.ndarray:
    """Eqs 1-3 for curves already resampled into ``n`` equal segments: ``x`` and ``y`` are
    ``(D, n + 1)`` (one curve a row, as ``resample_curve`` gives them), ``n > 2 * order``.

    Returns ``(D, 4 * order)``, each row laid out as ``p_type_descriptors``.
    """
    n = x.shape[1] - 1
    z = x + 1j * y  # eq 1
    dz = z[:, 1:] - z[:, :-1]
    delta = np.abs(dz).sum(axis=1) / n
    w = dz / delta[:, np.newaxis]  # eq 2
    # eq 3 for k = 0 .. n-1 (k < 0 wraps to n + k); only the 2N kept orders are divided by n.
    c = np.fft.fft(w, axis=1)[:, _orders(order) % n] / n
    return np.concatenate([c.real, c.imag], axis=1)
