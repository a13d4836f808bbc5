# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""The compiled segmentation kernel (paper §2.1): back-projection, floor removal, the exact
50 mm 3D-neighbour labelling and every per-domain statistic the size gate needs, in one pass
over the pixels and one over the runs they form.

Only the loops live here; ``service/core/labelling.py`` validates the inputs, allocates the
label and height images and documents the results.  The tests compare the kernel with a
pixel-by-pixel flood fill and with numpy's float32 arithmetic (``tests/test_labelling.py``).

Arithmetic is float32 and in numpy's order, so heights, extents and the edge test are
bit-identical to the numpy expressions written beside each line (the build turns off
floating-point contraction, which would fuse a multiply and an add into one rounding).

The pixel pass
    Union-find as in scikit-image's ``_ccomp.pyx``: a flat forest over the pixels in which a
    node's parent never has a larger index, so a tree's root is its component's first pixel in
    raster order.  A pixel joined to its left neighbour takes the root that neighbour ended
    with, without a search; its vertical edge is redundant when the left neighbour's vertical
    edge and the row above's horizontal edge close the square (the four pixels are one tree
    already).  Pixels joined horizontally form a *run*; each run's statistics (length, extents,
    sums) are reduced in registers while it grows and stored once when it ends.
The run pass
    Runs are visited in raster order.  A run whose first pixel is still its own root starts a
    new domain (so domains are numbered by first pixel, as ``scipy.sparse.csgraph`` numbered
    them); any other run's first pixel points at an earlier pixel, which an earlier run has
    already overwritten with its domain label.  The run's statistics are added to its domain's
    and its pixels overwritten with the label: the forest becomes the label image in place.
