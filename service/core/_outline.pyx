# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""Compiled kernels of the outline stage (paper §2.2, §5.2): a domain's mask and upper half in
one pass over its box, OpenCV's area resize of a mask, binary dilation by a square, and the outer
border of the largest 8-connected part of a binary image, traced as ``cv2.findContours`` does.

Only the loops live here; ``service/core/contour.py`` and ``service/core/features.py`` validate
the inputs, allocate the outputs, choose between these kernels and the OpenCV calls they
replace, and document the conventions.  ``tests/test_outline_kernel.py`` checks every kernel
against OpenCV and numpy on random masks and on every gated domain of the real frames.

The border follower
    Suzuki & Abe's outer-border following as OpenCV implements it (``icvFetchContourEx`` in
    ``modules/imgproc/src/contours_new.cpp``; checked against OpenCV 5.1): from the first foreground
    pixel in raster order, the first neighbour is searched clockwise starting up-left, then
    each next pixel counter-clockwise from the direction after the one it was entered from;
    the trace ends on re-entering the start pixel from that first neighbour.  Every visited
    pixel is a point (``CHAIN_APPROX_NONE``), or only those where the direction changes
    (``CHAIN_APPROX_SIMPLE``).  Pixels are foreground when non-zero; outside the image is
    background, as in OpenCV, which frames its copy of the image with zeros.  OpenCV also
    marks the pixels it visits, which only matters for the borders it traces next: here the
    8-connected parts are found first, over the image's runs (``largest_outer_border``), and
    only the border of the largest is traced to the end, as ``contour.outer_contour`` keeps it.
The canonical start
    ``contour.outer_contour``'s convention is applied to the traced points in place: reversed
    when OpenCV's signed area (``cv2.contourArea(..., oriented=True)``, an exact shoelace sum
    for pixel coordinates) is negative and there are at least 3 points, then rotated to start
    at the first point with the smallest (y, x).
The area resize
    ``cv2.resize(..., interpolation=cv2.INTER_AREA)`` when it shrinks both axes by a non-integer
    factor: OpenCV's general area path (``computeResizeAreaTab`` and ``ResizeArea_Invoker<uchar,
    float>`` in ``modules/imgproc/src/resize.cpp``) with the same float32 weights, the same
    order of every sum and the same rounding, but only over the non-zero pixels (a zero pixel
    adds ``0 * alpha = +0``, which changes no sum) and, for a mask, a whole cell at once where
    a run covers it: the same bytes for a few times less work.  Other cases (integer factors,
    enlarging) stay OpenCV's.  (The x86-64 wheels of OpenCV, built for SSE3, cannot fuse
    ``buf + S * alpha`` into a multiply-add; a build that does, as aarch64 compilers may,
    rounds some sums differently.  This kernel, built with ``-ffp-contract=off``, gives the
    x86-64 bytes on every machine; checked against OpenCV 5.1 on x86-64 only.)
