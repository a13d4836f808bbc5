# cython: language_level=3
"""numpy's float64 summation, for the kernels that must give ``ndarray.sum()`` to the bit
(``_floor.pyx``, ``_fourier.pyx``)."""


cdef inline double pairwise_sum(const double *a, Py_ssize_t n) noexcept nogil:
    """numpy's pairwise summation of float64 (``@TYPE@_pairwise_sum`` in
    ``numpy/_core/src/umath/loops_utils.h.src``): blocks of up to 128 summed by 8 accumulators
    combined as ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))``, larger runs split in
    halves rounded down to a multiple of 8, fewer than 8 summed in order from -0.0.  With the
    reduction's identity (-0.0) added first this is ``a.sum()`` (checked against numpy
    2.4 for 1 to 40000 values in ``tests/test_floor_kernel.py``)."""
    cdef Py_ssize_t i, n2
    cdef double r0, r1, r2, r3, r4, r5, r6, r7, res
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
        i = 8
        while i < n - (n % 8):
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2)
