# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""Compiled loops of the floor fit (``floor_fit.py``): the sampled grid, the seeds, the
hypotheses and the bounds, the preemptive scores, the selections of the least-squares passes
and the measures of a plane.

Only the loops live here; ``floor_fit.py`` keeps the method, the decisions and every product
of a matrix (``@``: numpy calls BLAS there, whose order of the sums and use of fused
multiply-adds depend on the CPU, so those stay numpy's).  Everything in this file is
elementwise float32 arithmetic in numpy's order and rounding (the build turns floating-point
contraction off), comparisons against the thresholds rounded to float32 as numpy compares a
float32 array with a Python float, integer counts, selections and stable orders: the results
are those of the numpy expressions beside each loop, to the bit
(``tests/test_floor_kernel.py``).  Measured on the bench frames, the numpy version's 5-6 ms of
``_score`` per 1000 hypotheses x voters and its ``compress`` calls (11 us for 4800 grid
points) were most of the fit's time.
"""

from libc.math cimport floorf, sqrtf
from libc.stdlib cimport calloc, free, malloc
from libc.string cimport memcpy
from service.core._sums cimport pairwise_sum

import numpy as np

# Raised when the kernels or their outputs change, so that floor_fit.py refuses a stale build.
KERNEL_VERSION = 1


# The compress loops below write every element where the next kept one goes and step on only
# when it is kept (no branch on the mask, which is random: branching cost ~2 ns a point), so
# they write at most one element past a row of their output, which the next row overwrites
# or a spare element at the end of the buffer takes.  ``rows_of`` is the ``(rows, count)``
# array over such a buffer.


cdef object rows_of(object flat, Py_ssize_t rows, Py_ssize_t count):
    return flat[: rows * count].reshape(rows, count)


cdef inline Py_ssize_t count_set(const unsigned char *mask, Py_ssize_t n) noexcept nogil:
    cdef Py_ssize_t j, count = 0
    for j in range(n):
        count += mask[j] != 0
    return count


cdef object take_columns(const float *scratch, Py_ssize_t capacity, Py_ssize_t count):
    """A new ``(3, count)`` float32 array from the first ``count`` entries of the three rows
    of ``scratch`` (rows ``capacity`` apart)."""
    out = np.empty((3, count), dtype=np.float32)
    cdef float[:, ::1] view = out
    if count:
        memcpy(&view[0, 0], scratch, count * sizeof(float))
        memcpy(&view[1, 0], scratch + capacity, count * sizeof(float))
        memcpy(&view[2, 0], scratch + 2 * capacity, count * sizeof(float))
    return out


def sample(
    const unsigned short[:, :] raw, const float[::1] kx, const float[::1] ky, int max_depth_mm,
    const unsigned char[::1] below_centre, float[:, ::1] xyz, unsigned char[::1] valid,
    unsigned char[::1] down,
):
    """The grid's points in metres and which have a reading: ``z = raw * float32(0.001)``,
    ``x = kx z``, ``y = ky z`` (``xyz`` ``(3, h * w)``, row-major over the grid), ``valid =
    (raw > 0) & (raw <= max_depth_mm)`` and ``down = valid & below_centre``; returns
    ``(n_valid, xyz.compress(valid, axis=1), xyz.compress(down, axis=1))``."""
    cdef Py_ssize_t h = raw.shape[0], w = raw.shape[1], n = h * w, r, c, k, n_valid = 0, n_down = 0
    cdef float x, y, z, scale = 0.001
    cdef unsigned short value
    cdef unsigned char ok, low
    if kx.shape[0] != w or ky.shape[0] != h:
        raise ValueError(f"kx, ky: {kx.shape[0]}, {ky.shape[0]} entries, expected {w}, {h}")
    if xyz.shape[0] != 3 or xyz.shape[1] != n or valid.shape[0] != n or down.shape[0] != n:
        raise ValueError(f"xyz, valid, down: expected (3, {n}), ({n},), ({n},)")
    if below_centre.shape[0] != n:
        raise ValueError(f"below_centre: expected {n} entries")
    # the compressed copies, written without a branch (the next slot is always written, and
    # taken when the point is kept), then copied to arrays of their size
    cdef float *scratch = <float *>malloc(6 * (n + 1) * sizeof(float))
    if scratch == NULL:
        raise MemoryError()
    cdef float *kept = scratch
    cdef float *low_kept = scratch + 3 * (n + 1)
    with nogil:
        for r in range(h):
            for c in range(w):
                k = r * w + c
                value = raw[r, c]
                z = <float>value * scale
                x = kx[c] * z
                y = ky[r] * z
                xyz[0, k], xyz[1, k], xyz[2, k] = x, y, z
                ok = (value > 0) & (value <= max_depth_mm)
                low = ok & (below_centre[k] != 0)
                valid[k], down[k] = ok, low
                kept[n_valid], kept[n + 1 + n_valid], kept[2 * (n + 1) + n_valid] = x, y, z
                low_kept[n_down], low_kept[n + 1 + n_down], low_kept[2 * (n + 1) + n_down] = x, y, z
                n_valid += ok
                n_down += low
    try:
        return int(n_valid), take_columns(kept, n + 1, n_valid), take_columns(low_kept, n + 1, n_down)
    finally:
        free(scratch)


def compress(const float[:, ::1] xyz, const unsigned char[::1] mask):
    """``xyz.compress(mask, axis=1)``: the columns where ``mask`` is set, a new float32 array."""
    cdef Py_ssize_t rows = xyz.shape[0], n = xyz.shape[1], count = 0, j, k, i
    if mask.shape[0] != n:
        raise ValueError(f"mask: {mask.shape[0]} entries, expected {n}")
    if n == 0:
        return np.empty((rows, 0), dtype=np.float32)
    count = count_set(&mask[0], n)
    flat = np.empty(rows * count + 1, dtype=np.float32)
    cdef float[::1] target = flat
    cdef float *t0
    cdef float *t1
    cdef float *t2
    with nogil:
        if rows == 3:  # the grid's points: one pass, three stores
            t0, t1, t2 = &target[0], &target[count], &target[2 * count]
            k = 0
            for j in range(n):
                t0[k] = xyz[0, j]
                t1[k] = xyz[1, j]
                t2[k] = xyz[2, j]
                k += mask[j] != 0
                if k == count:  # t0[count] is t1[0]: no write past the last kept point
                    break
        else:
            for i in range(rows):
                k = i * count
                for j in range(n):
                    target[k] = xyz[i, j]
                    k += mask[j] != 0
    return rows_of(flat, rows, count)


cdef void span_of(const unsigned char *voters, Py_ssize_t rows, Py_ssize_t cols,
                  Py_ssize_t *first, Py_ssize_t *last) noexcept nogil:
    cdef Py_ssize_t low = -1, high = -1, j
    for j in range((rows - 1) * cols):
        if voters[j]:
            if low < 0:
                low = j
            high = j
    if low < 0:
        first[0], last[0] = 0, 0
    else:
        first[0], last[0] = (low // cols) * cols, (high // cols + 1) * cols


def seed_span(const unsigned char[::1] voters, Py_ssize_t rows, Py_ssize_t cols):
    """``(first, last)``: the grid indices ``first_row * cols`` and ``(last_row + 1) * cols`` of
    the first and last of the grid's rows but its last that hold a voter; ``(0, 0)`` when none
    does."""
    cdef Py_ssize_t first, last
    if voters.shape[0] != rows * cols or rows < 1:
        raise ValueError(f"voters: {voters.shape[0]} entries, expected {rows * cols}")
    span_of(&voters[0], rows, cols, &first, &last)
    return int(first), int(last)


def seeds(
    const float[:, ::1] xyz, const unsigned char[::1] valid, const unsigned char[::1] voters,
    Py_ssize_t cols, Py_ssize_t first, Py_ssize_t last, float sin2, object along,
    unsigned char[::1] out,
):
    """``floor_fit._seeds`` between grid indices ``first`` and ``last`` (those of
    :func:`seed_span` when ``first`` < 0; ``out`` zero elsewhere): a voter whose step to the point one grid row below (valid) satisfies
    ``along^2 <= sin2 (dx^2 + dy^2 + dz^2)``.  ``along`` is the cone axis times the steps, as
    numpy's ``@`` gives it, or None for the axis (0, -1, 0), whose product is ``-dy`` exactly
    (its other terms are zeros) under any order of the sum."""
    cdef Py_ssize_t n = xyz.shape[1], j, k
    cdef const float[::1] along_view
    cdef bint has_along = along is not None
    cdef float dx, dy, dz, a
    if valid.shape[0] != n or voters.shape[0] != n or out.shape[0] != n:
        raise ValueError("valid, voters, out: expected one entry per grid point")
    if first < 0 and n:  # the span of seed_span
        span_of(&voters[0], n // cols, cols, &first, &last)
    if not (0 <= first <= last and last + cols <= n):
        raise ValueError(f"span {first}..{last} does not fit the grid")
    if has_along:
        along_view = along
        if along_view.shape[0] != last - first:
            raise ValueError(f"along: {along_view.shape[0]} entries, expected {last - first}")
    with nogil:
        for j in range(n):
            out[j] = 0
        for j in range(first, last):
            k = j + cols
            # numpy: step = xyz[:, j + cols] - xyz[:, j]; (step * step).sum(axis=0) sums in order
            dx = xyz[0, k] - xyz[0, j]
            dy = xyz[1, k] - xyz[1, j]
            dz = xyz[2, k] - xyz[2, j]
            a = along_view[j - first] if has_along else dy
            out[j] = (a * a <= sin2 * ((dx * dx + dy * dy) + dz * dz)) & (voters[j] != 0) & (valid[k] != 0)


def hypotheses(
    const float[:, ::1] xyz, const unsigned char[::1] seeds, const double[:, ::1] uniform,
    Py_ssize_t count, Py_ssize_t radius, Py_ssize_t cols, float[:, ::1] normals, float[::1] d,
):
    """``floor_fit._hypotheses`` into ``normals`` ``(3, count)`` and ``d`` ``(count,)``, from
    the ``(5, count)`` uniform numbers ``uniform``; returns False (nothing written) when there
    are fewer than 3 seeds."""
    cdef Py_ssize_t n = xyz.shape[1], n_seeds = 0, j, i, local = count // 2, p0, p1, p2, steps
    cdef Py_ssize_t radius_span = 2 * radius - 2
    cdef double half
    cdef float ux, uy, uz, vx, vy, vz, n0, n1, n2, length, sign, factor, threshold = 2e-4
    cdef float nan = float("nan")
    cdef bint sound
    if seeds.shape[0] != n:
        raise ValueError(f"seeds: {seeds.shape[0]} entries, expected {n}")
    if uniform.shape[0] != 5 or uniform.shape[1] != count:
        raise ValueError(f"uniform: expected (5, {count})")
    if normals.shape[0] != 3 or normals.shape[1] != count or d.shape[0] != count:
        raise ValueError(f"normals, d: expected (3, {count}), ({count},)")
    for j in range(n):
        n_seeds += seeds[j] != 0
    if n_seeds < 3:
        return False
    cdef Py_ssize_t *index = <Py_ssize_t *>malloc(n_seeds * sizeof(Py_ssize_t))
    if index == NULL:
        raise MemoryError()
    with nogil:
        i = 0
        for j in range(n):
            if seeds[j]:
                index[i] = j
                i += 1
        for j in range(count):
            # picks = index.take((uniform[:3] * len(index)).astype(np.intp))
            p0 = index[<Py_ssize_t>(uniform[0, j] * n_seeds)]
            p1 = index[<Py_ssize_t>(uniform[1, j] * n_seeds)]
            p2 = index[<Py_ssize_t>(uniform[2, j] * n_seeds)]
            if j < local:
                # steps = (2 + (|half| * (2 radius - 2)).astype(np.intp)) * where(half < 0, -1, 1)
                half = uniform[3, j] - 0.5
                steps = 2 + <Py_ssize_t>((-half if half < 0 else half) * radius_span)
                p1 = p0 + (-steps if half < 0 else steps)
                half = uniform[4, j] - 0.5
                steps = 2 + <Py_ssize_t>((-half if half < 0 else half) * radius_span)
                p2 = p0 + (-steps if half < 0 else steps) * cols
            # take(..., mode="clip")
            p1 = min(max(p1, 0), n - 1)
            p2 = min(max(p2, 0), n - 1)
            ux, uy, uz = xyz[0, p1] - xyz[0, p0], xyz[1, p1] - xyz[1, p0], xyz[2, p1] - xyz[2, p0]
            vx, vy, vz = xyz[0, p2] - xyz[0, p0], xyz[1, p2] - xyz[1, p0], xyz[2, p2] - xyz[2, p0]
            n0 = uy * vz - uz * vy
            n1 = uz * vx - ux * vz
            n2 = ux * vy - uy * vx
            length = sqrtf((n0 * n0 + n1 * n1) + n2 * n2)
            sound = length > threshold and seeds[p1] != 0 and seeds[p2] != 0
            # normals *= where(sound, -sign(normals[1]) / length, nan)
            if sound:
                sign = 1.0 if n1 > 0 else (-1.0 if n1 < 0 else 0.0)
                factor = -sign / length
            else:
                factor = nan
            n0, n1, n2 = n0 * factor, n1 * factor, n2 * factor
            normals[0, j], normals[1, j], normals[2, j] = n0, n1, n2
            # -(normals * triple[:, 0]).sum(axis=0)
            d[j] = -((n0 * xyz[0, p0] + n1 * xyz[1, p0]) + n2 * xyz[2, p0])
    free(index)
    return True


def admit(
    const float[:, ::1] normals, const float[::1] d, float min_d, float max_d, float max_abs_c,
    bint check_c, float tan_roll, bint check_roll, object prior_cos, float min_cos,
):
    """``floor_fit._Bounds.admit`` and the compress that follows it: the admitted columns of
    ``normals`` and entries of ``d`` (new arrays).  The bounds come rounded to float32, as numpy
    compares the float32 arrays with them; ``prior_cos`` is ``prior @ normals`` (numpy's) or
    None when there is no prior."""
    cdef Py_ssize_t k = d.shape[0], j, count = 0
    cdef const float[::1] cos_view
    cdef bint has_prior = prior_cos is not None
    cdef float a, b, c, e
    if normals.shape[0] != 3 or normals.shape[1] != k:
        raise ValueError(f"normals: expected (3, {k})")
    if has_prior:
        cos_view = prior_cos
        if cos_view.shape[0] != k:
            raise ValueError(f"prior_cos: expected {k} entries")
    cdef unsigned char *ok = <unsigned char *>malloc(max(k, 1))
    if ok == NULL:
        raise MemoryError()
    with nogil:
        for j in range(k):
            a, b, c, e = normals[0, j], normals[1, j], normals[2, j], d[j]
            ok[j] = (e >= min_d) and (e <= max_d)
            if check_c:
                ok[j] = ok[j] and ((-c if c < 0 else c) <= max_abs_c)
            if check_roll:
                ok[j] = ok[j] and ((-a if a < 0 else a) <= tan_roll * -b)
            if has_prior:
                ok[j] = ok[j] and cos_view[j] >= min_cos
            count += ok[j]
    out_normals = np.empty((3, count), dtype=np.float32)
    out_d = np.empty(count, dtype=np.float32)
    cdef float[:, ::1] on = out_normals
    cdef float[::1] od = out_d
    with nogil:
        count = 0
        for j in range(k):
            if ok[j]:
                on[0, count], on[1, count], on[2, count] = normals[0, j], normals[1, j], normals[2, j]
                od[count] = d[j]
                count += 1
    free(ok)
    return out_normals, out_d


cdef inline long row_score(const float *g, Py_ssize_t m, float offset, float tolerance, float twice,
                           float below) noexcept nogil:
    """``floor_fit._score`` of one row of ``g + offset``: inliers, minus the points one to
    three tolerances above, minus those more than ``below`` under (integers: float32 sums of
    +-1 are exact)."""
    cdef Py_ssize_t j
    cdef long total = 0
    cdef float v, w
    for j in range(m):
        v = g[j] + offset
        w = v - twice
        total += ((-v if v < 0 else v) < tolerance) - ((-w if w < 0 else w) < tolerance) - (v < -below)
    return total


def top_rows(
    const float[:, ::1] g, const float[::1] d, const float[:, ::1] normals, float tolerance,
    float below, Py_ssize_t rescored,
):
    """The preemptive step of ``floor_fit._search``: the scores of ``g + d[:, None]`` (``g`` is
    ``normals.T @ probe``), then the ``rescored`` best hypotheses as
    ``argsort(kind="stable")[::-1][:rescored]`` orders them (highest score first, the later
    of equals first): ``(normals[:, top], d[top])``, new arrays."""
    cdef Py_ssize_t k = g.shape[0], m = g.shape[1], i, j, best
    cdef float twice = 2 * tolerance
    if d.shape[0] != k or normals.shape[0] != 3 or normals.shape[1] != k:
        raise ValueError(f"d, normals: expected ({k},), (3, {k})")
    rescored = min(rescored, k)
    cdef long *scores = <long *>malloc(max(k, 1) * sizeof(long))
    cdef unsigned char *taken = <unsigned char *>calloc(max(k, 1), 1)
    if scores == NULL or taken == NULL:
        free(scores)
        free(taken)
        raise MemoryError()
    out_normals = np.empty((3, rescored), dtype=np.float32)
    out_d = np.empty(rescored, dtype=np.float32)
    cdef float[:, ::1] on = out_normals
    cdef float[::1] od = out_d
    with nogil:
        for i in range(k):
            scores[i] = row_score(&g[i, 0] if m else NULL, m, d[i], tolerance, twice, below)
        for j in range(rescored):
            best = -1
            for i in range(k):
                if not taken[i] and (best < 0 or scores[i] >= scores[best]):
                    best = i
            taken[best] = 1
            on[0, j], on[1, j], on[2, j] = normals[0, best], normals[1, best], normals[2, best]
            od[j] = d[best]
    free(scores)
    free(taken)
    return out_normals, out_d


def best_row(const float[:, ::1] g, const float[::1] d, float tolerance, float below):
    """``int(_score(g + d[:, None], tolerance, below).argmax())``: the first of the best."""
    cdef Py_ssize_t k = g.shape[0], m = g.shape[1], i, best = 0
    cdef long score, best_score = 0
    cdef float twice = 2 * tolerance
    if d.shape[0] != k or k == 0:
        raise ValueError(f"d: expected {k} > 0 entries")
    with nogil:
        for i in range(k):
            score = row_score(&g[i, 0] if m else NULL, m, d[i], tolerance, twice, below)
            if i == 0 or score > best_score:
                best, best_score = i, score
    return int(best)


def centred_inliers(
    const float[:, ::1] near, float[::1] distance, float offset, float band, unsigned char[::1] inside,
):
    """One least-squares pass's inliers, centred: in place ``distance += offset`` (float32, as
    ``+ np.float32(d)``), ``inside = |distance| < band``, ``inliers =
    near.compress(inside, axis=1).astype(np.float64)``, ``centre = inliers.sum(axis=1) /
    count`` (numpy's pairwise sums) and ``inliers -= centre[:, None]``.  Returns ``(inliers,
    (cx, cy, cz))``, the centre ``None`` when there is no inlier."""
    cdef Py_ssize_t m = distance.shape[0], i, j, k, count = 0
    cdef float v
    cdef double centre[3]
    if near.shape[0] != 3 or near.shape[1] != m or inside.shape[0] != m:
        raise ValueError(f"near, inside: expected (3, {m}), ({m},)")
    with nogil:
        for j in range(m):
            v = distance[j] + offset
            distance[j] = v
            inside[j] = (-v if v < 0 else v) < band
            count += inside[j]
    flat = np.empty(3 * count + 1, dtype=np.float64)
    cdef double[::1] target = flat
    if count == 0:
        return rows_of(flat, 3, 0), None
    cdef double *t0 = &target[0]
    cdef double *t1 = &target[count]
    cdef double *t2 = &target[2 * count]
    with nogil:
        k = 0
        for j in range(m):
            t0[k] = near[0, j]
            t1[k] = near[1, j]
            t2[k] = near[2, j]
            k += inside[j]
            if k == count:  # t0[count] is t1[0]: no write past the last kept point
                break
        for i in range(3):
            centre[i] = (-0.0 + pairwise_sum(&target[i * count], count)) / <double>count
            for k in range(i * count, (i + 1) * count):
                target[k] = target[k] - centre[i]
    return rows_of(flat, 3, count), (centre[0], centre[1], centre[2])


def probe(const float[:, ::1] points, const double[::1] uniform):
    """``points.take((uniform * points.shape[1]).astype(np.intp), axis=1)`` (a new array)."""
    cdef Py_ssize_t m = points.shape[1], n = uniform.shape[0], i, j, index
    out = np.empty((points.shape[0], n), dtype=np.float32)
    cdef float[:, ::1] view = out
    if m == 0:
        raise ValueError("no points to draw from")
    with nogil:
        for j in range(n):
            index = <Py_ssize_t>(uniform[j] * m)
            for i in range(points.shape[0]):
                view[i, j] = points[i, index]
    return out


cdef inline void swap(float *a, Py_ssize_t i, Py_ssize_t j) noexcept nogil:
    cdef float t = a[i]
    a[i] = a[j]
    a[j] = t


cdef float select_kth(float *a, Py_ssize_t n, Py_ssize_t k) noexcept nogil:
    """The ``k``-th smallest of ``a[:n]`` (reordered): the value ``partition(k)`` puts at
    ``k``, by quickselect (median-of-three pivots, a partition without branches on the data:
    the residuals are in random order, and a branching partition took twice as long)."""
    cdef Py_ssize_t low = 0, high = n - 1, i, j, middle
    cdef float pivot, value
    while low < high:
        middle = low + (high - low) // 2
        # the median of three as the pivot, placed at high
        if a[middle] < a[low]:
            swap(a, middle, low)
        if a[high] < a[low]:
            swap(a, high, low)
        if a[middle] < a[high]:
            swap(a, middle, high)
        pivot = a[high]
        # a[low:i] < pivot <= a[i:j]
        i = low
        for j in range(low, high):
            value = a[j]
            a[j] = a[i]
            a[i] = value
            i += value < pivot
        swap(a, i, high)
        if i == k:
            return a[k]
        if i < k:
            low = i + 1
        else:
            high = i - 1
    return a[k]


def band_middle(
    const float[:, ::1] near, float[::1] distance, float offset, const unsigned char[::1] inside,
    Py_ssize_t k, float limit,
):
    """A least-squares pass's new band: in place ``distance += offset`` (float32, as ``+
    np.float32(d)``), the ``k``-th smallest of ``|distance|`` where ``inside`` is set (what
    ``np.abs(distance.compress(inside))`` partitioned at ``k`` holds there); with ``limit`` > 0
    also ``close = |distance| < limit`` and ``(near.compress(close, axis=1),
    distance.compress(close))``.  Returns ``(value, near, distance)``, the last two None
    without a limit."""
    cdef Py_ssize_t m = distance.shape[0], j, count = 0, kept = 0
    cdef float v, a, value
    cdef float[::1] view
    cdef bint compress = limit > 0
    if inside.shape[0] != m or near.shape[0] != 3 or near.shape[1] != m:
        raise ValueError(f"inside, near: expected ({m},), (3, {m})")
    cdef float *scratch = <float *>malloc((5 * (m + 1)) * sizeof(float))
    if scratch == NULL:
        raise MemoryError()
    cdef float *kept_near = scratch + (m + 1)  # three rows, then the distances
    cdef float *kept_distance = scratch + 4 * (m + 1)
    with nogil:
        for j in range(m):
            v = distance[j] + offset
            distance[j] = v
            a = -v if v < 0 else v
            scratch[count] = a
            count += inside[j] != 0
            if compress:
                kept_near[kept] = near[0, j]
                kept_near[(m + 1) + kept] = near[1, j]
                kept_near[2 * (m + 1) + kept] = near[2, j]
                kept_distance[kept] = v
                kept += a < limit
    if not 0 <= k < count:
        free(scratch)
        raise ValueError(f"k = {k} outside the {count} inliers")
    try:
        with nogil:
            value = select_kth(scratch, count, k)
        if not compress:
            return float(value), None, None
        out_distance = np.empty(kept, dtype=np.float32)
        view = out_distance
        if kept:
            memcpy(&view[0], kept_distance, kept * sizeof(float))
        return float(value), take_columns(kept_near, m + 1, kept), out_distance
    finally:
        free(scratch)


def measure(const float[:, ::1] xyz, float[::1] distance, float offset, float tolerance, float below):
    """``floor_fit._measure``'s loops: in place ``distance += offset`` (float32), then
    ``inside = |distance| < tolerance``; returns ``(distance.compress(inside),
    xyz.compress(inside, axis=1), above, under)`` with ``above`` the points whose
    ``|distance - 2 tolerance| < tolerance`` and ``under`` those with ``distance < -below``."""
    cdef Py_ssize_t n = distance.shape[0], j, count = 0, above = 0, under = 0
    cdef float v, w, twice = 2 * tolerance
    if xyz.shape[0] != 3 or xyz.shape[1] != n:
        raise ValueError(f"xyz: expected (3, {n})")
    cdef unsigned char *inside = <unsigned char *>malloc(max(n, 1))
    if inside == NULL:
        raise MemoryError()
    with nogil:
        for j in range(n):
            v = distance[j] + offset
            distance[j] = v
            inside[j] = (-v if v < 0 else v) < tolerance
            count += inside[j]
            w = v - twice
            above += (-w if w < 0 else w) < tolerance
            under += v < -below
    flat_plane = np.empty(count + 1, dtype=np.float32)
    flat_points = np.empty(3 * count + 1, dtype=np.float32)
    cdef float[::1] op = flat_plane
    cdef float[::1] pv = flat_points
    cdef Py_ssize_t i, k
    cdef float *t0 = &pv[0]
    cdef float *t1 = &pv[count]
    cdef float *t2 = &pv[2 * count]
    with nogil:
        k = 0
        for j in range(n):
            op[k] = distance[j]
            t0[k] = xyz[0, j]
            t1[k] = xyz[1, j]
            t2[k] = xyz[2, j]
            k += inside[j]
            if k == count:  # t0[count] is t1[0]: no write past the last kept point
                break
    free(inside)
    return flat_plane[:count], rows_of(flat_points, 3, count), int(above), int(under)


def occupied_cells(const float[:, ::1] scaled):
    """``floor_fit._covered_area``'s count: the distinct ``floor(scaled)`` pairs (``scaled`` is
    ``(2, n)``, the points' coordinates on the plane over the cell's side)."""
    cdef Py_ssize_t n = scaled.shape[1], j, count = 0, index
    cdef long long low0, low1, high0, high1, c0, c1, width, size
    if scaled.shape[0] != 2:
        raise ValueError("scaled: expected (2, n)")
    if n == 0:
        return 0
    cdef long long *cells = <long long *>malloc(2 * n * sizeof(long long))
    if cells == NULL:
        raise MemoryError()
    with nogil:
        for j in range(n):
            cells[2 * j] = <long long>floorf(scaled[0, j])
            cells[2 * j + 1] = <long long>floorf(scaled[1, j])
        low0 = high0 = cells[0]
        low1 = high1 = cells[1]
        for j in range(n):
            c0, c1 = cells[2 * j], cells[2 * j + 1]
            low0, high0 = min(low0, c0), max(high0, c0)
            low1, high1 = min(low1, c1), max(high1, c1)
        width = high1 - low1 + 1
        size = (high0 - low0 + 1) * width
    cdef unsigned char *occupied = <unsigned char *>calloc(size, 1)
    if occupied == NULL:
        free(cells)
        raise MemoryError()
    with nogil:
        for j in range(n):
            index = <Py_ssize_t>((cells[2 * j] - low0) * width + (cells[2 * j + 1] - low1))
            count += occupied[index] == 0
            occupied[index] = 1
    free(cells)
    free(occupied)
    return int(count)


def under_voters(
    float[::1] height, float offset, float below, const unsigned char[::1] valid,
    const float[:, ::1] xyz, unsigned char[::1] out,
):
    """In place ``height += offset`` (float32), then ``out = (height < below) & valid``;
    returns ``xyz.compress(out, axis=1)``."""
    cdef Py_ssize_t n = height.shape[0], j, count = 0
    cdef unsigned char keep
    if valid.shape[0] != n or out.shape[0] != n or xyz.shape[0] != 3 or xyz.shape[1] != n:
        raise ValueError(f"valid, out, xyz: expected ({n},), ({n},), (3, {n})")
    cdef float *scratch = <float *>malloc(3 * (n + 1) * sizeof(float))
    if scratch == NULL:
        raise MemoryError()
    with nogil:
        for j in range(n):
            height[j] = height[j] + offset
            keep = (height[j] < below) & (valid[j] != 0)
            out[j] = keep
            scratch[count], scratch[n + 1 + count], scratch[2 * (n + 1) + count] = xyz[0, j], xyz[1, j], xyz[2, j]
            count += keep
    try:
        return take_columns(scratch, n + 1, count)
    finally:
        free(scratch)
