# cython: language_level=3, boundscheck=False, wraparound=False, initializedcheck=False, cdivision=True
"""Compiled kernels of the person candidates and the person checks (``candidates.py``,
``person_checks.py``, ``heads.py``): each domain's top profile and the head-and-shoulders rule
on it, the cuts between the heads of a domain holding several people, solidity by a
morphological closing, whether a nearer surface hides a domain's lower edge, and where a
detached head rests on its torso.

Only the loops live here; the Python modules validate the inputs, allocate the outputs and
document the rules.  Every kernel gives exactly what the numpy / OpenCV code it replaced gives
(``heads.top_profile`` and ``heads.head_columns``, ``person_checks.solidity``,
the hidden-edge and head-contact code of ``person_checks`` and ``candidates``, kept as
``tests/person_reference.py``): the same float32 and float64
operations in the same order (the build turns floating-point contraction off), the same ties.
``tests/test_person_kernel.py`` checks them on random masks and profiles and on every
candidate domain of the real frames.

The top profile
    Per box column, the first row (from the top) holding the domain, found in one pass down
    the box over the columns still unresolved (a person's box is mostly resolved within its
    upper half).  ``top`` is that pixel's height as float64, ``across`` its position along the
    across axis, ``(a0 ku + a1 kv + a2) z / 1000`` in float32, as numpy evaluates the
    expression, then float64.
The closing
    OpenCV's ``morphologyEx(MORPH_CLOSE)`` with a ``k x k`` square (anchor at ``k // 2``) of
    the mask framed by ``k`` zero pixels equals the closing on an unbounded zero plane: the
    dilation ends at least one pixel inside the frame, so the erosion's border value never
    reaches a pixel that it could keep.  Here the mask's rows are packed into 64-bit words
    (16 labels compared at once with SSE2 where there is SSE2), and the dilation and the
    erosion are each a row pass and a column pass of shifted ORs / ANDs over windows that
    double in length (3 steps for k = 7): about 25 us for a 350 x 400 box instead of ~100 us
    with OpenCV and numpy.
"""

from libc.math cimport INFINITY, NAN, fabs, isfinite, isnan, rint
from libc.stdlib cimport free, malloc
from libc.string cimport memcpy, memset

import numpy as np

# Raised when the kernels or their outputs change, so that heads.py refuses a stale build.
KERNEL_VERSION = 2

ctypedef unsigned long long word_t


cdef extern from *:
    """
    #if defined(__SSE2__) || defined(_M_X64) || (defined(_M_IX86_FP) && _M_IX86_FP >= 2)
    #include <emmintrin.h>
    /* bit i set where p[i] == v, i = 0..15 */
    static inline unsigned int fcm_equal16(const int *p, int v) {
        __m128i key = _mm_set1_epi32(v);
        __m128i a = _mm_cmpeq_epi32(_mm_loadu_si128((const __m128i *)p), key);
        __m128i b = _mm_cmpeq_epi32(_mm_loadu_si128((const __m128i *)(p + 4)), key);
        __m128i c = _mm_cmpeq_epi32(_mm_loadu_si128((const __m128i *)(p + 8)), key);
        __m128i d = _mm_cmpeq_epi32(_mm_loadu_si128((const __m128i *)(p + 12)), key);
        return (unsigned int)_mm_movemask_epi8(_mm_packs_epi16(_mm_packs_epi32(a, b), _mm_packs_epi32(c, d)));
    }
    #else
    static inline unsigned int fcm_equal16(const int *p, int v) {
        unsigned int bits = 0;
        int i;
        for (i = 0; i < 16; i++) bits |= (unsigned int)(p[i] == v) << i;
        return bits;
    }
    #endif
    /* bit i set where p[i] == v, i = 0..63 */
    static inline unsigned long long fcm_equal64(const int *p, int v) {
        return (unsigned long long)fcm_equal16(p, v)
               | ((unsigned long long)fcm_equal16(p + 16, v) << 16)
               | ((unsigned long long)fcm_equal16(p + 32, v) << 32)
               | ((unsigned long long)fcm_equal16(p + 48, v) << 48);
    }
    #if defined(_MSC_VER)
    #include <intrin.h>
    static inline int fcm_ctz(unsigned long long w) { unsigned long i; _BitScanForward64(&i, w); return (int)i; }
    #else
    static inline int fcm_ctz(unsigned long long w) { return __builtin_ctzll(w); }
    #endif
    static inline int fcm_popcount(unsigned long long w) {
        /* SWAR popcount: the baseline x86-64 target has no POPCNT instruction */
        w = w - ((w >> 1) & 0x5555555555555555ULL);
        w = (w & 0x3333333333333333ULL) + ((w >> 2) & 0x3333333333333333ULL);
        w = (w + (w >> 4)) & 0x0F0F0F0F0F0F0F0FULL;
        return (int)((w * 0x0101010101010101ULL) >> 56);
    }
    /* The row windows of the closing, for sizes up to 32: bit x of a row becomes the OR
       (dilation) or AND (erosion) of bits x .. x + size - 1, zeros past the row's end (the
       word after the row is zero), by windows that double in length, each word and its
       successor in registers: the successor's low bits, the only ones used, stay exact for
       size <= 32.  Sizes 5 to 8 (the default 7) take three steps, unrolled. */
    static inline int fcm_steps(int size, int *steps) {
        int n = 0, covered = 1;
        while (covered < size) {
            int s = covered < size - covered ? covered : size - covered;
            steps[n++] = s;
            covered += s;
        }
        return n;
    }
    #define FCM_WINDOW_WORD(OP, lo, hi, s) lo OP (lo >> (s)) | (hi << (64 - (s))); hi OP hi >> (s);
    #define FCM_ROW_WINDOW(OP, STORE)                                                       \
        int k;                                                                              \
        Py_ssize_t i;                                                                       \
        if (n == 3) {                                                                       \
            int s0 = steps[0], s1 = steps[1], s2 = steps[2];                                \
            for (i = 0; i < words; i++) {                                                   \
                unsigned long long lo = row[i], hi = row[i + 1];                            \
                FCM_WINDOW_WORD(OP, lo, hi, s0)                                             \
                FCM_WINDOW_WORD(OP, lo, hi, s1)                                             \
                lo OP (lo >> s2) | (hi << (64 - s2));                                       \
                STORE;                                                                      \
            }                                                                               \
        } else {                                                                            \
            for (i = 0; i < words; i++) {                                                   \
                unsigned long long lo = row[i], hi = row[i + 1];                            \
                for (k = 0; k < n; k++) {                                                   \
                    FCM_WINDOW_WORD(OP, lo, hi, steps[k])                                   \
                }                                                                           \
                STORE;                                                                      \
            }                                                                               \
        }
    /* in place; ascending, so row[i + 1] is read before it is written */
    static void fcm_dilate_row(unsigned long long *row, Py_ssize_t words, const int *steps, int n) {
        FCM_ROW_WINDOW(|=, row[i] = lo)
    }
    /* The last pass of the closing: the erosion along the row, and its set bits counted.
       Compiled twice, with the POPCNT instruction where the CPU has it (x86 with GCC or
       Clang: about a third of the pass saved) and with the SWAR count. */
    #define FCM_ERODE_COUNT_BODY(POPCOUNT)                                                  \
        long long count = 0;                                                                \
        FCM_ROW_WINDOW(&=, count += POPCOUNT(lo))                                           \
        return count;
    #define FCM_COUNT_BODY(POPCOUNT)                                                        \
        long long count = 0;                                                                \
        Py_ssize_t i;                                                                       \
        for (i = 0; i < words; i++) count += POPCOUNT(row[i]);                              \
        return count;
    static long long fcm_erode_count_swar(const unsigned long long *row, Py_ssize_t words, const int *steps, int n) {
        FCM_ERODE_COUNT_BODY(fcm_popcount)
    }
    static long long fcm_count_swar(const unsigned long long *row, Py_ssize_t words) {
        FCM_COUNT_BODY(fcm_popcount)
    }
    #if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
    __attribute__((target("popcnt")))
    static long long fcm_erode_count_popcnt(const unsigned long long *row, Py_ssize_t words, const int *steps, int n) {
        FCM_ERODE_COUNT_BODY(__builtin_popcountll)
    }
    __attribute__((target("popcnt")))
    static long long fcm_count_popcnt(const unsigned long long *row, Py_ssize_t words) {
        FCM_COUNT_BODY(__builtin_popcountll)
    }
    static int fcm_has_popcnt(void) {
        static int known = -1;
        if (known < 0) {
            __builtin_cpu_init();
            known = __builtin_cpu_supports("popcnt") ? 1 : 0;
        }
        return known;
    }
    static long long fcm_erode_count(const unsigned long long *row, Py_ssize_t words, const int *steps, int n) {
        return fcm_has_popcnt() ? fcm_erode_count_popcnt(row, words, steps, n)
                                : fcm_erode_count_swar(row, words, steps, n);
    }
    static long long fcm_count(const unsigned long long *row, Py_ssize_t words) {
        return fcm_has_popcnt() ? fcm_count_popcnt(row, words) : fcm_count_swar(row, words);
    }
    #else
    static long long fcm_erode_count(const unsigned long long *row, Py_ssize_t words, const int *steps, int n) {
        return fcm_erode_count_swar(row, words, steps, n);
    }
    static long long fcm_count(const unsigned long long *row, Py_ssize_t words) {
        return fcm_count_swar(row, words);
    }
    #endif
    """
    unsigned int fcm_equal16(const int *p, int v) noexcept nogil
    word_t fcm_equal64(const int *p, int v) noexcept nogil
    int fcm_popcount(word_t w) noexcept nogil
    int fcm_ctz(word_t w) noexcept nogil  # the lowest set bit of w != 0
    int fcm_steps(int size, int *steps) noexcept nogil  # the doubling windows' steps, <= 8 for size <= 256
    long long fcm_erode_count(const word_t *row, Py_ssize_t words, const int *steps, int n) noexcept nogil
    void fcm_dilate_row(word_t *row, Py_ssize_t words, const int *steps, int n) noexcept nogil
    long long fcm_count(const word_t *row, Py_ssize_t words) noexcept nogil  # the set bits


