# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""Compiled JSON text of a contour: ``[[x,y],[x,y],...]`` written digit by digit.

``results.detection_to_json`` formatted each domain's contour with one C-level ``%`` of all
its numbers (~0.1 us a point, after ``tolist``); this writes the same text straight from the
array (``tests/test_results.py`` checks it against ``json.dumps`` of the nested lists).
"""

from libc.stdlib cimport free, malloc

# Raised when the kernel or its output changes, so that results.py refuses a stale build.
KERNEL_VERSION = 1


cdef inline Py_ssize_t write_int(char *out, long long value) noexcept nogil:
    """Decimal digits of ``value`` (as ``%d``) at ``out``; returns the number of characters."""
    cdef char digits[24]
    cdef Py_ssize_t n = 0, i = 0
    cdef unsigned long long magnitude
    if value < 0:
        out[0] = c'-'
        i = 1
        magnitude = <unsigned long long>(-(value + 1)) + 1  # also for the most negative value
    else:
        magnitude = <unsigned long long>value
    while True:
        digits[n] = <char>(c'0' + magnitude % 10)
        n += 1
        magnitude //= 10
        if magnitude == 0:
            break
    while n > 0:
        n -= 1
        out[i] = digits[n]
        i += 1
    return i


def points_json(const long long[:, ::1] points):
    """``json.dumps(points.tolist(), separators=(",", ":"))`` of an int64 ``(K, 2)`` array."""
    cdef Py_ssize_t k = points.shape[0], i, length = 0
    cdef char *text
    if points.shape[1] != 2:
        raise ValueError(f"points_json: expected shape (K, 2), got ({k}, {points.shape[1]})")
    text = <char *>malloc(k * 44 + 2)
    if text == NULL:
        raise MemoryError("points_json: out of memory")
    try:
        with nogil:
            text[0] = c'['
            length = 1
            for i in range(k):
                if i:
                    text[length] = c','
                    length += 1
                text[length] = c'['
                length += 1
                length += write_int(text + length, points[i, 0])
                text[length] = c','
                length += 1
                length += write_int(text + length, points[i, 1])
                text[length] = c']'
                length += 1
            text[length] = c']'
            length += 1
        return text[:length].decode("ascii")
    finally:
        free(text)
