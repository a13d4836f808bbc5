# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""Compiled gather of a domain's colour-table rows (paper §4.1, steps 2-4 by table look-up).

``colour.fuzzy_colour_histogram`` sums, chunk by chunk, the membership rows of the pixels'
table cells with one matrix-vector product per chunk.  These loops fill a chunk's rows straight
from the frame's colour image and the domain's mask (or from an ``(K, 3)`` pixel array), in the
pixels' raster order, with the cell index of ``colour.lut_flat_index``: what numpy did with a
boolean selection of the pixels (~30 ns a pixel for a three-channel crop), an index array and
``np.take``.  The products and sums stay in numpy, so the histogram is bit-identical
(``tests/test_colour_kernel.py``).
"""

import numpy as np

# Raised when the kernels or their outputs change, so that colour.py refuses a stale build.
KERNEL_VERSION = 1

ctypedef fused table_t:
    float
    double


cdef inline Py_ssize_t cell_index(
    unsigned char r, unsigned char g, unsigned char b, Py_ssize_t levels, int shift
) noexcept nogil:
    """``lut_flat_index``: ``(r_i * levels + g_i) * levels + b_i`` with ``c_i = c >> shift``
    for a power-of-two ``levels`` (``shift >= 0``), else ``c * levels // 256``."""
    cdef Py_ssize_t ri, gi, bi
    if shift >= 0:
        ri = r >> shift
        gi = g >> shift
        bi = b >> shift
    else:
        ri = (<Py_ssize_t>r * levels) // 256
        gi = (<Py_ssize_t>g * levels) // 256
        bi = (<Py_ssize_t>b * levels) // 256
    return (ri * levels + gi) * levels + bi


def gather_masked_rows(
    const unsigned char[:, :, :] colour,
    const unsigned char[:, :] mask,
    const table_t[:, ::1] table,
    Py_ssize_t levels,
    int shift,
    Py_ssize_t position,
    table_t[:, ::1] rows,
):
    """Fill ``rows`` with the table rows of the pixels of ``colour`` where ``mask`` is non-zero,
    in raster order, starting at the flat box position ``position``; returns ``(next position,
    rows filled)`` (fewer than ``len(rows)`` only at the end of the box)."""
    cdef Py_ssize_t height = mask.shape[0], width = mask.shape[1], size = height * width
    cdef Py_ssize_t capacity = rows.shape[0], n_bins = table.shape[1], filled = 0, y, x, c
    cdef const unsigned char *pixel
    cdef const table_t *source
    cdef table_t *target
    if colour.shape[0] != height or colour.shape[1] != width or colour.shape[2] != 3:
        raise ValueError(
            f"gather_masked_rows: colour of shape {tuple(colour.shape)[:3]} for a mask of {(height, width)}"
        )
    if rows.shape[1] != n_bins:
        raise ValueError(f"gather_masked_rows: rows of {rows.shape[1]} bins for a table of {n_bins}")
    if colour.strides[2] != 1 or (width > 1 and colour.strides[1] != 3):
        raise ValueError("gather_masked_rows: the colour pixels must be contiguous (R, G, B) triples")
    with nogil:
        while position < size and filled < capacity:
            y = position // width
            x = position - y * width
            if mask[y, x] != 0:
                pixel = &colour[y, x, 0]
                source = &table[cell_index(pixel[0], pixel[1], pixel[2], levels, shift), 0]
                target = &rows[filled, 0]
                for c in range(n_bins):
                    target[c] = source[c]
                filled += 1
            position += 1
    return position, filled


def gather_pixel_rows(
    const unsigned char[:, ::1] pixels,
    const table_t[:, ::1] table,
    Py_ssize_t levels,
    int shift,
    Py_ssize_t start,
    table_t[:, ::1] rows,
):
    """Fill ``rows`` with the table rows of ``pixels[start:start + len(rows)]`` (``(K, 3)`` RGB);
    returns the number filled."""
    cdef Py_ssize_t k = pixels.shape[0], n_bins = table.shape[1], filled, i, c
    cdef const unsigned char *pixel
    cdef const table_t *source
    cdef table_t *target
    if pixels.shape[1] != 3:
        raise ValueError(f"gather_pixel_rows: pixels of shape {tuple(pixels.shape)[:2]}, expected (K, 3)")
    if rows.shape[1] != n_bins:
        raise ValueError(f"gather_pixel_rows: rows of {rows.shape[1]} bins for a table of {n_bins}")
    filled = min(rows.shape[0], max(k - start, 0))
    with nogil:
        for i in range(filled):
            pixel = &pixels[start + i, 0]
            source = &table[cell_index(pixel[0], pixel[1], pixel[2], levels, shift), 0]
            target = &rows[i, 0]
            for c in range(n_bins):
                target[c] = source[c]
    return filled
