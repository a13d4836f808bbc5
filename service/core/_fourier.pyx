# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""Compiled resampling of a pixel curve at equal arc length (paper §2.2, eq 1): the step of
``fourier.p_type_descriptors`` that numpy spends ~30 us of call overhead on for a 256-point
resampling of a few hundred pixels.

Only the loop lives here; ``service/core/fourier.py`` validates, allocates and documents.  The
arithmetic is numpy's, operation for operation, so the points are bit-identical to the numpy
expressions of ``fourier._resample_xy`` (``tests/test_fourier_kernel.py`` checks it on random
curves and on every outline of the real frames):

- segment lengths ``np.hypot``, zero-length segments dropped.  The kernel takes pixel outlines
  only, whose steps are 0, 1 or sqrt(2) long, values that every ``hypot`` gives exactly (numpy
  calls glibc's pre-2.35 ``hypot``, which is not the one a new build links to, and the two can
  differ in the last bit elsewhere); a curve with a longer step is left to numpy;
- the length ``seg.sum()``: numpy's pairwise summation (8 accumulators in blocks of up to 128,
  halves rounded down to a multiple of 8 above that);
- the arc length ``np.cumsum`` (left to right), the samples ``np.linspace(0, length, n + 1)``
  (``i * (length / n)``, the last one ``length``), and ``np.interp`` (``slope * (s - arc[j]) +
  fp[j]`` with ``slope = (fp[j+1] - fp[j]) / (arc[j+1] - arc[j])``, ``fp[j]`` where ``s`` hits
  a knot, ``fp[-1]`` at the end).

The build turns off floating-point contraction (``setup.py``), so no multiply-add is fused.
"""

from libc.math cimport rint
from libc.stdlib cimport free, malloc
from service.core._sums cimport pairwise_sum

import numpy as np

# Raised when the kernel or its output changes, so that fourier.py refuses a stale build.
KERNEL_VERSION = 1


cdef void interpolate(
    const double *s, Py_ssize_t n_samples, const double *arc, const double *fp, Py_ssize_t n_knots,
    double *out,
) noexcept nogil:
    """``np.interp(s, arc, fp)`` for increasing ``s`` within ``[arc[0], arc[-1]]``."""
    cdef Py_ssize_t i, j = 0
    cdef double value, slope
    for i in range(n_samples):
        value = s[i]
        if value > arc[n_knots - 1]:
            out[i] = fp[n_knots - 1]
            continue
        if value < arc[0]:
            out[i] = fp[0]
            continue
        while j + 1 < n_knots and arc[j + 1] <= value:
            j += 1
        if j == n_knots - 1:
            out[i] = fp[j]
        elif arc[j] == value:
            out[i] = fp[j]
        else:
            slope = (fp[j + 1] - fp[j]) / (arc[j + 1] - arc[j])
            out[i] = slope * (value - arc[j]) + fp[j]


def resample(
    const int[:, ::1] points,
    bint closed,
    double step,
    Py_ssize_t n_segments,
    x_out=None,
    y_out=None,
):
    """``fourier._resample_xy`` of an int32 ``(K, 2)`` pixel outline of ``[x, y]``: each point
    one of the eight neighbours of the one before (or the same point).

    ``n = n_segments`` when > 0, else ``max(round(length / step), 1)``.  Writes ``x`` and ``y``
    (``n + 1`` each) into ``x_out`` and ``y_out`` when they are given (they must have that
    length), else into new arrays; returns ``(x, y)``, or ``None`` when a step is longer than
    one pixel (the caller resamples that curve with numpy).  Raises ``ValueError`` when the
    curve has fewer than 3 distinct points in sequence (fewer than 2 segments of non-zero length).
    """
    cdef Py_ssize_t k = points.shape[0], n_points, n_knots = 0, i, n
    cdef double *cx
    cdef double *cy
    cdef double *seg
    cdef double *arc
    cdef double *samples
    cdef double length, d_x, d_y, sample_step
    cdef double step_length[3]
    cdef int jump_x, jump_y
    cdef bint pixel_steps = True
    cdef double[::1] x_view
    cdef double[::1] y_view
    if points.shape[1] != 2:
        raise ValueError(f"curve must have shape (K, 2) of [x, y], got ({k}, {points.shape[1]})")
    if k == 0:
        raise ValueError(f"curve of {k} points has fewer than 3 distinct points: no shape to describe")
    n_points = k + 1 if closed else k
    cx = <double *>malloc(n_points * sizeof(double))
    cy = <double *>malloc(n_points * sizeof(double))
    seg = <double *>malloc(n_points * sizeof(double))
    arc = <double *>malloc(n_points * sizeof(double))
    samples = NULL
    if cx == NULL or cy == NULL or seg == NULL or arc == NULL:
        free(cx)
        free(cy)
        free(seg)
        free(arc)
        raise MemoryError("resample: out of memory")
    try:
        with nogil:
            # the curve (closed: back to the first point) without its zero-length segments
            # np.hypot of a step of (0 or 1, 0 or 1) pixels: 0, 1 or sqrt(2), rounded
            step_length[0] = 0.0
            step_length[1] = 1.0
            step_length[2] = 1.4142135623730951
            cx[0] = <double>points[0, 0]
            cy[0] = <double>points[0, 1]
            n_knots = 1
            for i in range(1, n_points):
                jump_x = points[i % k, 0] - points[i - 1, 0]
                jump_y = points[i % k, 1] - points[i - 1, 1]
                if jump_x < -1 or jump_x > 1 or jump_y < -1 or jump_y > 1:
                    pixel_steps = False
                    break
                seg[n_knots - 1] = step_length[(jump_x != 0) + (jump_y != 0)]
                if seg[n_knots - 1] > 0:
                    cx[n_knots] = <double>points[i % k, 0]
                    cy[n_knots] = <double>points[i % k, 1]
                    n_knots += 1
            length = 0.0 + pairwise_sum(seg, n_knots - 1)
        if not pixel_steps:
            return None
        if n_knots - 1 < 2 or not length > 0:
            raise ValueError(
                f"curve of {k} points has fewer than 3 distinct points: no shape to describe"
            )
        n = n_segments if n_segments > 0 else max(<Py_ssize_t>rint(length / step), 1)
        if x_out is None:
            x_out = np.empty(n + 1)
        if y_out is None:
            y_out = np.empty(n + 1)
        x_view = x_out
        y_view = y_out
        if x_view.shape[0] != n + 1 or y_view.shape[0] != n + 1:
            raise ValueError(
                f"resample: outputs of {x_view.shape[0]} and {y_view.shape[0]} points for {n + 1}"
            )
        samples = <double *>malloc((n + 1) * sizeof(double))
        if samples == NULL:
            raise MemoryError("resample: out of memory")
        with nogil:
            arc[0] = 0.0
            arc[1] = seg[0]
            for i in range(2, n_knots):
                arc[i] = arc[i - 1] + seg[i - 1]
            sample_step = length / <double>n
            if sample_step == 0:  # numpy's linspace for a denormal step (gh-5437)
                for i in range(n + 1):
                    samples[i] = (<double>i / <double>n) * length + 0.0
            else:
                for i in range(n + 1):
                    samples[i] = <double>i * sample_step + 0.0
            samples[n] = length
            interpolate(samples, n + 1, arc, cx, n_knots, &x_view[0])
            interpolate(samples, n + 1, arc, cy, n_knots, &y_view[0])
        return x_out, y_out
    finally:
        free(cx)
        free(cy)
        free(seg)
        free(arc)
        free(samples)
