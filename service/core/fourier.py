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
"""

from __future__ import annotations

import numpy as np

__all__ = ["p_type_descriptors", "resample_curve"]


def resample_curve(points: np.ndarray, *, closed: bool, step: float = 0.1, n_segments: int = 0) -> np.ndarray:
    """Points at equal arc length along a polyline: ``(n + 1, 2)`` for ``n`` segments.

    ``n = round(length / step)`` unless ``n_segments`` > 0 is given.  For a closed curve the
    last point equals the first.
    """
    curve = np.asarray(points, dtype=np.float64)
    if curve.ndim != 2 or curve.shape[1] != 2:
        raise ValueError(f"curve must have shape (K, 2) of [x, y], got {curve.shape}")
    if not np.isfinite(curve).all():
        raise ValueError("curve has NaN or infinite coordinates")
    if closed:
        curve = np.vstack([curve, curve[:1]])
    seg = np.hypot(*np.diff(curve, axis=0).T)
    curve, seg = np.vstack([curve[:1], curve[1:][seg > 0]]), seg[seg > 0]
    length = float(seg.sum())
    if len(seg) < 2 or length <= 0:
        raise ValueError(
            f"curve of {len(points)} points has fewer than 3 distinct points: no shape to describe"
        )
    n = n_segments if n_segments > 0 else max(round(length / step), 1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, length, n + 1)
    return np.stack([np.interp(s, arc, curve[:, 0]), np.interp(s, arc, curve[:, 1])], axis=1)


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
    resampled = resample_curve(points, closed=closed, step=step, n_segments=n_segments)
    z = resampled[:, 0] + 1j * resampled[:, 1]  # eq 1
    n = len(z) - 1
    if n <= 2 * order:
        # Fewer segments than coefficients: resample finer so every c(k) is defined.
        resampled = resample_curve(points, closed=closed, n_segments=2 * order + 1)
        z = resampled[:, 0] + 1j * resampled[:, 1]
        n = len(z) - 1
    delta = float(np.sum(np.abs(np.diff(z)))) / n
    w = np.diff(z) / delta  # eq 2
    spectrum = np.fft.fft(w) / n  # eq 3 for k = 0 .. n-1; k < 0 wraps to n + k
    k = np.concatenate([np.arange(-order, 0), np.arange(1, order + 1)])
    c = spectrum[k % n]
    return np.concatenate([c.real, c.imag])