# Stand-ins for the images that a closing without a top profile does not read.
cdef float[:, ::1] _no_height = np.zeros((1, 1), dtype=np.float32)
cdef unsigned short[:, ::1] _no_depth = np.zeros((1, 1), dtype=np.uint16)
cdef float[::1] _no_ray = np.zeros(1, dtype=np.float32)


ctypedef struct HeadRule:
    double head_depth_m
    double head_low_m
    double head_high_m
    double shoulder_drop_m
    double shoulder_width_m
    double min_gap_m
    double peak_m


ctypedef struct Scratch:
    # one domain's top profile and the head search over it, ``width`` entries each
    double *top
    double *across
    double *tried
    int *pending
    Py_ssize_t *peaks
    Py_ssize_t *heads
    Py_ssize_t width
    # the packed mask of the closing, ``words`` 64-bit words, and the unresolved columns of a
    # top profile taken from it (``width // 64 + 2`` words)
    word_t *bits
    word_t *unresolved
    Py_ssize_t words


cdef int scratch_alloc(Scratch *s, Py_ssize_t width, Py_ssize_t words) noexcept nogil:
    width = max(width, 1)
    words = max(words, 1)
    s.width, s.words = width, words
    s.top = <double *>malloc(3 * width * sizeof(double))
    s.pending = <int *>malloc(width * sizeof(int))
    s.peaks = <Py_ssize_t *>malloc(2 * width * sizeof(Py_ssize_t))
    s.bits = <word_t *>malloc(words * sizeof(word_t))
    s.unresolved = <word_t *>malloc(((width + 63) // 64 + 2) * sizeof(word_t))
    if s.top == NULL or s.pending == NULL or s.peaks == NULL or s.bits == NULL or s.unresolved == NULL:
        return -1
    s.across, s.tried = s.top + width, s.top + 2 * width
    s.heads = s.peaks + width
    return 0


cdef void scratch_free(Scratch *s) noexcept nogil:
    free(s.top)
    free(s.pending)
    free(s.peaks)
    free(s.bits)
    free(s.unresolved)


cdef inline unsigned int equal_bits(const int *row, Py_ssize_t x, Py_ssize_t n, Py_ssize_t cols,
                                    int label) noexcept nogil:
    """Bit ``i`` set where ``row[x + i] == label``, ``i < n <= 16``; reads 16 labels at once
    when they lie inside the row (``cols`` long)."""
    cdef unsigned int bits = 0
    cdef Py_ssize_t i
    if x + 16 <= cols:
        bits = fcm_equal16(row + x, label)
        if n < 16:
            bits &= (1u << n) - 1u
        return bits
    for i in range(n):
        bits |= (<unsigned int>(row[x + i] == label)) << i
    return bits


# --------------------------------------------------------------------------------------------
# the top profile and the head rule (heads.top_profile, heads.head_columns)
# --------------------------------------------------------------------------------------------


cdef inline void profile_point(
    const float[:, ::1] height, const unsigned short[:, ::1] depth, const float[::1] ku,
    const float[::1] kv, float a0, float a1, float a2, Py_ssize_t y, Py_ssize_t x, Py_ssize_t j,
    double *top, double *across,
) noexcept nogil:
    cdef float z = <float>depth[y, x], thousand = 1000.0
    top[j] = <double>height[y, x]
    # numpy: (axis[0] * ku + axis[1] * kv + axis[2]) * z / 1000.0, all float32
    across[j] = <double>((a0 * ku[x] + a1 * kv[y] + a2) * z / thousand)


cdef Py_ssize_t fill_top_profile(
    const int[:, ::1] labels, const float[:, ::1] height, const unsigned short[:, ::1] depth,
    const float[::1] ku, const float[::1] kv, const float *axis, int label,
    Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1,
    double *top, double *across, int *pending,
) noexcept nogil:
    """``top`` and ``across`` of the box columns (-inf and NaN where the domain has none);
    returns how many columns hold the domain.  Down the rows, 16 columns at a time, only
    where a column is still unresolved (``pending``: ``(width + 15) // 16`` bit sets)."""
    cdef Py_ssize_t width = x1 - x0 + 1, left = width, chunks = (width + 15) >> 4, c, j, y
    cdef Py_ssize_t cols = labels.shape[1]
    cdef unsigned int *unresolved = <unsigned int *>pending
    cdef unsigned int found
    cdef const int *row
    cdef float a0 = axis[0], a1 = axis[1], a2 = axis[2]
    for j in range(width):
        top[j] = -INFINITY
        across[j] = NAN
    for c in range(chunks):
        unresolved[c] = 0xFFFFu if 16 * (c + 1) <= width else (1u << (width - 16 * c)) - 1u
    y = y0
    while left > 0 and y <= y1:
        row = &labels[y, 0]
        for c in range(chunks):
            if unresolved[c] == 0:
                continue
            found = equal_bits(row, x0 + 16 * c, min(16, width - 16 * c), cols, label) & unresolved[c]
            if found == 0:
                continue
            unresolved[c] &= ~found
            while found:
                j = 16 * c + fcm_ctz(found)
                found &= found - 1u
                profile_point(height, depth, ku, kv, a0, a1, a2, y, x0 + j, j, top, across)
                left -= 1
        y += 1
    return width - left


cdef double span_m(const double *top, const double *across, Py_ssize_t n, Py_ssize_t column,
                   double level) noexcept nogil:
    """Across extent of the contiguous columns around ``column`` whose top is >= ``level``
    (``heads._span_m``)."""
    cdef Py_ssize_t left = column, right = column + 1, j
    cdef double low = INFINITY, high = -INFINITY, value
    cdef bint seen = False
    while left > 0 and not (top[left - 1] < level):
        left -= 1
    while right < n and not (top[right] < level):
        right += 1
    for j in range(left, right):
        value = across[j]
        if not isnan(value):
            seen = True
            if value < low:
                low = value
            if value > high:
                high = value
    return high - low if seen else 0.0


cdef Py_ssize_t find_heads(
    const double *top, const double *across, Py_ssize_t n, const HeadRule *rule,
    Py_ssize_t max_heads, Py_ssize_t *peaks, double *tried, Py_ssize_t *heads,
) noexcept nogil:
    """``heads.head_columns``: the heads' columns, ascending, in ``heads``; returns their count."""
    cdef Py_ssize_t first = -1, last = -1, finite = 0, n_peaks = 0, n_tried = 0, n_heads = 0
    cdef Py_ssize_t i, j, q, low, high, column
    cdef long long window, half
    cdef double pitch, position, span, value
    cdef bint skip
    for j in range(n):
        if isfinite(top[j]):
            if first < 0:
                first = j
            last = j
            finite += 1
    if finite < 3:
        return 0
    # m per column; the window of the local maxima: max(3, round(peak / max(pitch, 1e-6)) | 1)
    pitch = fabs(across[last] - across[first]) / <double>max(last - first, 1)
    if 1e-6 > pitch:
        pitch = 1e-6
    window = <long long>rint(rule.peak_m / pitch) | 1
    if window < 3:
        window = 3
    half = window // 2
    # maximum_filter1d(mode="constant", cval=-inf): a peak has no higher column within half
    for j in range(n):
        value = top[j]
        if not isfinite(value):
            continue
        low = <Py_ssize_t>max(<long long>0, <long long>j - half)
        high = <Py_ssize_t>min(<long long>(n - 1), <long long>j + half)
        skip = False
        for q in range(low, high + 1):
            if top[q] > value:
                skip = True
                break
        if not skip:
            peaks[n_peaks] = j
            n_peaks += 1
    # highest first, ties left to right (argsort(-top, kind="stable"))
    for i in range(1, n_peaks):
        column = peaks[i]
        j = i
        while j > 0 and top[peaks[j - 1]] < top[column]:
            peaks[j] = peaks[j - 1]
            j -= 1
        peaks[j] = column
    for i in range(n_peaks):
        column = peaks[i]
        position = across[column]
        skip = False
        for q in range(n_tried):
            if fabs(position - tried[q]) < rule.peak_m:
                skip = True
                break
        if skip:
            continue
        tried[n_tried] = position
        n_tried += 1
        for q in range(n_heads):
            if fabs(position - across[heads[q]]) < rule.min_gap_m:
                skip = True
                break
        if skip:
            continue
        span = span_m(top, across, n, column, top[column] - 1000.0 * rule.head_depth_m)
        if not (rule.head_low_m <= span and span <= rule.head_high_m):
            continue
        if span_m(top, across, n, column, top[column] - 1000.0 * rule.shoulder_drop_m) >= rule.shoulder_width_m:
            heads[n_heads] = column
            n_heads += 1
            if n_heads >= max_heads:
                break
    for i in range(1, n_heads):
        column = heads[i]
        j = i
        while j > 0 and heads[j - 1] > column:
            heads[j] = heads[j - 1]
            j -= 1
        heads[j] = column
    return n_heads


cdef Py_ssize_t cut_columns(
    const double *top, const double *across, const Py_ssize_t *heads, Py_ssize_t n_heads,
    double valley_drop_m, Py_ssize_t *cuts,
) noexcept nogil:
    """``candidates._cut_columns`` after the head search: between two neighbouring heads with a
    valley ``valley_drop_m`` below the lower one, the column nearest halfway along the across
    axis (the first of equals); returns the number of cuts."""
    cdef Py_ssize_t k, j, left, right, best, n_cuts = 0
    cdef double lowest, floor_, halfway, distance, best_distance
    for k in range(n_heads - 1):
        left, right = heads[k], heads[k + 1]
        if right - left < 2:
            continue
        lowest = INFINITY
        for j in range(left + 1, right):
            if top[j] < lowest:
                lowest = top[j]
        floor_ = min(top[left], top[right]) - 1000.0 * valley_drop_m
        if lowest > floor_:
            continue
        halfway = 0.5 * (across[left] + across[right])
        best = -1
        best_distance = INFINITY
        for j in range(left + 1, right):
            if isfinite(across[j]):
                distance = fabs(across[j] - halfway)
                if best < 0 or distance < best_distance:
                    best, best_distance = j, distance
        if best >= 0:
            cuts[n_cuts] = best
            n_cuts += 1
    return n_cuts


# --------------------------------------------------------------------------------------------
# the closing (person_checks.solidity)
# --------------------------------------------------------------------------------------------


cdef inline word_t shifted_down(const word_t *row, Py_ssize_t words, Py_ssize_t i, Py_ssize_t s) noexcept nogil:
    """Word ``i`` of the row whose bit ``x`` is bit ``x + s`` of ``row`` (zeros past its end)."""
    cdef Py_ssize_t q = i + (s >> 6)
    cdef int r = <int>(s & 63)
    cdef word_t value = 0
    if q < words:
        value = row[q] >> r
        if r and q + 1 < words:
            value |= row[q + 1] << (64 - r)
    return value


cdef void window_rows(word_t *row, Py_ssize_t words, Py_ssize_t size, bint dilate) noexcept nogil:
    """In place: bit ``x`` becomes the OR (``dilate``) or AND of bits ``x .. x + size - 1``,
    zeros past the row's end (``row[words]`` is a zero word), by windows of doubling length."""
    cdef Py_ssize_t covered = 1, step, i
    cdef int shift, back
    cdef int steps[8]
    cdef int n
    if size <= 32 and dilate:
        n = fcm_steps(<int>size, steps)
        fcm_dilate_row(row, words, steps, n)  # one pass, in C beside fcm_erode_count
        return
    while covered < size:
        step = min(covered, size - covered)
        if step < 64:
            # ascending: row[i + 1] is read before it is written
            shift, back = <int>step, 64 - <int>step
            if dilate:
                for i in range(words):
                    row[i] |= (row[i] >> shift) | (row[i + 1] << back)
            else:
                for i in range(words):
                    row[i] &= (row[i] >> shift) | (row[i + 1] << back)
        else:
            for i in range(words):
                if dilate:
                    row[i] |= shifted_down(row, words, i, step)
                else:
                    row[i] &= shifted_down(row, words, i, step)
        covered += step


cdef void window_columns(word_t *bits, Py_ssize_t first, Py_ssize_t rows, Py_ssize_t stride,
                         Py_ssize_t size, bint dilate) noexcept nogil:
    """In place: row ``y`` (``first <= y < rows``) becomes the OR (``dilate``) or AND of rows
    ``y .. y + size - 1`` (zero rows past the last), by windows of doubling length; the rows
    before ``first`` are left as they are (zero, for the caller)."""
    cdef Py_ssize_t covered = 1, step, y, i
    cdef word_t *row
    cdef const word_t *other
    while covered < size:
        step = min(covered, size - covered)
        for y in range(first, max(rows - step, first)):  # ascending: row y + step is not yet written
            row = bits + y * stride
            other = row + step * stride
            if dilate:
                for i in range(stride):
                    row[i] |= other[i]
            else:
                for i in range(stride):
                    row[i] &= other[i]
        if not dilate:
            y = max(rows - step, first)
            memset(bits + y * stride, 0, (rows - y) * stride * sizeof(word_t))
        covered += step


cdef Py_ssize_t closing_pixels(word_t *bits, Py_ssize_t rows, Py_ssize_t stride, Py_ssize_t size,
                               bint dilated) noexcept nogil:
    """Pixels of the closing by a ``size`` square of the packed image ``bits`` (modified in
    place, laid out by :func:`geometry`; its rows already dilated along the row when
    ``dilated``): dilation, then erosion, each a row and a column pass.

    The windows run from each pixel right and down (``x .. x + size - 1``) instead of round
    the anchor (``size // 2``, as OpenCV anchors the square): the dilation is then the anchored
    one moved by the anchor up and left, the erosion moves it again, and the closing is
    OpenCV's moved by twice the anchor, which changes no count as long as nothing leaves the
    frame.  Nothing moves right or down, and nothing moves more than ``size - 1`` pixels up
    or left: :func:`geometry` leaves that margin above and left of the mask and none below or
    right.  OpenCV frames its image with ``size`` zero pixels first (``solidity``), so its
    closing is the closing on an unbounded zero plane too: the dilation ends at least one
    pixel inside that frame, and the erosion's border value (255) never reaches a pixel it
    could keep."""
    cdef Py_ssize_t words = stride - 1, y, i, count = 0, last
    cdef int steps[8]
    cdef int n = fcm_steps(<int>min(size, 32), steps)
    if not dilated:
        for y in range(rows):
            window_rows(bits + y * stride, words, size, True)
    window_columns(bits, 0, rows, stride, size, True)
    window_columns(bits, 0, rows, stride, size, False)
    last = max(rows - size + 1, 0)  # the erosion's last rows are empty
    if size <= 32:
        for y in range(last):
            count += fcm_erode_count(bits + y * stride, words, steps, n)
        return count
    for y in range(last):
        window_rows(bits + y * stride, words, size, False)
    for i in range(last * stride):
        count += fcm_popcount(bits[i])
    return count


cdef inline void geometry(Py_ssize_t height, Py_ssize_t width, Py_ssize_t size,
                          Py_ssize_t *rows, Py_ssize_t *stride, Py_ssize_t *left) noexcept nogil:
    """The packed frame of a ``height x width`` box for a closing by a ``size`` square:
    ``size - 1`` zero rows above the box's, ``left`` zero words (at least ``size - 1`` bits)
    before each row's, so that box column ``j`` is bit ``j % 64`` of word ``left + j // 64``,
    and a zero word after them, which the row shifts read (``stride`` words per row)."""
    left[0] = (size - 1 + 63) >> 6
    rows[0] = height + size - 1
    stride[0] = left[0] + ((width + 63) >> 6) + 1


cdef Py_ssize_t pack_label(
    const int[:, ::1] labels, int label, Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1,
    word_t *bits, Py_ssize_t stride, Py_ssize_t left_words, Py_ssize_t top_rows, bint dilate,
    Py_ssize_t size, const float[:, ::1] height, const unsigned short[:, ::1] depth,
    const float[::1] ku, const float[::1] kv, const float *axis, double *top, double *across,
    word_t *unresolved,
) noexcept nogil:
    """``labels == label`` over the box into the frame ``bits`` of :func:`geometry` (box pixel
    ``(r, j)`` at row ``top_rows + r``, word ``left_words + j // 64``, bit ``j % 64``; the
    margins zeroed); returns the pixel count.  While each row is in cache: when ``top`` is
    given, the box columns it resolves get their top profile point (:func:`fill_top_profile`'s
    ``top`` and ``across``; ``unresolved``: scratch of ``stride`` words), then the row is
    dilated along the row by a ``size`` window when ``dilate``."""
    cdef Py_ssize_t width = x1 - x0 + 1, rows = y1 - y0 + 1, cols = labels.shape[1]
    cdef Py_ssize_t chunks = (width + 63) >> 6, words = stride - 1, y, i, j, q, count = 0, left = 0
    cdef const int *row
    cdef word_t *out
    cdef word_t word, found
    cdef float a0 = 0, a1 = 0, a2 = 0
    cdef int steps[8]
    cdef int n_steps = fcm_steps(<int>min(size, 32), steps)
    memset(bits, 0, top_rows * stride * sizeof(word_t))
    if top != NULL:
        a0, a1, a2 = axis[0], axis[1], axis[2]
        left = width
        for j in range(width):
            top[j] = -INFINITY
            across[j] = NAN
        memset(unresolved, 0, stride * sizeof(word_t))
        for q in range(chunks):
            unresolved[left_words + q] = ~(<word_t>0) if 64 * (q + 1) <= width else (
                ((<word_t>1) << (width - 64 * q)) - 1)
    for y in range(rows):
        row = &labels[y0 + y, 0]
        out = bits + (top_rows + y) * stride
        for i in range(left_words):
            out[i] = 0
        out[words] = 0
        for q in range(width >> 6):  # 64 labels at a time, 16 per SSE2 compare
            out[left_words + q] = fcm_equal64(row + x0 + 64 * q, label)
        for q in range(width >> 6, chunks):  # the last, partial word
            j = 64 * q
            word = <word_t>equal_bits(row, x0 + j, min(16, width - j), cols, label)
            if j + 16 < width:
                word |= (<word_t>equal_bits(row, x0 + j + 16, min(16, width - j - 16), cols, label)) << 16
            if j + 32 < width:
                word |= (<word_t>equal_bits(row, x0 + j + 32, min(16, width - j - 32), cols, label)) << 32
            if j + 48 < width:
                word |= (<word_t>equal_bits(row, x0 + j + 48, min(16, width - j - 48), cols, label)) << 48
            out[left_words + q] = word
        count += fcm_count(out + left_words, chunks)
        if left > 0:
            for q in range(chunks):
                found = out[left_words + q] & unresolved[left_words + q]
                if found == 0:
                    continue
                unresolved[left_words + q] &= ~found
                while found:
                    j = 64 * q + fcm_ctz(found)
                    found &= found - 1
                    profile_point(height, depth, ku, kv, a0, a1, a2, y0 + y, x0 + j, j, top, across)
                    left -= 1
        if dilate:
            if size <= 32:
                fcm_dilate_row(out, words, steps, n_steps)
            else:
                window_rows(out, words, size, True)
    return count


# --------------------------------------------------------------------------------------------
# a nearer surface below (person_checks; reference: tests/person_reference._hidden_below)
# and a head's torso (candidates)
# --------------------------------------------------------------------------------------------


cdef Py_ssize_t lowest_rows(
    const int[:, ::1] labels, int label, Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1,
    int *lowest, int *pending,
) noexcept nogil:
    """Per box column, the image row of the domain's lowest pixel (-1 where none); returns the
    number of columns holding the domain."""
    cdef Py_ssize_t width = x1 - x0 + 1, left = width, i, j, y
    cdef const int *row
    for j in range(width):
        lowest[j] = -1
        pending[j] = <int>j
    y = y1
    while left > 0 and y >= y0:
        row = &labels[y, x0]
        i = 0
        while i < left:
            j = pending[i]
            if row[j] == label:
                lowest[j] = <int>y
                left -= 1
                pending[i] = pending[left]
            else:
                i += 1
        y -= 1
    return width - left


cdef bint hidden_below_of(
    const int[:, ::1] labels, const unsigned short[:, ::1] depth, int label,
    Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1,
    int steps, double nearer_mm, double share, int *lowest, int *pending,
) noexcept nogil:
    """Whether, below at least ``share`` of the domain's lowest pixels, a pixel within ``steps``
    rows reads ``nearer_mm`` nearer (``tests/person_reference._hidden_below``)."""
    cdef Py_ssize_t rows = depth.shape[0], width = x1 - x0 + 1, columns, hidden = 0, j, s, below
    cdef double own
    cdef int other
    columns = lowest_rows(labels, label, x0, y0, x1, y1, lowest, pending)
    if columns == 0:
        return False
    for j in range(width):
        if lowest[j] < 0:
            continue
        own = <double>(<int>depth[lowest[j], x0 + j]) - nearer_mm
        for s in range(1, steps + 1):
            below = min(lowest[j] + s, rows - 1)
            other = depth[below, x0 + j]
            if other > 0 and other < own:
                hidden += 1
                break
    return <double>hidden / <double>columns >= share


# --------------------------------------------------------------------------------------------
# entry points
# --------------------------------------------------------------------------------------------


cdef _check_image(str name, object array, Py_ssize_t rows, Py_ssize_t cols):
    if tuple(array.shape) != (rows, cols):
        raise ValueError(f"{name}: shape {tuple(array.shape)}, expected {(rows, cols)}")


cdef _check_box(Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1, Py_ssize_t rows, Py_ssize_t cols):
    if not (0 <= x0 <= x1 < cols and 0 <= y0 <= y1 < rows):
        raise ValueError(f"box {(x0, y0, x1, y1)} is not inside the {rows}x{cols} image")


cdef HeadRule make_rule(tuple rule):
    cdef HeadRule r
    r.head_depth_m, r.head_low_m, r.head_high_m, r.shoulder_drop_m, r.shoulder_width_m, r.min_gap_m, r.peak_m = rule
    return r


def top_profile(
    const int[:, ::1] labels, const float[:, ::1] height, const unsigned short[:, ::1] depth,
    const float[::1] ku, const float[::1] kv, const float[::1] axis, int label,
    Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1,
    double[::1] top, double[::1] across,
):
    """Fill ``top`` and ``across`` (``x1 - x0 + 1`` entries each) with the top profile of
    domain ``label`` in the box; returns the number of columns holding it."""
    cdef Py_ssize_t rows = labels.shape[0], cols = labels.shape[1], width = x1 - x0 + 1, found
    _check_box(x0, y0, x1, y1, rows, cols)
    _check_image("height", height, rows, cols)
    _check_image("depth", depth, rows, cols)
    if ku.shape[0] != cols or kv.shape[0] != rows or axis.shape[0] != 3:
        raise ValueError("ku, kv, axis: expected (W,), (H,), (3,)")
    if top.shape[0] != width or across.shape[0] != width:
        raise ValueError(f"top, across: expected {width} entries")
    cdef int *pending = <int *>malloc(width * sizeof(int))
    if pending == NULL:
        raise MemoryError()
    with nogil:
        found = fill_top_profile(labels, height, depth, ku, kv, &axis[0], label, x0, y0, x1, y1,
                                 &top[0], &across[0], pending)
    free(pending)
    return found


def head_columns(const double[::1] top, const double[::1] across, tuple rule, Py_ssize_t max_heads):
    """The heads' columns on a top profile, ascending (``heads.head_columns``); ``rule`` is
    ``(head_depth_m, head_low_m, head_high_m, shoulder_drop_m, shoulder_width_m, min_gap_m,
    peak_m)``."""
    cdef Py_ssize_t n = top.shape[0], found, i
    cdef HeadRule r = make_rule(rule)
    if across.shape[0] != n:
        raise ValueError(f"across: {across.shape[0]} entries, expected {n}")
    if max_heads < 1 or n == 0:
        return []
    cdef Scratch s
    if scratch_alloc(&s, n, 1) != 0:
        scratch_free(&s)
        raise MemoryError()
    with nogil:
        found = find_heads(&top[0], &across[0], n, &r, max_heads, s.peaks, s.tried, s.heads)
    heads = [int(s.heads[i]) for i in range(found)]
    scratch_free(&s)
    return heads


def split_cuts(
    const int[:, ::1] labels, const float[:, ::1] height, const unsigned short[:, ::1] depth,
    const float[::1] ku, const float[::1] kv, const float[::1] axis,
    const long long[::1] domains, const long long[:, :] box,
    tuple rule, Py_ssize_t max_heads, double valley_drop_m,
):
    """For every domain ``domains[i]`` (its label, and its index into the statistics' ``box``,
    ``(x0, y0, x1, y1)`` rows), the box columns at which to cut it into people
    (``candidates._cut_columns`` on its top profile): a list of lists, empty for a domain with
    fewer than two heads."""
    cdef Py_ssize_t rows = labels.shape[0], cols = labels.shape[1], n = domains.shape[0]
    cdef Py_ssize_t i, c, k, width, widest = 1, n_heads, n_cuts
    cdef Py_ssize_t x0, y0, x1, y1
    cdef HeadRule r = make_rule(rule)
    cdef Scratch s
    _check_image("height", height, rows, cols)
    _check_image("depth", depth, rows, cols)
    if ku.shape[0] != cols or kv.shape[0] != rows or axis.shape[0] != 3:
        raise ValueError("ku, kv, axis: expected (W,), (H,), (3,)")
    if box.shape[1] != 4:
        raise ValueError(f"box: shape {tuple(box.shape)[:2]}, expected (n, 4)")
    for i in range(n):
        if not 0 <= domains[i] < box.shape[0]:
            raise ValueError(f"domain {domains[i]} has no box (0 .. {box.shape[0] - 1})")
        c = domains[i]
        _check_box(box[c, 0], box[c, 1], box[c, 2], box[c, 3], rows, cols)
        widest = max(widest, box[c, 2] - box[c, 0] + 1)
    if scratch_alloc(&s, widest, 1) != 0:
        scratch_free(&s)
        raise MemoryError()
    result = []
    try:
        for i in range(n):
            c = domains[i]
            x0, y0, x1, y1 = box[c, 0], box[c, 1], box[c, 2], box[c, 3]
            width = x1 - x0 + 1
            with nogil:
                fill_top_profile(labels, height, depth, ku, kv, &axis[0], <int>domains[i],
                                 x0, y0, x1, y1, s.top, s.across, s.pending)
                n_heads = find_heads(s.top, s.across, width, &r, max_heads, s.peaks, s.tried, s.heads)
                # the cuts overwrite the peaks, which are no longer needed
                n_cuts = cut_columns(s.top, s.across, s.heads, n_heads, valley_drop_m, s.peaks)
            result.append([int(s.peaks[k]) for k in range(n_cuts)])
    finally:
        scratch_free(&s)
    return result


def label_closing(const int[:, ::1] labels, int label, Py_ssize_t x0, Py_ssize_t y0,
                  Py_ssize_t x1, Py_ssize_t y1, Py_ssize_t size):
    """``(pixels, closed)``: the pixels of ``labels == label`` in the box and those of their
    closing by a ``size`` square."""
    cdef Py_ssize_t rows, stride, left, pixels, closed
    _check_box(x0, y0, x1, y1, labels.shape[0], labels.shape[1])
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size}")
    geometry(y1 - y0 + 1, x1 - x0 + 1, size, &rows, &stride, &left)
    cdef word_t *bits = <word_t *>malloc(rows * stride * sizeof(word_t))
    if bits == NULL:
        raise MemoryError()
    with nogil:
        pixels = pack_label(labels, label, x0, y0, x1, y1, bits, stride, left, size - 1, True, size,
                            _no_height, _no_depth, _no_ray, _no_ray, NULL, NULL, NULL, NULL)
        closed = closing_pixels(bits, rows, stride, size, True)
    free(bits)
    return int(pixels), int(closed)


def mask_closing(const unsigned char[:, :] mask, Py_ssize_t size):
    """``(pixels, closed)`` of a mask (non-zero = set): its pixels and those of its closing by a
    ``size`` square."""
    cdef Py_ssize_t height = mask.shape[0], width = mask.shape[1], rows, stride, left, pixels = 0, closed
    cdef Py_ssize_t y, x, position
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size}")
    if height == 0 or width == 0:
        return 0, 0
    geometry(height, width, size, &rows, &stride, &left)
    cdef word_t *bits = <word_t *>malloc(rows * stride * sizeof(word_t))
    if bits == NULL:
        raise MemoryError()
    with nogil:
        memset(bits, 0, rows * stride * sizeof(word_t))
        for y in range(height):
            for x in range(width):
                if mask[y, x]:
                    pixels += 1
                    position = 64 * left + x
                    bits[(size - 1 + y) * stride + (position >> 6)] |= (<word_t>1) << (position & 63)
        closed = closing_pixels(bits, rows, stride, size, False)
    free(bits)
    return int(pixels), int(closed)