"""

from libc.math cimport ceil, floor, lrint, lrintf
from libc.stdlib cimport calloc, free, malloc, realloc
from libc.string cimport memcpy, memset

import numpy as np

# Raised when the kernels or their outputs change, so that contour.py refuses a stale build.
KERNEL_VERSION = 1

ctypedef fused real:
    float
    double

# OpenCV's chain code: 0 right, 1 up-right, 2 up, 3 up-left, 4 left, 5 down-left, 6 down,
# 7 down-right (x right, y down).
cdef int DX[8]
cdef int DY[8]
DX[:] = [1, 1, 0, -1, -1, -1, 0, 1]
DY[:] = [0, -1, -1, -1, 0, 1, 1, 1]


cdef extern from *:
    """
    #if defined(_MSC_VER)
    #include <intrin.h>
    #endif
    /* the index of the lowest non-zero byte of w != 0, in memory order on a little-endian machine */
    static inline int fcm_first_byte(unsigned long long w) {
    #if defined(_MSC_VER)
        unsigned long i;
        _BitScanForward64(&i, w);
        return (int)(i >> 3);
    #else
        return __builtin_ctzll(w) >> 3;
    #endif
    }
    #if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
    #define FCM_WORDS 0
    #else
    #define FCM_WORDS 1
    #endif
    """
    int fcm_first_byte(unsigned long long w) noexcept nogil
    bint FCM_WORDS  # scan rows eight bytes at a time (little-endian machines)

# the high bit of every non-zero byte of w: ((w & LOWS) + LOWS | w) & HIGHS
cdef unsigned long long LOWS = 0x7F7F7F7F7F7F7F7FULL
cdef unsigned long long HIGHS = 0x8080808080808080ULL


cdef inline unsigned long long nonzero_bytes(unsigned long long word) noexcept nogil:
    return (((word & LOWS) + LOWS) | word) & HIGHS


cdef inline int skip_zeros(const unsigned char *row, int x, int width) noexcept nogil:
    """The first ``x' >= x`` with ``row[x'] != 0``, or ``width``: eight bytes at a time."""
    cdef unsigned long long word, found
    if FCM_WORDS:
        while x + 8 <= width:
            memcpy(&word, row + x, 8)
            found = nonzero_bytes(word)
            if found:
                return x + fcm_first_byte(found)
            x += 8
    while x < width and row[x] == 0:
        x += 1
    return x


cdef inline int skip_nonzeros(const unsigned char *row, int x, int width) noexcept nogil:
    """The first ``x' >= x`` with ``row[x'] == 0``, or ``width``: eight bytes at a time."""
    cdef unsigned long long word, found
    if FCM_WORDS:
        while x + 8 <= width:
            memcpy(&word, row + x, 8)
            found = ~nonzero_bytes(word) & HIGHS
            if found:
                return x + fcm_first_byte(found)
            x += 8
    while x < width and row[x] != 0:
        x += 1
    return x


ctypedef struct Points:
    int *xy  # x0, y0, x1, y1, ...
    Py_ssize_t n
    Py_ssize_t capacity


cdef inline int push_point(Points *points, int x, int y) noexcept nogil:
    cdef Py_ssize_t capacity
    cdef int *grown
    if points.n == points.capacity:
        capacity = 2 * points.capacity + 256
        grown = <int *>realloc(points.xy, 2 * capacity * sizeof(int))
        if grown == NULL:
            return -1
        points.xy = grown
        points.capacity = capacity
    points.xy[2 * points.n] = x
    points.xy[2 * points.n + 1] = y
    points.n += 1
    return 0


cdef inline bint is_foreground(
    const unsigned char *image, Py_ssize_t stride, int width, int height, int x, int y
) noexcept nogil:
    if x < 0 or y < 0 or x >= width or y >= height:
        return False
    return image[y * stride + x] != 0


cdef int trace_outer_border(
    const unsigned char *image, Py_ssize_t stride, int width, int height,
    int start_x, int start_y, bint every_point, Points *points,
) noexcept nogil:
    """OpenCV's ``icvFetchContourEx`` for an outer border (see the module docstring); returns
    0, or -1 when out of memory."""
    cdef int s = 4, prev_s, x1, y1, x3, y3, x4 = start_x, y4 = start_y, k
    cdef Py_ssize_t offset[16]  # the chain code's steps as offsets into the image, twice
    cdef const unsigned char *here
    for k in range(16):
        offset[k] = DX[k & 7] + DY[k & 7] * stride
    while True:  # do ... while (!foreground(i1) && s != s_end), s_end = 4
        s = (s - 1) & 7
        x1 = start_x + DX[s]
        y1 = start_y + DY[s]
        if is_foreground(image, stride, width, height, x1, y1) or s == 4:
            break
    if s == 4:  # a single pixel
        return push_point(points, start_x, start_y)
    x3 = start_x
    y3 = start_y
    prev_s = s ^ 4
    while True:
        if x3 > 0 and y3 > 0 and x3 < width - 1 and y3 < height - 1:
            # all eight neighbours are inside the image: no bounds to check
            here = image + y3 * stride + x3
            while s < 15:
                s += 1
                if here[offset[s]] != 0:
                    break
            x4 = x3 + DX[s & 7]
            y4 = y3 + DY[s & 7]
        else:
            while s < 15:
                s += 1
                x4 = x3 + DX[s & 7]
                y4 = y3 + DY[s & 7]
                if is_foreground(image, stride, width, height, x4, y4):
                    break
        s &= 7
        if s != prev_s or every_point:
            if push_point(points, x3, y3) != 0:
                return -1
        prev_s = s
        if x4 == start_x and y4 == start_y and x3 == x1 and y3 == y1:
            return 0
        x3 = x4
        y3 = y4
        s = (s + 4) & 7


cdef object canonical_points(Points *points, int dx, int dy):
    """The traced points as int32 ``(K, 2)``, reversed when clockwise in OpenCV's sense and
    rotated to the first smallest (y, x) (``contour.outer_contour``), each shifted by (dx, dy)."""
    cdef Py_ssize_t n = points.n, i, j, best = 0
    cdef int *xy = points.xy
    cdef long long area2 = 0
    cdef int t
    if n >= 3:
        # cv2.contourArea(oriented=True): sum of prev.x * p.y - prev.y * p.x, prev from the last
        j = n - 1
        for i in range(n):
            area2 += <long long>xy[2 * j] * xy[2 * i + 1] - <long long>xy[2 * j + 1] * xy[2 * i]
            j = i
        if area2 < 0:
            i = 0
            j = n - 1
            while i < j:
                t = xy[2 * i]
                xy[2 * i] = xy[2 * j]
                xy[2 * j] = t
                t = xy[2 * i + 1]
                xy[2 * i + 1] = xy[2 * j + 1]
                xy[2 * j + 1] = t
                i += 1
                j -= 1
    for i in range(1, n):
        if xy[2 * i + 1] < xy[2 * best + 1] or (
            xy[2 * i + 1] == xy[2 * best + 1] and xy[2 * i] < xy[2 * best]
        ):
            best = i
    out = np.empty((n, 2), dtype=np.int32)
    cdef int[:, ::1] view = out
    with nogil:
        for i in range(n):
            j = i + best
            if j >= n:
                j -= n
            view[i, 0] = xy[2 * j] + dx
            view[i, 1] = xy[2 * j + 1] + dy
    return out


# --------------------------------------------------------------------------------------------
# 8-connected components of a binary image, counted over its runs
# --------------------------------------------------------------------------------------------

cdef inline Py_ssize_t find_root(Py_ssize_t *parent, Py_ssize_t node) noexcept nogil:
    cdef Py_ssize_t root = node, up
    while parent[root] != root:
        root = parent[root]
    while parent[node] != root:  # path compression
        up = parent[node]
        parent[node] = root
        node = up
    return root


cdef long long twice_area(const Points *points) noexcept nogil:
    """``2 * |cv2.contourArea(points)|``, exact (an integer shoelace sum)."""
    cdef Py_ssize_t i, j = points.n - 1
    cdef const int *xy = points.xy
    cdef long long area2 = 0
    for i in range(points.n):
        area2 += <long long>xy[2 * j] * xy[2 * i + 1] - <long long>xy[2 * j + 1] * xy[2 * i]
        j = i
    return area2 if area2 >= 0 else -area2


cdef Py_ssize_t largest_outer_border(
    const unsigned char *image, Py_ssize_t stride, int width, int height, bint every_point,
    Points *best,
) noexcept nogil:
    """The outer border of the largest 8-connected component of the non-zero pixels, as
    ``outer_contour`` picks it from ``cv2.findContours(..., RETR_EXTERNAL)``, into ``best``.

    The components are found over the image's runs (each row's runs joined by union-find to
    the runs of the row above that touch them, diagonals too); a component's border is traced
    from its first pixel in raster order (its first run's start), where OpenCV starts it.  The
    largest is the one of largest ``|contourArea|``.  (A component in a hole of another, which
    ``RETR_EXTERNAL`` leaves out, is smaller than the one around it, so it is never picked.)
    Returns the number of components (0: ``best`` stays empty), -1 when out of memory, -2 when
    two components tie for the largest (OpenCV's order decides; the caller asks OpenCV).
    """
    cdef Py_ssize_t capacity = 256, n_runs = 0, above_begin = 0, above_end = 0, row_begin
    cdef Py_ssize_t i, j, k, a, b, components = 0
    cdef int x, y, start
    cdef long long area, best_area = -1
    cdef bint tie = False
    cdef const unsigned char *row
    cdef int *run_start = <int *>malloc(capacity * sizeof(int))
    cdef int *run_end = <int *>malloc(capacity * sizeof(int))
    cdef int *run_row = <int *>malloc(capacity * sizeof(int))
    cdef Py_ssize_t *parent = <Py_ssize_t *>malloc(capacity * sizeof(Py_ssize_t))
    cdef void *grown
    cdef Points scratch, swap
    scratch.xy = NULL
    scratch.n = 0
    scratch.capacity = 0
    if run_start == NULL or run_end == NULL or run_row == NULL or parent == NULL:
        components = -1
    for y in range(height):
        if components < 0:
            break
        row = image + y * stride
        row_begin = n_runs
        x = 0
        while x < width:
            x = skip_zeros(row, x, width)
            if x >= width:
                break
            start = x
            x = skip_nonzeros(row, x, width)
            if n_runs == capacity:
                capacity *= 2
                grown = realloc(run_start, capacity * sizeof(int))
                if grown == NULL:
                    components = -1
                    break
                run_start = <int *>grown
                grown = realloc(run_end, capacity * sizeof(int))
                if grown == NULL:
                    components = -1
                    break
                run_end = <int *>grown
                grown = realloc(run_row, capacity * sizeof(int))
                if grown == NULL:
                    components = -1
                    break
                run_row = <int *>grown
                grown = realloc(parent, capacity * sizeof(Py_ssize_t))
                if grown == NULL:
                    components = -1
                    break
                parent = <Py_ssize_t *>grown
            run_start[n_runs] = start
            run_end[n_runs] = x - 1
            run_row[n_runs] = y
            parent[n_runs] = n_runs
            n_runs += 1
        if components < 0:
            break
        # join this row's runs to the touching runs of the row above; a root is always its
        # component's first run in raster order
        j = above_begin
        for i in range(row_begin, n_runs):
            while j < above_end and run_end[j] < run_start[i] - 1:
                j += 1
            k = j
            while k < above_end and run_start[k] <= run_end[i] + 1:
                a = find_root(parent, i)
                b = find_root(parent, k)
                if a != b:
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
                k += 1
        above_begin = row_begin
        above_end = n_runs
    if components == 0:
        for i in range(n_runs):
            if parent[i] != i:
                continue
            components += 1
            scratch.n = 0
            if trace_outer_border(image, stride, width, height, run_start[i], run_row[i],
                                  every_point, &scratch) != 0:  # fmt: skip
                components = -1
                break
            area = twice_area(&scratch)
            if area > best_area:
                best_area = area
                tie = False
                swap = best[0]
                best[0] = scratch
                scratch = swap
            elif area == best_area:
                tie = True
    free(run_start)
    free(run_end)
    free(run_row)
    free(parent)
    free(scratch.xy)
    if components > 1 and tie:
        return -2
    return components


# --------------------------------------------------------------------------------------------
# OpenCV's general INTER_AREA path
# --------------------------------------------------------------------------------------------

ctypedef struct Tap:
    int di  # destination index
    int si  # source index
    float alpha


cdef Py_ssize_t area_taps(int ssize, int dsize, double scale, Tap *tab) noexcept nogil:
    """OpenCV's ``computeResizeAreaTab`` (one channel): the source pixels of each destination
    cell and their float32 weights; returns their number (at most ``2 * ssize``)."""
    cdef Py_ssize_t k = 0
    cdef int dx, sx, sx1, sx2
    cdef double fsx1, fsx2, cell_width
    for dx in range(dsize):
        fsx1 = dx * scale
        fsx2 = fsx1 + scale
        cell_width = min(scale, ssize - fsx1)
        sx1 = <int>ceil(fsx1)
        sx2 = <int>floor(fsx2)
        sx2 = min(sx2, ssize - 1)
        sx1 = min(sx1, sx2)
        if sx1 - fsx1 > 1e-3:
            tab[k].di = dx
            tab[k].si = sx1 - 1
            tab[k].alpha = <float>((sx1 - fsx1) / cell_width)
            k += 1
        for sx in range(sx1, sx2):
            tab[k].di = dx
            tab[k].si = sx
            tab[k].alpha = <float>(1.0 / cell_width)
            k += 1
        if fsx2 - sx2 > 1e-3:
            tab[k].di = dx
            tab[k].si = sx2
            tab[k].alpha = <float>(min(min(fsx2 - sx2, 1.0), cell_width) / cell_width)
            k += 1
    return k


ctypedef struct AreaPlan:
    const Tap *xtab
    int *first_tap  # per source column: its first tap (at most two, next to each other)
    int *n_taps
    int *cell_first  # per destination column: its taps are cell_first .. cell_first + cell_n - 1
    int *cell_n
    float *scaled  # per tap: level * alpha (the product OpenCV forms for a pixel of that level)
    float *full  # per destination column: its sum when all its source pixels are at the level
    int width
    int dst_width
    unsigned char level  # 0: any pixel values


cdef inline unsigned char round_to_uchar(float v) noexcept nogil:
    """OpenCV's ``saturate_cast<uchar>(float)``: round half to even (``cvRound``), clamp to
    0..255.  For 0 <= v < 2**22, ``(v + 1.5 * 2**23) - 1.5 * 2**23`` is v rounded half to even
    in float32 (the build keeps the two operations apart); lrintf takes the rest."""
    cdef float magic = 12582912.0, rounded
    cdef long value
    if v >= 0 and v < 4194304.0:
        rounded = v + magic  # float32 sums: the literal stays out of double arithmetic
        rounded = rounded - magic
        value = <long>rounded
    else:
        value = lrintf(v)
    return <unsigned char>(0 if value < 0 else (255 if value > 255 else value))


cdef inline void add_taps(float *buf, const AreaPlan *plan, int dx, int a, int b) noexcept nogil:
    """The taps of cell ``dx`` whose source pixel lies in the run ``[a, b]``, in order."""
    cdef int t, si
    for t in range(plan.cell_first[dx], plan.cell_first[dx] + plan.cell_n[dx]):
        si = plan.xtab[t].si
        if si >= a and si <= b:
            buf[dx] += plan.scaled[t]


cdef bint area_row(
    const unsigned char *row, const AreaPlan *plan, float *buf, int *low, int *high
) noexcept nogil:
    """``buf[dx] = sum over the taps k of dx of S[si] * alpha``, in OpenCV's order (taps by
    increasing ``si``), over the non-zero ``S`` only.  With a level (binary rows), a cell whose
    source pixels all lie in one run gets its precomputed sum (the same additions).  Returns
    whether the row has a non-zero pixel; ``buf`` is zero outside ``[low, high]``."""
    cdef int x = 0, a, b, t, dx, d_first, d_last, full_first, full_last
    cdef int width = plan.width
    cdef const Tap *xtab = plan.xtab
    cdef float value
    cdef bint seen = False
    memset(buf, 0, plan.dst_width * sizeof(float))
    low[0] = plan.dst_width
    high[0] = -1
    while True:
        x = skip_zeros(row, x, width)
        if x >= width:
            break
        seen = True
        a = x
        if plan.level == 0:  # any values: pixel by pixel
            value = <float>row[x]
            for t in range(plan.first_tap[x], plan.first_tap[x] + plan.n_taps[x]):
                buf[xtab[t].di] += value * xtab[t].alpha
            if plan.n_taps[x]:
                low[0] = min(low[0], xtab[plan.first_tap[x]].di)
                high[0] = max(high[0], xtab[plan.first_tap[x] + plan.n_taps[x] - 1].di)
            x += 1
            continue
        x = skip_nonzeros(row, x, width)
        b = x - 1
        while b >= a and plan.n_taps[b] == 0:  # columns past the last cell have no taps
            b -= 1
        if b < a:
            continue
        d_first = xtab[plan.first_tap[a]].di
        d_last = xtab[plan.first_tap[b] + plan.n_taps[b] - 1].di
        if d_first < low[0]:
            low[0] = d_first
        if d_last > high[0]:
            high[0] = d_last
        # the cells inside the run, [full_first, full_last], take their whole sums; the cells
        # cut by its ends (cells are runs of columns overlapping by at most one) add its taps
        full_first = d_first if xtab[plan.cell_first[d_first]].si >= a else d_first + 1
        t = plan.cell_first[d_last] + plan.cell_n[d_last] - 1
        full_last = d_last if xtab[t].si <= b else d_last - 1
        if full_last >= full_first:
            memcpy(buf + full_first, plan.full + full_first, (full_last - full_first + 1) * sizeof(float))
        else:
            full_first = d_last + 1  # no whole cell: every touched cell is cut
            full_last = d_last
        for dx in range(d_first, full_first):
            add_taps(buf, plan, dx, a, b)
        for dx in range(full_last + 1, d_last + 1):
            add_taps(buf, plan, dx, a, b)
    return seen


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------

def area_resize(
    const unsigned char[:, :] image,
    double inv_scale_x,
    double inv_scale_y,
    unsigned char level,
    unsigned char[:, ::1] out,
):
    """``cv2.resize`` with ``INTER_AREA`` into ``out`` when OpenCV would take its general area
    path for these factors and sizes (both axes shrink, not both by integers): returns True,
    else False and ``out`` is untouched.

    ``inv_scale_x`` and ``inv_scale_y`` are the factors OpenCV uses: ``fx`` and ``fy`` when they
    are passed, else ``dsize.width / width`` and ``dsize.height / height``; ``out`` has shape
    ``dsize``.  ``level`` > 0 promises that every pixel is 0 or ``level`` (a mask's grey
    levels), which lets whole cells be summed at once; 0 takes any ``uint8`` image.
    """
    cdef int rows = image.shape[0], cols = image.shape[1]
    cdef int dst_height = out.shape[0], dst_width = out.shape[1]
    cdef double scale_x = 1.0 / inv_scale_x, scale_y = 1.0 / inv_scale_y
    cdef long iscale_x = lrint(scale_x), iscale_y = lrint(scale_y)
    cdef Py_ssize_t n_xtab, n_ytab, j
    cdef int x, dx, dy, t, cached_row = -1, low = 0, high = -1
    cdef bint filled, row_filled = False
    cdef float beta, level_f = <float>level, sum_
    cdef Tap *xtab
    cdef Tap *ytab
    cdef float *buf
    cdef float *total
    cdef AreaPlan plan
    if rows == 0 or cols == 0 or dst_height == 0 or dst_width == 0:
        return False
    if cols > 1 and image.strides[1] != 1:
        raise ValueError("area_resize: the image's rows must be contiguous")
    if not (scale_x >= 1 and scale_y >= 1):
        return False  # OpenCV emulates it with its linear path
    if abs(scale_x - iscale_x) < 2.220446049250313e-16 and abs(scale_y - iscale_y) < 2.220446049250313e-16:
        return False  # OpenCV's integer ("fast") area path
    if dst_width == cols and dst_height == rows:
        return False  # cv2.resize copies
    xtab = <Tap *>malloc((2 * cols + 2) * sizeof(Tap))
    ytab = <Tap *>malloc((2 * rows + 2) * sizeof(Tap))
    plan.first_tap = <int *>malloc(cols * sizeof(int))
    plan.n_taps = <int *>calloc(cols, sizeof(int))
    plan.cell_first = <int *>malloc(dst_width * sizeof(int))
    plan.cell_n = <int *>calloc(dst_width, sizeof(int))
    plan.scaled = <float *>malloc((2 * cols + 2) * sizeof(float))
    plan.full = <float *>malloc(dst_width * sizeof(float))
    buf = <float *>malloc(dst_width * sizeof(float))
    total = <float *>malloc(dst_width * sizeof(float))
    try:
        if (xtab == NULL or ytab == NULL or plan.first_tap == NULL or plan.n_taps == NULL
                or plan.cell_first == NULL or plan.cell_n == NULL or plan.scaled == NULL
                or plan.full == NULL or buf == NULL or total == NULL):  # fmt: skip
            raise MemoryError("area_resize: out of memory")
        with nogil:
            n_xtab = area_taps(cols, dst_width, scale_x, xtab)
            n_ytab = area_taps(rows, dst_height, scale_y, ytab)
            plan.xtab = xtab
            plan.width = cols
            plan.dst_width = dst_width
            plan.level = level
            for t in range(<int>n_xtab):
                x = xtab[t].si
                if plan.n_taps[x] == 0:
                    plan.first_tap[x] = t
                plan.n_taps[x] += 1
                dx = xtab[t].di
                if plan.cell_n[dx] == 0:
                    plan.cell_first[dx] = t
                plan.cell_n[dx] += 1
                plan.scaled[t] = level_f * xtab[t].alpha
            for x in range(cols):
                if plan.n_taps[x] == 0:
                    plan.first_tap[x] = 0
            for dx in range(dst_width):
                sum_ = 0
                for t in range(plan.cell_first[dx], plan.cell_first[dx] + plan.cell_n[dx]):
                    sum_ += plan.scaled[t]
                plan.full[dx] = sum_
            # each destination row: the beta-weighted sum of its source rows' buffers
            # (a row of zeros adds beta * 0 = +0 to every sum: it is skipped)
            j = 0
            for dy in range(dst_height):
                for dx in range(dst_width):
                    total[dx] = 0
                filled = False
                while j < n_ytab and ytab[j].di == dy:
                    if ytab[j].si != cached_row:
                        cached_row = ytab[j].si
                        row_filled = area_row(&image[cached_row, 0], &plan, buf, &low, &high)
                    if row_filled:
                        filled = True
                        beta = ytab[j].alpha
                        for dx in range(low, high + 1):  # buf is zero elsewhere: + 0 changes nothing
                            total[dx] += beta * buf[dx]
                    j += 1
                if filled:
                    for dx in range(dst_width):
                        out[dy, dx] = round_to_uchar(total[dx])
                else:
                    memset(&out[dy, 0], 0, dst_width)
    finally:
        free(xtab)
        free(ytab)
        free(plan.first_tap)
        free(plan.n_taps)
        free(plan.cell_first)
        free(plan.cell_n)
        free(plan.scaled)
        free(plan.full)
        free(buf)
        free(total)
    return True


cdef _check_rows(str name, object shape, Py_ssize_t stride, Py_ssize_t itemsize, object expected):
    """An input's rows must be contiguous (a box of a larger image will do) and its shape the
    expected one."""
    if shape[1] > 1 and stride != itemsize:
        raise ValueError(f"{name}: the rows must be contiguous")
    if shape != expected:
        raise ValueError(f"{name}: shape {shape}, expected {expected}")


cdef inline void grow_box(
    const unsigned char *row, Py_ssize_t r, Py_ssize_t cols,
    Py_ssize_t *top, Py_ssize_t *bottom, Py_ssize_t *left, Py_ssize_t *right,
) noexcept nogil:
    """Grow the box ``top, bottom, left, right`` by row ``r``, which holds a non-zero pixel."""
    cdef Py_ssize_t c = 0
    if top[0] < 0:
        top[0] = r
    bottom[0] = r
    while row[c] == 0:
        c += 1
    if c < left[0]:
        left[0] = c
    c = cols - 1
    while row[c] == 0:
        c -= 1
    if c > right[0]:
        right[0] = c


def label_upper_pass(
    const int[:, :] labels,
    const real[:, :] height,
    int label,
    double threshold,
    unsigned char level,
    unsigned char[:, ::1] mask,
    unsigned char[:, ::1] upper,
):
    """One pass over a domain's box: ``mask = labels == label`` (0/1) and ``upper = level``
    where also ``height > threshold`` (``threshold`` cast to the heights' type first, as numpy
    compares an array with a Python float), else 0.  Returns the bounding box of ``upper`` as
    ``cv2.boundingRect`` gives it: ``(left, top, width, height)``, zeros when it is empty."""
    cdef Py_ssize_t rows = labels.shape[0], cols = labels.shape[1], r, c
    cdef real limit = <real>threshold
    cdef const int *label_row
    cdef const real *height_row
    cdef unsigned char *mask_row
    cdef unsigned char *upper_row
    cdef unsigned char inside, above, seen
    cdef Py_ssize_t top = -1, bottom = -1, left = cols, right = -1
    shape = (rows, cols)
    _check_rows("labels", shape, labels.strides[1], sizeof(int), shape)
    _check_rows("height", tuple(height.shape)[:2], height.strides[1], sizeof(real), shape)
    _check_rows("mask", tuple(mask.shape)[:2], 1, 1, shape)
    _check_rows("upper", tuple(upper.shape)[:2], 1, 1, shape)
    if rows == 0 or cols == 0:
        return 0, 0, 0, 0
    with nogil:
        for r in range(rows):
            label_row = &labels[r, 0]
            height_row = &height[r, 0]
            mask_row = &mask[r, 0]
            upper_row = &upper[r, 0]
            seen = 0
            for c in range(cols):
                inside = label_row[c] == label
                above = inside & (height_row[c] > limit)
                mask_row[c] = inside
                upper_row[c] = level * above
                seen |= above
            if seen:
                grow_box(upper_row, r, cols, &top, &bottom, &left, &right)
    if top < 0:
        return 0, 0, 0, 0
    return int(left), int(top), int(right - left + 1), int(bottom - top + 1)


def mask_upper_pass(
    const unsigned char[:, :] mask,
    const real[:, :] height,
    double threshold,
    unsigned char level,
    unsigned char[:, ::1] upper,
):
    """``label_upper_pass`` for a mask already made (non-zero inside): ``upper = level`` where
    ``mask`` and ``height > threshold``, else 0; returns the bounding box of ``upper``."""
    cdef Py_ssize_t rows = mask.shape[0], cols = mask.shape[1], r, c
    cdef real limit = <real>threshold
    cdef const unsigned char *mask_row
    cdef const real *height_row
    cdef unsigned char *upper_row
    cdef unsigned char above, seen
    cdef Py_ssize_t top = -1, bottom = -1, left = cols, right = -1
    shape = (rows, cols)
    _check_rows("mask", shape, mask.strides[1], 1, shape)
    _check_rows("height", tuple(height.shape)[:2], height.strides[1], sizeof(real), shape)
    _check_rows("upper", tuple(upper.shape)[:2], 1, 1, shape)
    if rows == 0 or cols == 0:
        return 0, 0, 0, 0
    with nogil:
        for r in range(rows):
            mask_row = &mask[r, 0]
            height_row = &height[r, 0]
            upper_row = &upper[r, 0]
            seen = 0
            for c in range(cols):
                above = (mask_row[c] != 0) & (height_row[c] > limit)
                upper_row[c] = level * above
                seen |= above
            if seen:
                grow_box(upper_row, r, cols, &top, &bottom, &left, &right)
    if top < 0:
        return 0, 0, 0, 0
    return int(left), int(top), int(right - left + 1), int(bottom - top + 1)


def dilated_outline(const unsigned char[:, :] image, int threshold, int size):
    """The outer border of ``image >= threshold`` dilated by a ``size`` x ``size`` square.

    The dilation is ``cv2.dilate`` with that kernel and its default anchor ``(size // 2,
    size // 2)`` on the image framed by ``size + 2`` zero pixels (so nothing is clipped); sizes
    <= 1 do not dilate.  Returns ``(components, contour)``: the number of 8-connected
    components of the dilated foreground and the outer border of the largest (int32 ``(K, 2)``
    ``[x, y]`` in the image's pixels, canonical start, every pixel); ``(0, None)`` when the
    image is empty, ``(-2, None)`` when two components tie for the largest.
    """
    cdef int rows = image.shape[0], cols = image.shape[1]
    cdef int margin = size + 2 if size > 1 else 2
    cdef int anchor = size // 2
    cdef Py_ssize_t padded_cols = cols + 2 * margin, padded_rows = rows + 2 * margin
    cdef Py_ssize_t y, x, j
    # the dilated foreground lies in [margin - reach_low, margin + cols - 1 + anchor] (and the
    # same for rows), at least 3 pixels inside the frame, which stays zero
    cdef Py_ssize_t reach_low = size - 1 - anchor if size > 1 else 0
    cdef Py_ssize_t begin_x = margin - reach_low, end_x = margin + cols + (anchor if size > 1 else 0)
    cdef Py_ssize_t begin_y = margin - reach_low, end_y = margin + rows + (anchor if size > 1 else 0)
    cdef unsigned char limit = <unsigned char>threshold
    cdef unsigned char *block
    cdef unsigned char *line  # one thresholded row, framed by zeros
    cdef unsigned char *ring  # the last `size` rows dilated along x (columns begin_x .. end_x - 1)
    cdef unsigned char *grown  # the framed, dilated image
    cdef unsigned char *row
    cdef const unsigned char *source
    cdef const unsigned char *image_row
    cdef Py_ssize_t next_row = 0, low, high, r
    cdef bint first
    cdef Py_ssize_t components = 0
    cdef Points points
    if not 1 <= threshold <= 255:
        raise ValueError(f"dilated_outline: threshold must be in 1..255, got {threshold}")
    if cols > 1 and image.strides[1] != 1:
        raise ValueError("dilated_outline: the image's rows must be contiguous")
    if rows == 0 or cols == 0:
        return 0, None
    # one block (one allocation of one size per image size: malloc keeps reusing it)
    block = <unsigned char *>malloc((padded_rows + max(size, 1) + 1) * padded_cols)
    if block == NULL:
        raise MemoryError("dilated_outline: no memory for the padded image")
    grown = block
    line = block + padded_rows * padded_cols
    ring = line + padded_cols
    points.xy = NULL
    points.n = 0
    points.capacity = 0
    try:
        with nogil:
            memset(line, 0, padded_cols)
            # the frame: every row outside begin_y .. end_y - 1, and both sides of the others
            memset(grown, 0, begin_y * padded_cols)
            memset(grown + end_y * padded_cols, 0, (padded_rows - end_y) * padded_cols)
            for y in range(begin_y, end_y):
                memset(grown + y * padded_cols, 0, begin_x)
                memset(grown + y * padded_cols + end_x, 0, padded_cols - end_x)
            if size <= 1:
                for y in range(rows):
                    image_row = &image[y, 0]
                    row = grown + (y + margin) * padded_cols + margin
                    for x in range(cols):
                        row[x] = image_row[x] >= limit
            else:
                for y in range(begin_y, end_y):
                    # grown(y) = max over j of wide(y + j - anchor), the image's rows only, where
                    # wide(x) = max over j of binary(x + j - anchor), j = 0 .. size - 1
                    low = y - anchor - margin
                    high = low + size - 1
                    while next_row <= high and next_row < rows:
                        image_row = &image[next_row, 0]
                        for x in range(cols):
                            line[margin + x] = image_row[x] >= limit
                        row = ring + (next_row % size) * padded_cols
                        source = line - anchor
                        for x in range(begin_x, end_x):
                            row[x] = source[x]
                        for j in range(1, size):
                            source = line + j - anchor
                            for x in range(begin_x, end_x):
                                row[x] |= source[x]
                        next_row += 1
                    row = grown + y * padded_cols
                    first = True
                    for r in range(max(low, 0), min(high, rows - 1) + 1):
                        source = ring + (r % size) * padded_cols
                        if first:
                            for x in range(begin_x, end_x):
                                row[x] = source[x]
                            first = False
                        else:
                            for x in range(begin_x, end_x):
                                row[x] |= source[x]
            components = largest_outer_border(
                grown, padded_cols, <int>padded_cols, <int>padded_rows, True, &points
            )
        if components == -1:
            raise MemoryError("dilated_outline: out of memory")
        if components <= 0:
            return int(components), None
        return int(components), canonical_points(&points, -margin, -margin)
    finally:
        free(block)
        free(points.xy)


def mask_outline(const unsigned char[:, :] mask, bint every_point, int dx=0, int dy=0):
    """The outer border of the largest 8-connected component of the non-zero pixels of
    ``mask``: ``(components, contour)`` as ``dilated_outline`` (no dilation); every pixel or,
    without ``every_point``, the corners (``CHAIN_APPROX_SIMPLE``); each point shifted by
    ``(dx, dy)`` (a box's corner, for the image's pixels)."""
    cdef int rows = mask.shape[0], cols = mask.shape[1]
    cdef Py_ssize_t stride = mask.strides[0], components
    cdef const unsigned char *data
    cdef Points points
    if rows == 0 or cols == 0:
        return 0, None
    if cols > 1 and mask.strides[1] != 1:
        raise ValueError("mask_outline: the mask's rows must be contiguous")
    data = &mask[0, 0]
    points.xy = NULL
    points.n = 0
    points.capacity = 0
    try:
        with nogil:
            components = largest_outer_border(data, stride, cols, rows, every_point, &points)
        if components == -1:
            raise MemoryError("mask_outline: out of memory")
        if components <= 0:
            return int(components), None
        return int(components), canonical_points(&points, dx, dy)
    finally:
        free(points.xy)