"""

from libc.math cimport INFINITY
from libc.stdlib cimport calloc, free, malloc

import numpy as np

# Raised when the algorithm or its outputs change, so that labelling.py refuses a stale build.
KERNEL_VERSION = 5


ctypedef struct Run:
    int first  # flat index of the run's first pixel
    int length
    float height_low, height_high, width_low, width_high
    double x_sum, y_sum, z_sum


cdef inline int find_root(int *forest, int node) noexcept nogil:
    cdef int root = node
    while forest[root] < root:
        root = forest[root]
    return root


cdef inline void set_root(int *forest, int node, int root) noexcept nogil:
    """Point every node on the path from ``node`` to its root at ``root`` (path compression)."""
    cdef int parent
    while forest[node] < node:
        parent = forest[node]
        forest[node] = root
        node = parent
    forest[node] = root


cdef inline void store_run(
    Run *run, int first, int length, float height_low, float height_high, float width_low,
    float width_high, double x_sum, double y_sum, double z_sum,
) noexcept nogil:
    run.first = first
    run.length = length
    run.height_low = height_low
    run.height_high = height_high
    run.width_low = width_low
    run.width_high = width_high
    run.x_sum = x_sum
    run.y_sum = y_sum
    run.z_sum = z_sum


ctypedef struct Rows:
    # per-row scratch space, ``cols`` entries each; "above" holds the previous row
    float *x
    float *y
    float *y_above
    float *width
    unsigned char *valid
    unsigned char *valid_above
    unsigned char *joins_left
    unsigned char *joins_left_above
    unsigned char *joins_up
    unsigned char *column_seen  # 1 where the column has had a reading in range, in any row


cdef inline void swap_rows(Rows *rows) noexcept nogil:
    cdef float *f = rows.y
    rows.y = rows.y_above
    rows.y_above = f
    cdef unsigned char *b = rows.valid
    rows.valid = rows.valid_above
    rows.valid_above = b
    b = rows.joins_left
    rows.joins_left = rows.joins_left_above
    rows.joins_left_above = b


cdef Py_ssize_t measure_row(
    const unsigned short *depth_row,
    const float *ku,
    float kv_row,
    float scale_row,
    const float *column_scale,
    const float *up,
    const float *across,
    bint has_floor,
    float floor_tolerance_mm,
    unsigned short max_depth_mm,
    float limit,
    bint has_row_above,
    float *height_row,
    Rows *rows,
    Py_ssize_t cols,
) noexcept nogil:
    """One row's points, heights, validity and edges to the left and upper neighbours, in
    loops without branches (the compiler vectorises them); returns the readings in range."""
    cdef Py_ssize_t u, n_readings = 0
    cdef float z, x, y, h, d, dz, dist2
    cdef float a = up[0], b = up[1], c = up[2], offset = up[3]
    cdef float ax = across[0], ay = across[1], az = across[2]
    cdef unsigned char in_range
    cdef float *row_x = rows.x
    cdef float *row_y = rows.y
    cdef float *row_y_above = rows.y_above
    cdef float *row_width = rows.width
    cdef unsigned char *valid = rows.valid
    cdef unsigned char *valid_above = rows.valid_above
    cdef unsigned char *joins_left = rows.joins_left
    cdef unsigned char *joins_up = rows.joins_up
    cdef unsigned char *column_seen = rows.column_seen
    for u in range(cols):
        z = <float>depth_row[u]
        x = ku[u] * z  # points.x = ku * z
        y = kv_row * z  # points.y = kv * z
        if has_floor:
            h = a * x + b * y  # a*x + b*y + c*z + d*1000, left to right
            h = h + c * z
            h = h + offset
        else:
            h = -y
        height_row[u] = h
        row_x[u] = x
        row_y[u] = y
        in_range = (depth_row[u] != 0) & (depth_row[u] <= max_depth_mm)
        n_readings += in_range
        column_seen[u] |= in_range
        valid[u] = in_range & ((not has_floor) | (h >= floor_tolerance_mm))
    if has_floor:
        for u in range(cols):
            z = <float>depth_row[u]
            x = row_x[u]
            y = row_y[u]
            row_width[u] = ax * x + ay * y  # ax*x + ay*y + az*z, left to right
            row_width[u] = row_width[u] + az * z
    joins_left[0] = 0
    for u in range(1, cols):
        # horizontal: (x - x_left)^2 + (z - z_left)^2 * (1 + kv^2) < limit
        d = row_x[u] - row_x[u - 1]
        dist2 = d * d
        dz = <float>depth_row[u] - <float>depth_row[u - 1]
        dz = dz * dz
        dz = dz * scale_row
        dist2 = dist2 + dz
        joins_left[u] = valid[u] & valid[u - 1] & (dist2 < limit)
    if has_row_above:
        for u in range(cols):
            # vertical: (y - y_above)^2 + (z - z_above)^2 * (1 + ku^2) < limit
            d = row_y[u] - row_y_above[u]
            dist2 = d * d
            dz = <float>depth_row[u] - <float>depth_row[u - cols]
            dz = dz * dz
            dz = dz * column_scale[u]
            dist2 = dist2 + dz
            joins_up[u] = valid[u] & valid_above[u] & (dist2 < limit)
    else:
        for u in range(cols):
            joins_up[u] = 0
    return n_readings


cdef Py_ssize_t link_pixels(
    const unsigned short[:, ::1] depth,
    const float[::1] ku,
    const float[::1] kv,
    const float[::1] row_scale,
    const float[::1] column_scale,
    const float[::1] up,
    const float[::1] across,
    bint has_floor,
    float floor_tolerance_mm,
    unsigned short max_depth_mm,
    float limit,
    int *tree,
    float[:, ::1] height,
    Rows *scratch,
    Run *runs,
    Py_ssize_t *counts,
) noexcept nogil:
    """The pixel pass: writes ``height`` (every pixel), the forest (-1 where a pixel has no valid
    reading or lies on the floor) and the runs; returns the number of runs and sets ``counts``
    to (pixels with a reading in range, valid pixels, joins of two trees, first and last row
    with a reading, or -1).

    Each row is measured first (:func:`measure_row`, vectorised); the union-find loop then
    reads the row's edges.  The growing run lives in local variables and is stored when it
    ends: the module is compiled with CPython's ``-fno-strict-aliasing``, so the fields of a
    ``Run`` in memory would be reloaded and stored at every pixel.
    """
    cdef Py_ssize_t rows = depth.shape[0], cols = depth.shape[1]
    cdef Py_ssize_t v, u, n_runs = 0, n_readings = 0, n_valid = 0, n_joined = 0, row_readings
    cdef Py_ssize_t first_row = -1, last_row = -1
    cdef int node, root = 0, up_root
    cdef int *tree_row
    cdef const float *row_x
    cdef const float *row_y
    cdef const float *row_width
    cdef const float *height_row
    cdef const unsigned char *valid
    cdef const unsigned char *joins_left
    cdef const unsigned char *joins_left_above
    cdef const unsigned char *joins_up
    cdef float h, w, x, y, z
    # the growing run
    cdef int run_first = 0, run_length = 0
    cdef float height_low = 0, height_high = 0, width_low = 0, width_high = 0
    cdef double x_sum = 0, y_sum = 0, z_sum = 0
    for v in range(rows):
        if v > 0:
            swap_rows(scratch)
        row_readings = measure_row(
            &depth[v, 0], &ku[0], kv[v], row_scale[v], &column_scale[0], &up[0], &across[0], has_floor,
            floor_tolerance_mm, max_depth_mm, limit, v > 0, &height[v, 0], scratch, cols,
        )  # fmt: skip
        n_readings += row_readings
        if row_readings:
            if first_row < 0:
                first_row = v
            last_row = v
        tree_row = tree + v * cols
        height_row = &height[v, 0]
        row_x, row_y = scratch.x, scratch.y
        row_width = scratch.width if has_floor else scratch.x
        valid, joins_left, joins_up = scratch.valid, scratch.joins_left, scratch.joins_up
        joins_left_above = scratch.joins_left_above
        for u in range(cols):
            if not valid[u]:
                tree_row[u] = -1
                if run_length:
                    store_run(runs + n_runs, run_first, run_length, height_low, height_high,
                              width_low, width_high, x_sum, y_sum, z_sum)  # fmt: skip
                    n_runs += 1
                    run_length = 0
                continue
            node = <int>(v * cols + u)
            h = height_row[u]
            w = row_width[u]
            x = row_x[u]
            y = row_y[u]
            z = <float>depth[v, u]
            if joins_left[u]:
                # ``root`` still holds the left neighbour's root.  The upper edge is redundant
                # when the left neighbour's upper edge and the row above's edge close the square.
                n_joined += 1
                if joins_up[u] and not (joins_up[u - 1] and joins_left_above[u]):
                    up_root = find_root(tree, node - <int>cols)
                    if up_root < root:
                        tree[root] = up_root
                        root = up_root
                        n_joined += 1
                    elif up_root > root:
                        tree[up_root] = root
                        n_joined += 1
                    set_root(tree, node - <int>cols, root)
                run_length += 1
                if h < height_low:
                    height_low = h
                if h > height_high:
                    height_high = h
                if w < width_low:
                    width_low = w
                if w > width_high:
                    width_high = w
                x_sum += x
                y_sum += y
                z_sum += z
            else:
                if joins_up[u]:
                    root = find_root(tree, node - <int>cols)
                    set_root(tree, node - <int>cols, root)
                    n_joined += 1
                else:
                    root = node
                if run_length:
                    store_run(runs + n_runs, run_first, run_length, height_low, height_high,
                              width_low, width_high, x_sum, y_sum, z_sum)  # fmt: skip
                    n_runs += 1
                run_first = node
                run_length = 1
                height_low = h
                height_high = h
                width_low = w
                width_high = w
                x_sum = x
                y_sum = y
                z_sum = z
            n_valid += 1
            tree_row[u] = root
        if run_length:  # a run ends with its row
            store_run(runs + n_runs, run_first, run_length, height_low, height_high,
                      width_low, width_high, x_sum, y_sum, z_sum)  # fmt: skip
            n_runs += 1
            run_length = 0
    counts[0] = n_readings
    counts[1] = n_valid
    counts[2] = n_joined
    counts[3] = first_row
    counts[4] = last_row
    return n_runs


cdef Py_ssize_t reduce_runs(
    const Run *runs,
    Py_ssize_t n_runs,
    int *tree,
    Py_ssize_t cols,
    long long[::1] pixel_count,
    int[:, ::1] box,
    float[:, ::1] extents,
    double[:, ::1] sums,
) noexcept nogil:
    """The run pass: number the domains, reduce their statistics, label their pixels; returns
    the number of domains."""
    cdef Py_ssize_t i, p, next_label = 0
    cdef int parent, label, row, first_column, last_column
    cdef const Run *run
    for i in range(n_runs):
        run = runs + i
        parent = tree[run.first]
        row = <int>(run.first // cols)
        first_column = <int>(run.first - row * cols)
        last_column = first_column + run.length - 1
        if parent == run.first:
            label = <int>next_label
            next_label += 1
            pixel_count[label] = run.length
            box[label, 0] = first_column
            box[label, 1] = row
            box[label, 2] = last_column
            box[label, 3] = row
            extents[label, 0] = run.height_low
            extents[label, 1] = run.height_high
            extents[label, 2] = run.width_low
            extents[label, 3] = run.width_high
            sums[label, 0] = run.x_sum
            sums[label, 1] = run.y_sum
            sums[label, 2] = run.z_sum
        else:
            label = tree[parent]  # an earlier run's pixel: already its domain's label
            pixel_count[label] += run.length
            if first_column < box[label, 0]:
                box[label, 0] = first_column
            if last_column > box[label, 2]:
                box[label, 2] = last_column
            box[label, 3] = row  # rows only grow
            if run.height_low < extents[label, 0]:
                extents[label, 0] = run.height_low
            if run.height_high > extents[label, 1]:
                extents[label, 1] = run.height_high
            if run.width_low < extents[label, 2]:
                extents[label, 2] = run.width_low
            if run.width_high > extents[label, 3]:
                extents[label, 3] = run.width_high
            sums[label, 0] += run.x_sum
            sums[label, 1] += run.y_sum
            sums[label, 2] += run.z_sum
        for p in range(run.first, run.first + run.length):
            tree[p] = label
    return next_label


def segment(
    const unsigned short[:, ::1] depth,
    const float[::1] ku,
    const float[::1] kv,
    const float[::1] row_scale,
    const float[::1] column_scale,
    const float[::1] up,
    const float[::1] across,
    bint has_floor,
    float floor_tolerance_mm,
    unsigned short max_depth_mm,
    float limit,
    int[:, ::1] labels,
    float[:, ::1] height,
):
    """Label ``depth`` into ``labels`` (-1: no domain) and its heights into ``height``; returns
    ``(n_readings, reading_box, pixel_count, box, extents, sums)`` (see
    ``labelling.label_domains``); ``reading_box`` is ``(x0, y0, x1, y1)`` of the pixels with a
    reading in range (floor included), -1 everywhere when there is none."""
    cdef Py_ssize_t rows = depth.shape[0], cols = depth.shape[1]
    cdef Py_ssize_t n_runs, n_domains, n_labelled = -1
    cdef Py_ssize_t counts[5]
    cdef Py_ssize_t u, first_column = -1, last_column = -1
    cdef long long[::1] pixel_count_view
    cdef int[:, ::1] box_view
    cdef float[:, ::1] extents_view
    cdef double[:, ::1] sums_view
    cdef Rows scratch
    # the worst case, one run per pixel; only the pages holding runs are ever touched
    cdef Run *runs = <Run *>malloc(max(rows * cols, 1) * sizeof(Run))
    cdef float *floats = <float *>malloc(4 * max(cols, 1) * sizeof(float))
    cdef unsigned char *bytes_ = <unsigned char *>calloc(6 * max(cols, 1), 1)
    try:
        if runs == NULL or floats == NULL or bytes_ == NULL:
            raise MemoryError(f"segmentation scratch space for {rows}x{cols} pixels")
        scratch.x, scratch.y, scratch.y_above, scratch.width = floats, floats + cols, floats + 2 * cols, floats + 3 * cols
        scratch.valid, scratch.valid_above = bytes_, bytes_ + cols
        scratch.joins_left, scratch.joins_left_above, scratch.joins_up = bytes_ + 2 * cols, bytes_ + 3 * cols, bytes_ + 4 * cols
        scratch.column_seen = bytes_ + 5 * cols
        with nogil:
            n_runs = link_pixels(
                depth, ku, kv, row_scale, column_scale, up, across, has_floor, floor_tolerance_mm,
                max_depth_mm, limit, &labels[0, 0], height, &scratch, runs, counts,
            )
        for u in range(cols):
            if scratch.column_seen[u]:
                if first_column < 0:
                    first_column = u
                last_column = u
        n_domains = counts[1] - counts[2]
        pixel_count = np.empty(n_domains, dtype=np.int64)
        box = np.empty((n_domains, 4), dtype=np.int32)
        extents = np.empty((n_domains, 4), dtype=np.float32)
        sums = np.empty((n_domains, 3), dtype=np.float64)
        pixel_count_view, box_view, extents_view, sums_view = pixel_count, box, extents, sums
        with nogil:
            n_labelled = reduce_runs(
                runs, n_runs, &labels[0, 0], cols, pixel_count_view, box_view, extents_view, sums_view
            )
    finally:
        free(runs)
        free(floats)
        free(bytes_)
    if n_labelled != n_domains:
        raise AssertionError(f"segmentation kernel: {n_labelled} domains labelled, {n_domains} counted")
    return counts[0], (first_column, counts[3], last_column, counts[4]), pixel_count, box, extents, sums