def hidden_below(
    const int[:, ::1] labels, const unsigned short[:, ::1] depth, int label,
    Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1, int steps, double nearer_mm, double share,
):
    """``tests/person_reference._hidden_below`` of domain ``label`` in the box."""
    cdef Py_ssize_t width = x1 - x0 + 1
    cdef bint hidden
    _check_box(x0, y0, x1, y1, labels.shape[0], labels.shape[1])
    _check_image("depth", depth, labels.shape[0], labels.shape[1])
    cdef int *scratch = <int *>malloc(2 * width * sizeof(int))
    if scratch == NULL:
        raise MemoryError()
    with nogil:
        hidden = hidden_below_of(labels, depth, label, x0, y0, x1, y1, steps, nearer_mm, share,
                                 scratch, scratch + width)
    free(scratch)
    return bool(hidden)


def check_domains(
    const int[:, ::1] labels, const float[:, ::1] height, const unsigned short[:, ::1] depth,
    const float[::1] ku, const float[::1] kv, const float[::1] axis,
    const long long[::1] candidates, const long long[:] domain, const long long[:, :] box,
    const double[:] height_min, double support_mm, Py_ssize_t view_limit,
    double min_solidity, Py_ssize_t closing_px, bint check_head, tuple rule,
    int hidden_px, double hidden_mm, double hidden_share,
):
    """The person checks of the domains ``candidates`` (indices into the statistics ``domain``,
    ``box`` and ``height_min``), in order (``person_checks.person_checks``): an int8 array,
    1 where the solidity is below ``min_solidity`` (no check when it is < 0), else 2 where the
    domain floats (its lowest point more than ``support_mm`` above the floor, NaN: no check,
    its box ending above row ``view_limit``, and no nearer surface hiding its lower edge),
    else 3 where ``check_head`` and its top profile shows no head, else 0."""
    cdef Py_ssize_t rows = labels.shape[0], cols = labels.shape[1], n = candidates.shape[0]
    cdef Py_ssize_t n_stats = domain.shape[0]
    cdef Py_ssize_t i, c, widest = 1, words = 1, packed_rows, packed_stride, packed_left, pixels, closed
    cdef Py_ssize_t x0, y0, x1, y1, width
    cdef int label
    cdef signed char reason
    cdef bint profiled, may_float
    cdef HeadRule r = make_rule(rule)
    cdef Scratch s
    _check_image("height", height, rows, cols)
    _check_image("depth", depth, rows, cols)
    if ku.shape[0] != cols or kv.shape[0] != rows or axis.shape[0] != 3:
        raise ValueError("ku, kv, axis: expected (W,), (H,), (3,)")
    if box.shape[0] != n_stats or box.shape[1] != 4 or height_min.shape[0] != n_stats:
        raise ValueError(f"box, height_min: expected ({n_stats}, 4), ({n_stats},)")
    if closing_px < 1:
        raise ValueError(f"closing_px must be >= 1, got {closing_px}")
    for i in range(n):
        c = candidates[i]
        if not 0 <= c < n_stats:
            raise ValueError(f"candidate {c} is not a domain (0 .. {n_stats - 1})")
        x0, y0, x1, y1 = box[c, 0], box[c, 1], box[c, 2], box[c, 3]
        _check_box(x0, y0, x1, y1, rows, cols)
        widest = max(widest, x1 - x0 + 1)
        geometry(y1 - y0 + 1, x1 - x0 + 1, closing_px, &packed_rows, &packed_stride, &packed_left)
        words = max(words, packed_rows * packed_stride)
    reasons = np.zeros(n, dtype=np.int8)
    cdef signed char[::1] out = reasons
    if n == 0:
        return reasons
    if scratch_alloc(&s, widest + 64 * ((closing_px + 62) // 64), words if min_solidity >= 0 else 1) != 0:
        scratch_free(&s)
        raise MemoryError()
    with nogil:
        for i in range(n):
            c = candidates[i]
            x0, y0, x1, y1 = box[c, 0], box[c, 1], box[c, 2], box[c, 3]
            width = x1 - x0 + 1
            label = <int>domain[c]
            reason = 0
            profiled = False
            if min_solidity >= 0:
                geometry(y1 - y0 + 1, width, closing_px, &packed_rows, &packed_stride, &packed_left)
                # the mask, the top profile from it (before the dilation) and the closing
                pixels = pack_label(
                    labels, label, x0, y0, x1, y1, s.bits, packed_stride, packed_left, closing_px - 1,
                    True, closing_px, height, depth, ku, kv, &axis[0], s.top if check_head else NULL,
                    s.across, s.unresolved,
                )
                profiled = check_head
                closed = closing_pixels(s.bits, packed_rows, packed_stride, closing_px, True)
                if <double>pixels / <double>max(closed, 1) < min_solidity:
                    reason = 1
            # numpy: height_min > 1000 * check_support_m and y1 < view_bottom - border_px
            may_float = height_min[c] > support_mm and y1 < view_limit
            if reason == 0 and may_float and not hidden_below_of(
                labels, depth, label, x0, y0, x1, y1, hidden_px, hidden_mm, hidden_share,
                <int *>s.peaks, s.pending,
            ):
                reason = 2
            if reason == 0 and check_head:
                if not profiled:
                    fill_top_profile(labels, height, depth, ku, kv, &axis[0], label, x0, y0, x1, y1,
                                     s.top, s.across, s.pending)
                if find_heads(s.top, s.across, width, &r, 1, s.peaks, s.tried, s.heads) == 0:
                    reason = 3
            out[i] = reason
    scratch_free(&s)
    return reasons


# --------------------------------------------------------------------------------------------
# the selections on the domains' statistics (candidates._head_sized, split_people, size_gate)
# --------------------------------------------------------------------------------------------


cdef _check_stats(Py_ssize_t n, object pixel_count, object box, tuple extents):
    if pixel_count.shape[0] != n or tuple(box.shape) != (n, 4):
        raise ValueError(f"pixel_count, box: expected ({n},), ({n}, 4)")
    for extent in extents:
        if extent.shape[0] != n:
            raise ValueError(f"extents: expected {n} entries each")


def head_sized(
    const long long[:] pixel_count, const long long[:, :] box,
    const double[:] height_min, const double[:] height_max,
    const double[:] width_min, const double[:] width_max,
    long long min_pixels, double height_low, double height_high, double width_low, double width_high,
):
    """``candidates._head_sized``: the domains of at least ``min_pixels`` pixels whose height
    and width (``(max - min) / 1000.0``, m) lie in the ranges and that fill half their box
    (``2 pixels >= box area``), ascending (an int64 array)."""
    cdef Py_ssize_t n = pixel_count.shape[0], i, count = 0
    cdef double tall, wide
    cdef long long area
    _check_stats(n, pixel_count, box, (height_min, height_max, width_min, width_max))
    cdef long long *found = <long long *>malloc(max(n, 1) * sizeof(long long))
    if found == NULL:
        raise MemoryError()
    with nogil:
        for i in range(n):
            if pixel_count[i] < min_pixels:
                continue
            tall = (height_max[i] - height_min[i]) / 1000.0
            wide = (width_max[i] - width_min[i]) / 1000.0
            area = (box[i, 2] - box[i, 0] + 1) * (box[i, 3] - box[i, 1] + 1)
            if (tall >= height_low and tall <= height_high and wide >= width_low and wide <= width_high
                    and 2 * pixel_count[i] >= area):
                found[count] = i
                count += 1
    result = np.array(<long long[:count]>found, dtype=np.int64) if count else np.zeros(0, dtype=np.int64)
    free(found)
    return result


def split_candidates(
    const long long[:] pixel_count, const long long[:, :] box,
    const double[:] height_min, const double[:] height_max,
    const double[:] width_min, const double[:] width_max, const double[:, ::1] point_sum,
    double fx, double fy, long long min_pixels, double min_area_m2, double min_height_m,
    double max_height_m, double min_width_m, double max_width_m,
):
    """``candidates.split_people``'s candidates: at least ``min_pixels`` pixels, an area
    ``pixels * (z / fx) * (z / fy)`` (``z = point_sum_z / max(pixels, 1) / 1000.0``, m) of at
    least ``min_area_m2``, height and width in the ranges; ascending (an int64 array)."""
    cdef Py_ssize_t n = pixel_count.shape[0], i, count = 0
    cdef double tall, wide, z, area
    _check_stats(n, pixel_count, box, (height_min, height_max, width_min, width_max, point_sum))
    if point_sum.shape[1] != 3:
        raise ValueError("point_sum: expected (n, 3)")
    cdef long long *found = <long long *>malloc(max(n, 1) * sizeof(long long))
    if found == NULL:
        raise MemoryError()
    with nogil:
        for i in range(n):
            if pixel_count[i] < min_pixels:
                continue
            tall = (height_max[i] - height_min[i]) / 1000.0
            wide = (width_max[i] - width_min[i]) / 1000.0
            z = point_sum[i, 2] / <double>max(pixel_count[i], 1) / 1000.0
            area = <double>pixel_count[i] * (z / fx) * (z / fy)
            if (area >= min_area_m2 and tall >= min_height_m and tall <= max_height_m
                    and wide >= min_width_m and wide <= max_width_m):
                found[count] = i
                count += 1
    result = np.array(<long long[:count]>found, dtype=np.int64) if count else np.zeros(0, dtype=np.int64)
    free(found)
    return result


cdef int by_size(const void *a, const void *b) noexcept nogil:
    """Larger pixel count first, then the smaller index: ``(-count, index)`` pairs ascending."""
    cdef const long long *x = <const long long *>a
    cdef const long long *y = <const long long *>b
    if x[0] != y[0]:
        return -1 if x[0] < y[0] else 1
    return -1 if x[1] < y[1] else (1 if x[1] > y[1] else 0)


cdef extern from "stdlib.h":
    void qsort(void *base, size_t count, size_t size, int (*compare)(const void *, const void *) noexcept nogil) noexcept nogil


def size_gate(
    const long long[:] pixel_count, const long long[:, :] box,
    const double[:] height_min, const double[:] height_max,
    const double[:] width_min, const double[:] width_max,
    long long view_x0, long long view_y0, long long view_x1, long long view_y1, long long margin,
    long long min_pixels, double min_height_m, double min_height_cut_m, double max_height_m,
    double min_width_m, double min_width_cut_m, double max_width_m,
):
    """``gating.size_gate``: the domains of at least ``min_pixels`` pixels whose height and
    width (``(max - min) / 1000.0``, m) lie within the limits, the minima ``*_cut_m`` for a
    domain cut by the view (its box within ``margin`` of the view's, vertically for the
    height, sideways for the width), largest first and ties in index order (an int64 array)."""
    cdef Py_ssize_t n = pixel_count.shape[0], i, count = 0
    cdef double tall, wide, low_height, low_width
    _check_stats(n, pixel_count, box, (height_min, height_max, width_min, width_max))
    cdef long long *found = <long long *>malloc(2 * max(n, 1) * sizeof(long long))
    if found == NULL:
        raise MemoryError()
    with nogil:
        for i in range(n):
            if pixel_count[i] < min_pixels:
                continue
            tall = (height_max[i] - height_min[i]) / 1000.0
            wide = (width_max[i] - width_min[i]) / 1000.0
            low_height = min_height_m
            if box[i, 1] <= view_y0 + margin or box[i, 3] >= view_y1 - margin:
                low_height = min_height_cut_m
            low_width = min_width_m
            if box[i, 0] <= view_x0 + margin or box[i, 2] >= view_x1 - margin:
                low_width = min_width_cut_m
            if not (tall < low_height or tall > max_height_m or wide < low_width or wide > max_width_m):
                found[2 * count] = -pixel_count[i]
                found[2 * count + 1] = i
                count += 1
        qsort(found, count, 2 * sizeof(long long), by_size)
    result = np.empty(count, dtype=np.int64)
    cdef long long[::1] view = result
    for i in range(count):
        view[i] = found[2 * i + 1]
    free(found)
    return result


def head_contacts(
    const int[:, ::1] labels, const unsigned short[:, ::1] depth, int head,
    Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1, int gap_px, double step_mm,
):
    """Where domain ``head`` (in its box) rests: ``(columns, torso, contacts)``, the number of
    box columns holding it, the domain met most often (the smallest label of equals; -1 when
    none) and how often.  Below each column's lowest pixel the first pixel within ``gap_px``
    rows of another domain whose depth differs by less than ``step_mm`` is a contact
    (``tests/person_reference.head_contacts``)."""
    cdef Py_ssize_t rows = labels.shape[0], width = x1 - x0 + 1, columns, j, s, below, n = 0
    cdef Py_ssize_t i, k, run, best_run = 0
    cdef int found, torso = -1, value
    cdef double own
    _check_box(x0, y0, x1, y1, rows, labels.shape[1])
    _check_image("depth", depth, rows, labels.shape[1])
    cdef int *scratch = <int *>malloc(3 * width * sizeof(int))
    if scratch == NULL:
        raise MemoryError()
    cdef int *lowest = scratch
    cdef int *contacts = scratch + 2 * width
    with nogil:
        columns = lowest_rows(labels, head, x0, y0, x1, y1, lowest, scratch + width)
        for j in range(width):
            if lowest[j] < 0:
                continue
            own = <double>(<int>depth[lowest[j], x0 + j])
            for s in range(1, gap_px + 1):
                below = lowest[j] + s
                if below >= rows:
                    break
                found = labels[below, x0 + j]
                if found >= 0 and found != head and fabs(<double>(<int>depth[below, x0 + j]) - own) < step_mm:
                    contacts[n] = found
                    n += 1
                    break
        # the most frequent contact, the smallest label of equals (np.unique + argmax)
        for i in range(1, n):
            value = contacts[i]
            k = i
            while k > 0 and contacts[k - 1] > value:
                contacts[k] = contacts[k - 1]
                k -= 1
            contacts[k] = value
        i = 0
        while i < n:
            run = 1
            while i + run < n and contacts[i + run] == contacts[i]:
                run += 1
            if run > best_run:
                best_run, torso = run, contacts[i]
            i += run
    free(scratch)
    return int(columns), int(torso), int(best_run)


def relabel(int[:, ::1] labels, int source, int target, Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1):
    """``labels[box][labels[box] == source] = target``; returns how many pixels changed."""
    cdef Py_ssize_t y, x, changed = 0
    cdef int *row
    _check_box(x0, y0, x1, y1, labels.shape[0], labels.shape[1])
    with nogil:
        for y in range(y0, y1 + 1):
            row = &labels[y, 0]
            for x in range(x0, x1 + 1):
                if row[x] == source:
                    row[x] = target
                    changed += 1
    return int(changed)


def merge_into(
    long long[::1] pixel_count, long long[:, ::1] box, double[::1] height_min, double[::1] height_max,
    double[::1] width_min, double[::1] width_max, double[:, ::1] point_sum, Py_ssize_t source,
    Py_ssize_t target,
):
    """In place, domain ``source``'s statistics folded into ``target``'s and ``source`` left
    empty (``candidates._merge_stats``: counts and sums added, the box and the extents the
    smaller minimum and the larger maximum, the first of equals)."""
    cdef Py_ssize_t n = pixel_count.shape[0], i
    if not (0 <= source < n and 0 <= target < n):
        raise ValueError(f"source {source}, target {target}: expected 0 .. {n - 1}")
    if (box.shape[0] != n or height_min.shape[0] != n or height_max.shape[0] != n
            or width_min.shape[0] != n or width_max.shape[0] != n or point_sum.shape[0] != n):
        raise ValueError(f"the statistics must have {n} entries each")
    pixel_count[target] += pixel_count[source]
    for i in range(2):
        if box[source, i] < box[target, i]:
            box[target, i] = box[source, i]
        if box[source, 2 + i] > box[target, 2 + i]:
            box[target, 2 + i] = box[source, 2 + i]
    # Python's min(a, b) and max(a, b) keep a unless b is smaller (larger)
    if height_min[source] < height_min[target]:
        height_min[target] = height_min[source]
    if height_max[source] > height_max[target]:
        height_max[target] = height_max[source]
    if width_min[source] < width_min[target]:
        width_min[target] = width_min[source]
    if width_max[source] > width_max[target]:
        width_max[target] = width_max[source]
    for i in range(3):
        point_sum[target, i] = point_sum[target, i] + point_sum[source, i]
        point_sum[source, i] = 0.0
    pixel_count[source] = 0


# --------------------------------------------------------------------------------------------
# the depth of a domain along the viewing direction (person_checks.depth_ratio)
# --------------------------------------------------------------------------------------------


cdef void select_orders(double *values, Py_ssize_t low, Py_ssize_t high, const Py_ssize_t *ks,
                        Py_ssize_t n_ks) noexcept nogil:
    """Reorder ``values[low..high]`` so that each ``values[k]`` of the ascending ``ks`` (all in
    ``low..high``) is the ``k``-th smallest of the whole array, every value left of it no larger
    and every value right of it no smaller: quickselect for several ranks at once (the
    partitions of the whole array are shared), the median of three as pivot, Hoare's
    partition."""
    cdef Py_ssize_t i, j, middle, split
    cdef double pivot, swap
    while n_ks > 0 and high > low:
        middle = low + (high - low) // 2
        # order values[low], values[middle], values[high]; the median is the pivot
        if values[middle] < values[low]:
            swap = values[middle]; values[middle] = values[low]; values[low] = swap
        if values[high] < values[low]:
            swap = values[high]; values[high] = values[low]; values[low] = swap
        if values[high] < values[middle]:
            swap = values[high]; values[high] = values[middle]; values[middle] = swap
        pivot = values[middle]
        i = low
        j = high
        while i <= j:
            while values[i] < pivot:
                i += 1
            while values[j] > pivot:
                j -= 1
            if i <= j:
                swap = values[i]; values[i] = values[j]; values[j] = swap
                i += 1
                j -= 1
        # values[low..j] <= pivot <= values[i..high], values[j+1..i-1] == pivot: the ranks in
        # between are found; the ones at or left of j are in the left part, the rest right
        split = 0
        while split < n_ks and ks[split] <= j:
            split += 1
        select_orders(values, low, j, ks, split)
        while split < n_ks and ks[split] < i:
            split += 1
        ks += split
        n_ks -= split
        low = i


cdef double percentile_from(const double *values, Py_ssize_t n, double q) noexcept nogil:
    """``numpy.percentile(values[:n], 100 q)`` with its default ("linear") method, to the bit,
    from an array in which the ranks ``floor((n - 1) q)`` and the next are selected
    (:func:`select_orders`): interpolated as numpy's ``_lerp`` does (from the upper one where
    the fraction is at least one half)."""
    cdef double virtual = (n - 1) * q, fraction, below, above, difference
    cdef Py_ssize_t previous = <Py_ssize_t>virtual
    if previous > n - 1:
        previous = n - 1
    fraction = virtual - previous
    below = values[previous]
    above = values[previous + 1] if previous + 1 <= n - 1 else below
    difference = above - below
    if fraction >= 0.5:
        return above - difference * (1.0 - fraction)
    return below + difference * fraction


cdef Py_ssize_t percentile_ranks(Py_ssize_t n, double q, Py_ssize_t *ks) noexcept nogil:
    """The ranks :func:`percentile_from` reads for ``q``, appended to ``ks``; how many."""
    cdef Py_ssize_t previous = <Py_ssize_t>((n - 1) * q)
    if previous > n - 1:
        previous = n - 1
    ks[0] = previous
    if previous + 1 <= n - 1:
        ks[1] = previous + 1
        return 2
    return 1


def depth_spread(
    const int[:, ::1] labels, const unsigned short[:, ::1] depth, const float[::1] ku, const float[::1] kv,
    double along_x, double along_y, double along_z, int label,
    Py_ssize_t x0, Py_ssize_t y0, Py_ssize_t x1, Py_ssize_t y1, Py_ssize_t step,
):
    """The 5th and 95th percentiles of the positions along ``(along_x, along_y, along_z)`` (m)
    of domain ``label``'s pixels with a reading on every ``step``-th row and column of its box
    (counted from the box's corner), and how many there are: ``(low, high, n)``, NaN for both
    when ``n < 2``.  The position of pixel ``(u, v)`` is ``(ax ku[u] + ay kv[v] + az) z / 1000``
    in float64, the percentiles numpy's (``tests/person_reference.depth_ratio``)."""
    cdef Py_ssize_t rows = labels.shape[0], cols = labels.shape[1], u, v, n = 0, capacity
    cdef Py_ssize_t ks[4]
    cdef Py_ssize_t n_ks, distinct, i
    cdef double z, low = NAN, high = NAN
    _check_box(x0, y0, x1, y1, rows, cols)
    _check_image("depth", depth, rows, cols)
    if ku.shape[0] != cols or kv.shape[0] != rows:
        raise ValueError(f"ku, kv: {ku.shape[0]} and {kv.shape[0]} values, expected {cols} and {rows}")
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    capacity = ((x1 - x0) // step + 1) * ((y1 - y0) // step + 1)
    cdef double *positions = <double *>malloc(max(capacity, 1) * sizeof(double))
    if positions == NULL:
        raise MemoryError()
    with nogil:
        v = y0
        while v <= y1:
            u = x0
            while u <= x1:
                if labels[v, u] == label and depth[v, u] > 0:
                    z = <double>depth[v, u]
                    positions[n] = (along_x * <double>ku[u] + along_y * <double>kv[v] + along_z) * z / 1000.0
                    n += 1
                u += step
            v += step
        if n >= 2:
            n_ks = percentile_ranks(n, 0.05, ks)
            n_ks += percentile_ranks(n, 0.95, ks + n_ks)
            # ascending and distinct, as select_orders wants them
            distinct = 1
            for i in range(1, n_ks):
                if ks[i] > ks[distinct - 1]:
                    ks[distinct] = ks[i]
                    distinct += 1
            select_orders(positions, 0, n - 1, ks, distinct)
            low = percentile_from(positions, n, 0.05)
            high = percentile_from(positions, n, 0.95)
    free(positions)
    return low, high, int(n)
