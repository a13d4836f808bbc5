"""Fuzzy colour histogram over the 13 categorical colours (paper §4.1, steps 1-6).

A domain's colour feature is the mean, over its pixels, of each pixel's fuzzy membership to
13 categorical colours.  The membership is the fuzzy c-means membership of eq 8 with fixed
centres (the categorical colours) and, as distance, the CIEDE2000 colour difference between
the pixel's and the centre's CIE L*a*b* values:

====  ===========================================================  ==============================
step  paper §4.1                                                   here
====  ===========================================================  ==============================
1     13 clusters centred on the L*a*b* of the categorical colours  :data:`CATEGORICAL_LAB`
2     the domain's pixels, RGB -> L*a*b*                            :func:`srgb_to_lab`
3     CIEDE2000 difference to each categorical colour               :func:`ciede2000`
4     memberships by eq 8, m = 2.0                                  :func:`colour_memberships`
5-6   memberships summed per bin, divided by the pixel count        :func:`fuzzy_colour_histogram`
====  ===========================================================  ==============================

:func:`build_membership_lut` tabulates steps 2-4 over a regular RGB grid, so that a histogram
costs one table look-up per pixel instead of 13 CIEDE2000 evaluations.

Conventions
-----------
- RGB is ``uint8`` in R, G, B order, sRGB-encoded (IEC 61966-2-1), as in ``frame.py``.
- L*a*b* is float64 with L* in [0, 100], relative to the D65 white of sRGB.
- Eq 8 is printed with the distance ratio inverted, ``||x - v_j||^2 / ||x - v_i||^2``, which
  would give the *farthest* centre the largest membership.  Bezdek's form is used here:
  ``mu_i = 1 / sum_j (d_i^2 / d_j^2)^(1/(m-1))``.

The (75, 162, 143) puzzle
-------------------------
§4.1 says that the clothes pixel RGB (75, 162, 143) is nearest to gray (128, 128, 128) in RGB
L2 distance (true: gray 64.7, cyan 163.8, green 165.0) and is "replaced with green or cyan"
under CIEDE2000.  With the conversion implemented here (sRGB decoding, D65, CSS colours) its
CIEDE2000 differences are gray 23.05, cyan 24.32, green 24.88 (colour-science 0.4.7 agrees:
23.06, 24.32, 24.88): gray is still nearest, though all three are within 1.9, and its eq 8
memberships are gray 0.183, cyan 0.165, green 0.157.  Hypotheses tried (ΔE00 to gray /
green / cyan -> nearest; ``tests/test_colour.py`` checks the standard-conversion figures):

- OpenCV 8-bit Lab codes (``cvtColor`` on ``uint8``: L*255/100, a+128, b+128) used as
  L*a*b*: 12.22 / 23.18 / 24.56 -> gray (orange second).  Does not reproduce; the same codes
  with a BGR/RGB mix-up give orange.  Decoding the codes back, or OpenCV's float path, gives
  the correct result (23.05 / 24.89 / 24.35).
- D50 white: Bradford-adapted 23.03 / 24.85 / 24.36 -> gray; unadapted (D65 XYZ over the D50
  white) 21.23 / 30.94 / 24.19 -> gray.  Does not reproduce.
- Pixel read as BGR, i.e. (143, 162, 75): 24.89 / 20.40 / 37.71 -> green.  Reproduces "green"
  (not cyan).  The RGB L2 statement holds in either order (gray 64.7 both ways).
- No sRGB decoding (gamma-encoded values taken as linear): 18.82 / 27.94 / 14.37 -> cyan.
  Decoding twice: 22.89 / 15.75 / 50.07 -> green.  Each reproduces one of the two words.
- CIEDE2000 with the textile parametric factor kL = 2 (kC = kH = 1): 22.28 / 21.56 / 15.44
  -> cyan, then green, then gray.  The only variant that reproduces "green or cyan" as the two
  nearest colours; the paper does not mention kL.
- Other colour values: green := (0, 128, 128) teal or (0, 160, 0) makes green nearest;
  green := lime (0, 255, 0) does not; gray := X11 (190, 190, 190) gives cyan 24.32, green 24.88,
  gray 25.29 (but the paper quotes gray as 128).
- Around the pixel (±12 per channel, 729 colours) the nearest colour is gray for 51%, green
  25%, cyan 24%: the paper's sentence describes the clothes region, where such a mixture shows.

Verdict: no single hypothesis is confirmed by the paper; the BGR reading (green) and kL = 2
(cyan, green) reproduce its statement, and the suggested OpenCV 8-bit encoding does not.  The
implementation keeps the standard conversion (sRGB, D65, kL = kC = kH = 1).

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §3 eq 8 and §4.1: the fuzzy colour histogram over 13
       categorical colours with CIEDE2000.
.. [2] G. Sharma, W. Wu, E. N. Dalal, "The CIEDE2000 color-difference formula: Implementation
       notes, supplementary test data, and mathematical observations", Color Res. Appl.
       30(1):21-30, 2005.
.. [3] IEC 61966-2-1:1999, Multimedia systems and equipment - Colour measurement and management -
       Part 2-1: Default RGB colour space - sRGB.
.. [4] J. C. Bezdek, R. Ehrlich, W. Full, "FCM: The fuzzy c-means clustering algorithm", Computers &
       Geosciences 10(2-3):191-203, 1984.
.. [5] J. Han, K.-K. Ma, "Fuzzy color histogram and its use in color image retrieval", IEEE Trans.
       Image Processing 11(8):944-952, 2002.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _colour
from .kernels import require_kernel

__all__ = [
    "CATEGORICAL_COLOUR_NAMES",
    "CATEGORICAL_LAB",
    "CATEGORICAL_RGB",
    "DEFAULT_LUT_LEVELS",
    "PART_FEATURES",
    "PART_NAMES",
    "build_membership_lut",
    "build_part_table",
    "ciede2000",
    "colour_memberships",
    "domain_colour_histogram",
    "fuzzy_colour_histogram",
    "lut_flat_index",
    "part_features",
    "part_labels",
    "pixels_part_features",
    "srgb_to_lab",
]

CATEGORICAL_COLOUR_NAMES: Final[tuple[str, ...]] = (
    "red",
    "pink",
    "orange",
    "yellow",
    "green",
    "blue",
    "purple",
    "brown",
    "white",
    "gray",
    "black",
    "cyan",
    "beige",
)
"""The 13 categorical colours of Uchikawa et al. in the order the paper lists them (§4.1)."""

CATEGORICAL_RGB: Final[NDArray[np.uint8]] = np.array(
    [
        [255, 0, 0],  # red
        [255, 192, 203],  # pink
        [255, 165, 0],  # orange
        [255, 255, 0],  # yellow
        [0, 128, 0],  # green
        [0, 0, 255],  # blue
        [128, 0, 128],  # purple
        [165, 42, 42],  # brown
        [255, 255, 255],  # white
        [128, 128, 128],  # gray
        [0, 0, 0],  # black
        [0, 255, 255],  # cyan
        [245, 245, 220],  # beige
    ],
    dtype=np.uint8,
)
"""(13, 3) ``uint8`` sRGB values of the categorical colours, in :data:`CATEGORICAL_COLOUR_NAMES` order.

These are the CSS (CSS Color Module Level 4) named colours.  The paper gives the values in its
Fig. 4, which is missing from our copy; the two values its text quotes, green (0, 128, 0) and
gray (128, 128, 128), are exactly the CSS ones, so CSS is taken for all 13.
"""
CATEGORICAL_RGB.setflags(write=False)

# sRGB (IEC 61966-2-1): linear RGB -> CIE XYZ (Y of white = 1) and the D65 white it implies.
# The white is the row sums of the standard's 4-digit matrix, Xn, Yn, Zn = 0.9505, 1.0000, 1.0890
# (x, y = 0.3127, 0.3290), so that RGB white maps to L*, a*, b* = 100, 0, 0 exactly.
_M_SRGB_TO_XYZ: Final[NDArray[np.float64]] = np.array(
    [
        [0.4124, 0.3576, 0.1805],
        [0.2126, 0.7152, 0.0722],
        [0.0193, 0.1192, 0.9505],
    ]
)
_XYZ_N_D65: Final[NDArray[np.float64]] = _M_SRGB_TO_XYZ.sum(axis=1)

_N_COLOURS: Final[int] = len(CATEGORICAL_COLOUR_NAMES)

_KERNEL_VERSION: Final[int] = 1
require_kernel(_colour, _KERNEL_VERSION)


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------


def _check_rgb(rgb: ArrayLike, name: str) -> NDArray[np.uint8]:
    array = np.asarray(rgb)
    if array.dtype != np.uint8:
        raise ValueError(f"{name}: expected dtype uint8, got {array.dtype}")
    if array.ndim < 1 or array.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., 3), got {array.shape}")
    return array


def _check_lab(lab: ArrayLike, name: str) -> NDArray[np.float64]:
    array = np.asarray(lab)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected a real numeric dtype (float64 L*a*b*), got {array.dtype}")
    if array.ndim < 1 or array.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., 3), got {array.shape}")
    array = array.astype(np.float64, copy=False)
    if np.isnan(array).any():
        raise ValueError(f"{name}: L*a*b* values must not be NaN")
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: L*a*b* values must be finite, got infinity")
    return array


def _check_m(m: float) -> float:
    m = float(m)
    if not (np.isfinite(m) and m > 1.0):
        raise ValueError(f"m (degree of fuzziness): expected a finite value > 1, got {m}")
    return m


# --------------------------------------------------------------------------------------------
# Step 2: sRGB -> CIE L*a*b* (D65)
# --------------------------------------------------------------------------------------------


def _srgb01_to_lab(RGB: NDArray[np.float64]) -> NDArray[np.float64]:
    """sRGB-encoded float values in [0, 1], shape (..., 3) -> L*a*b* (no validation)."""
    # IEC 61966-2-1 decoding (the "gamma" curve) to linear RGB.
    RGB_l = np.where(RGB <= 0.04045, RGB / 12.92, ((RGB + 0.055) / 1.055) ** 2.4)
    XYZ = RGB_l @ _M_SRGB_TO_XYZ.T
    XYZ_r = XYZ / _XYZ_N_D65
    # CIE 1976 L*a*b*: f(t) = t^(1/3) above (6/29)^3, the linear segment below.
    epsilon = (6.0 / 29.0) ** 3
    f = np.where(XYZ_r > epsilon, np.cbrt(XYZ_r), XYZ_r / (3.0 * (6.0 / 29.0) ** 2) + 4.0 / 29.0)
    f_X, f_Y, f_Z = f[..., 0], f[..., 1], f[..., 2]
    L = 116.0 * f_Y - 16.0
    a = 500.0 * (f_X - f_Y)
    b = 200.0 * (f_Y - f_Z)
    return np.stack([L, a, b], axis=-1)


def srgb_to_lab(rgb: ArrayLike) -> NDArray[np.float64]:
    """Convert 8-bit sRGB to CIE L*a*b* under D65 (§4.1 step 2).

    Parameters
    ----------
    rgb : ndarray of uint8, shape (..., 3)
        sRGB-encoded colours in R, G, B order.

    Returns
    -------
    lab : ndarray of float64, shape (..., 3)
        L* in [0, 100], a*, b* (about -128..128).

    Raises
    ------
    ValueError
        If ``rgb`` is not ``uint8`` or its last axis is not of length 3.

    Notes
    -----
    Values are decoded with the IEC 61966-2-1 transfer function (linear below 0.04045, else
    ``((V + 0.055) / 1.055) ** 2.4``), mapped to XYZ with the standard's matrix and converted to
    CIE 1976 L*a*b* relative to the D65 white Xn, Yn, Zn = 0.9505, 1.0000, 1.0890 (the matrix's
    row sums, chromaticity x, y = 0.3127, 0.3290), so that white is L*a*b* = (100, 0, 0).
    """
    RGB = _check_rgb(rgb, "rgb")
    return _srgb01_to_lab(RGB.astype(np.float64) / 255.0)


# --------------------------------------------------------------------------------------------
# Step 3: CIEDE2000
# --------------------------------------------------------------------------------------------


def _pow7(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x ** 7`` by multiplication: about 10x faster than ``np.power`` with a float exponent."""
    x_2 = x * x
    x_7: NDArray[np.float64] = x_2 * x_2 * x_2 * x
    return x_7


def ciede2000(lab1: ArrayLike, lab2: ArrayLike) -> NDArray[np.float64]:
    """CIEDE2000 colour difference ΔE00 between L*a*b* colours (§4.1 step 3).

    Parameters
    ----------
    lab1, lab2 : array_like of real numbers, shape (..., 3)
        CIE L*a*b* colours; the leading shapes broadcast against each other.

    Returns
    -------
    delta_E00 : ndarray of float64, shape = broadcast leading shape
        The difference, with parametric factors kL = kC = kH = 1.

    Raises
    ------
    ValueError
        If either input is not numeric, its last axis is not of length 3, it holds NaN or
        infinity, or the two do not broadcast.

    Notes
    -----
    Implements eqs 1-22 of Sharma, Wu & Dalal (2005), following their implementation notes:

    - h' = atan2(b*, a') in degrees in [0, 360), and h' = 0 where a' = b* = 0 (eq 7).
    - Δh' = 0 where C'1 C'2 = 0; otherwise h'2 - h'1 brought into [-180, 180] (eq 10).
    - The mean hue h̄' is h'1 + h'2 where C'1 C'2 = 0; (h'1 + h'2) / 2 where |h'1 - h'2| <= 180;
      otherwise (h'1 + h'2 ± 360) / 2, with + when h'1 + h'2 < 360 and - when >= 360 (eq 14).
    - The formula is symmetric in its two inputs.  Pairs whose hue difference is exactly 180°
      (Sharma's pairs 13-15) sit on the discontinuity of the mean hue, so the last ulp of
      ``arctan2`` can move them between 4.8045 and 4.7461.
    """
    Lab_1 = _check_lab(lab1, "lab1")
    Lab_2 = _check_lab(lab2, "lab2")
    try:
        np.broadcast_shapes(Lab_1.shape, Lab_2.shape)
    except ValueError:
        raise ValueError(
            f"lab1 and lab2: expected broadcastable shapes (..., 3), got {Lab_1.shape} and {Lab_2.shape}"
        ) from None

    L_1, a_1, b_1 = Lab_1[..., 0], Lab_1[..., 1], Lab_1[..., 2]
    L_2, a_2, b_2 = Lab_2[..., 0], Lab_2[..., 1], Lab_2[..., 2]

    # Eqs 2-7: a' stretched by G, then C' and h'.
    C_1_ab = np.hypot(a_1, b_1)
    C_2_ab = np.hypot(a_2, b_2)
    C_bar_ab_7 = _pow7((C_1_ab + C_2_ab) / 2.0)
    G = 0.5 * (1.0 - np.sqrt(C_bar_ab_7 / (C_bar_ab_7 + 25.0**7)))
    a_p_1 = (1.0 + G) * a_1
    a_p_2 = (1.0 + G) * a_2
    C_p_1 = np.hypot(a_p_1, b_1)
    C_p_2 = np.hypot(a_p_2, b_2)
    # arctan2(0, 0) = 0, as eq 7 requires; the modulo maps (-180, 0) to (180, 360).
    h_p_1 = np.degrees(np.arctan2(b_1, a_p_1)) % 360.0
    h_p_2 = np.degrees(np.arctan2(b_2, a_p_2)) % 360.0

    # Eqs 8-11: differences.
    delta_L_p = L_2 - L_1
    delta_C_p = C_p_2 - C_p_1
    C_p_product = C_p_1 * C_p_2
    h_p_diff = h_p_2 - h_p_1
    delta_h_p = np.select(
        [C_p_product == 0.0, h_p_diff > 180.0, h_p_diff < -180.0],
        [0.0, h_p_diff - 360.0, h_p_diff + 360.0],
        default=h_p_diff,
    )
    delta_H_p = 2.0 * np.sqrt(C_p_product) * np.sin(np.radians(delta_h_p) / 2.0)

    # Eqs 12-14: means.
    L_bar_p = (L_1 + L_2) / 2.0
    C_bar_p = (C_p_1 + C_p_2) / 2.0
    h_p_sum = h_p_1 + h_p_2
    h_bar_p = np.select(
        [C_p_product == 0.0, np.abs(h_p_diff) <= 180.0, h_p_sum < 360.0],
        [h_p_sum, h_p_sum / 2.0, (h_p_sum + 360.0) / 2.0],
        default=(h_p_sum - 360.0) / 2.0,
    )

    # Eqs 15-22: weighting functions and the rotation term.
    T = (
        1.0
        - 0.17 * np.cos(np.radians(h_bar_p - 30.0))
        + 0.24 * np.cos(np.radians(2.0 * h_bar_p))
        + 0.32 * np.cos(np.radians(3.0 * h_bar_p + 6.0))
        - 0.20 * np.cos(np.radians(4.0 * h_bar_p - 63.0))
    )
    delta_theta = 30.0 * np.exp(-(((h_bar_p - 275.0) / 25.0) ** 2))
    C_bar_p_7 = _pow7(C_bar_p)
    R_C = 2.0 * np.sqrt(C_bar_p_7 / (C_bar_p_7 + 25.0**7))
    L_bar_p_50_2 = (L_bar_p - 50.0) ** 2
    S_L = 1.0 + 0.015 * L_bar_p_50_2 / np.sqrt(20.0 + L_bar_p_50_2)
    S_C = 1.0 + 0.045 * C_bar_p
    S_H = 1.0 + 0.015 * C_bar_p * T
    R_T = -np.sin(np.radians(2.0 * delta_theta)) * R_C

    k_L = k_C = k_H = 1.0
    term_L = delta_L_p / (k_L * S_L)
    term_C = delta_C_p / (k_C * S_C)
    term_H = delta_H_p / (k_H * S_H)
    delta_E00: NDArray[np.float64] = np.sqrt(term_L**2 + term_C**2 + term_H**2 + R_T * term_C * term_H)
    return delta_E00


# --------------------------------------------------------------------------------------------
# Steps 1 and 4: categorical centres and eq 8 memberships
# --------------------------------------------------------------------------------------------

CATEGORICAL_LAB: Final[NDArray[np.float64]] = srgb_to_lab(CATEGORICAL_RGB)
"""(13, 3) L*a*b* of :data:`CATEGORICAL_RGB`: the fixed cluster centres of §4.1 step 1."""
CATEGORICAL_LAB.setflags(write=False)


def _memberships_from_distances(d: NDArray[np.float64], m: float) -> NDArray[np.float64]:
    """Eq 8 (Bezdek's form) over the last axis of non-negative distances ``d``.

    ``mu_i = 1 / sum_j (d_i / d_j)^(2/(m-1)) = w_i / sum_j w_j`` with ``w_j = (d_min / d_j)^p``,
    ``p = 2/(m-1)``; scaling by the smallest distance keeps every ``w_j`` in [0, 1] (no
    overflow).  Where ``d_min = 0`` the weights are 1 at the zero distances and 0 elsewhere, the
    limit of eq 8, so a colour at a centre gets membership 1 there.
    """
    p = 2.0 / (m - 1.0)
    d_min = d.min(axis=-1, keepdims=True)
    zero = d == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(zero, 1.0, (d_min / np.where(zero, 1.0, d)) ** p)
    mu: NDArray[np.float64] = w / w.sum(axis=-1, keepdims=True)
    return mu


def _lab_memberships(lab: NDArray[np.float64], m: float) -> NDArray[np.float64]:
    """Steps 3-4 for L*a*b* colours of shape (..., 3) -> (..., 13), no validation."""
    d = ciede2000(lab[..., np.newaxis, :], CATEGORICAL_LAB)
    return _memberships_from_distances(d, m)


def colour_memberships(rgb: ArrayLike, *, m: float = 2.0) -> NDArray[np.float64]:
    """Fuzzy memberships of sRGB colours to the 13 categorical colours (§4.1 steps 2-4, eq 8).

    Parameters
    ----------
    rgb : ndarray of uint8, shape (..., 3)
        sRGB colours in R, G, B order.
    m : float, keyword-only
        Degree of fuzziness, > 1.  The paper sets 2.0 empirically (§4.1 step 4).

    Returns
    -------
    mu : ndarray of float64, shape (..., 13)
        Memberships in [0, 1] in :data:`CATEGORICAL_COLOUR_NAMES` order; they sum to 1 over
        the last axis (eq 9).

    Raises
    ------
    ValueError
        If ``rgb`` is not ``uint8`` of shape (..., 3), or ``m`` is not a finite value > 1.

    Notes
    -----
    With d_i the CIEDE2000 difference between the colour and categorical colour i,

        mu_i = 1 / sum_j (d_i^2 / d_j^2)^(1/(m-1)),

    which is eq 8 of the paper with its printed ratio inverted back to Bezdek's form (as
    printed, the farthest colour would get the largest membership).  A colour exactly at a
    categorical colour (d_i = 0) has membership 1 to it and 0 to the others.
    """
    RGB = _check_rgb(rgb, "rgb")
    m = _check_m(m)
    return _lab_memberships(srgb_to_lab(RGB), m)


# --------------------------------------------------------------------------------------------
# Lookup table over the RGB cube
# --------------------------------------------------------------------------------------------

# Measured by /work/scratch/colour/lut_measure.py: max per-bin |LUT - exact| histogram error over
# the 423 PennFudan person masks (5.8 M pixels, 77-32k per domain), over 1000 random domains of
# 1000 uniform pixels and 20 of 50k, the worst single pixel, build time and 50k-pixel LUT
# histogram time (2-core VM, loaded; the exact histogram of 50k pixels takes ~190-210 ms):
#   levels  build   size    PennFudan  rand 1k  rand 50k  1 pixel  LUT 50k
#     32    0.16 s   1.7 MB  0.033      0.0011   0.00011   0.51     0.6 ms
#     48    0.47 s   5.8 MB  0.0081     0.0010   0.00037   0.37     0.9 ms
#     64    1.2 s   13.6 MB  0.0074     0.0005   0.00005   0.25     0.5-2 ms
#     96    5.6 s   46 MB    0.0084     0.0007   0.00034   0.17     1.8 ms
#    128   ~10 s   109 MB    0.0037     0.0003   0.00004   0.09     2.4 ms
# The large errors sit where two centres are close (white-beige ΔE00 = 10.7): pale
# pixels change membership fast within one cell and, in a real domain, do not average out.
# 64 is the largest table that builds in about a second; it meets 0.005 on random pixels but
# not on every real domain (worst 0.0074); only 128 meets it there, at 10 s and 109 MB.
DEFAULT_LUT_LEVELS: Final[int] = 64

# Cells per CIEDE2000 batch.  What the chunk decides is where glibc's malloc puts the batch's
# float64 temporaries (chunk x 13 values each): 1024 cells make them 104 KiB, below the 128 KiB
# mmap threshold, so they come from the heap and are reused from batch to batch; larger ones
# become a fresh mmap each, page-faulted in and unmapped again, once the heap top cannot hold
# them.  ``service.memory.keep_freed_heap`` (``mallopt(M_TOP_PAD)``, which also freezes the
# threshold at 128 KiB) is in force in the service and its detection processes.  First build in
# a fresh process with it, 2-core machine (3 runs each from 2048 down):
#   chunk (cells)       16384   4096    2048       1024       512
#   in the main thread  2.3 s   0.84 s  2.0-2.4 s  0.86-0.91  0.90-0.99
#     minor faults      550k    6k      376k       3.2-3.7k   2.7-3.3k
#   in another thread   2.1 s   1.76 s  0.81-0.95  0.87-0.95  0.95-1.03
#     minor faults      458k    314k    5k         3.7k       3.3k
# Without the pad (the CLI, the tests) glibc trims the heap between batches and every chunk
# size takes 1.4-1.5 s (210k faults).  The table is the same to the bit whatever the chunk
# (every step is per cell); the build times in the table above were measured with 16384.
_LUT_CHUNK: Final[int] = 1024
_GATHER_CHUNK: Final[int] = 8192  # pixels per table gather in the histogram (~0.4 MB, stays in cache)


def _check_levels(levels: int) -> int:
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)):
        raise ValueError(f"levels: expected an int in [1, 256], got {type(levels).__name__}")
    if not 1 <= levels <= 256:
        raise ValueError(f"levels: expected an int in [1, 256], got {levels}")
    return int(levels)


def build_membership_lut(levels: int = DEFAULT_LUT_LEVELS, m: float = 2.0) -> NDArray[np.float32]:
    """Tabulate :func:`colour_memberships` over a ``levels``³ grid of the RGB cube.

    Parameters
    ----------
    levels : int
        Cells per RGB axis, 1..256.  Cell ``i`` of an axis holds the 8-bit values ``v`` with
        ``v * levels // 256 == i`` (for a power of two, ``v >> (8 - log2(levels))``).
    m : float
        Degree of fuzziness, > 1 (§4.1 step 4).

    Returns
    -------
    lut : ndarray of float32, shape (levels, levels, levels, 13)
        ``lut[r, g, b]`` is the membership vector of the cell's centre colour, the 8-bit value
        ``256 * (i + 0.5) / levels - 0.5`` on each axis (not rounded to an integer).

    Raises
    ------
    ValueError
        If ``levels`` is not an int in [1, 256] or ``m`` is not a finite value > 1.

    Notes
    -----
    The cells are evaluated in chunks of a few thousand so that memory stays bounded; the
    default 64³ table takes 0.9-1.5 s and 13.6 MB (see ``_LUT_CHUNK``).  Index it with :func:`lut_flat_index`.
    """
    levels = _check_levels(levels)
    m = _check_m(m)
    centres = (256.0 * (np.arange(levels) + 0.5) / levels - 0.5) / 255.0
    lut = np.empty((levels**3, _N_COLOURS), dtype=np.float32)
    grid_r, grid_g, grid_b = np.meshgrid(centres, centres, centres, indexing="ij")
    RGB = np.stack([grid_r.ravel(), grid_g.ravel(), grid_b.ravel()], axis=-1)
    for start in range(0, levels**3, _LUT_CHUNK):
        stop = min(start + _LUT_CHUNK, levels**3)
        lut[start:stop] = _lab_memberships(_srgb01_to_lab(RGB[start:stop]), m)
    return lut.reshape(levels, levels, levels, _N_COLOURS)


def lut_flat_index(rgb: ArrayLike, *, levels: int) -> NDArray[np.intp]:
    """Flat cell index of sRGB colours into ``lut.reshape(-1, 13)`` of :func:`build_membership_lut`.

    Parameters
    ----------
    rgb : ndarray of uint8, shape (..., 3)
        sRGB colours in R, G, B order.
    levels : int, keyword-only
        Cells per axis of the table.

    Returns
    -------
    index : ndarray of intp, shape (...)
        ``(r_i * levels + g_i) * levels + b_i`` with ``c_i = c * levels // 256``.
    """
    RGB = _check_rgb(rgb, "rgb")
    levels = _check_levels(levels)
    RGB_i = RGB.astype(np.intp)
    if levels & (levels - 1) == 0:
        RGB_i >>= 8 - (levels.bit_length() - 1)
    else:
        RGB_i = RGB_i * levels // 256
    index: NDArray[np.intp] = (RGB_i[..., 0] * levels + RGB_i[..., 1]) * levels + RGB_i[..., 2]
    return index


def _check_lut(lut: ArrayLike) -> NDArray[np.floating]:
    table = np.asarray(lut)
    if table.dtype.kind != "f":
        raise ValueError(
            f"lut: expected a float dtype (float32 from build_membership_lut), got {table.dtype}"
        )
    shape = table.shape
    if not (len(shape) == 4 and shape[0] == shape[1] == shape[2] and shape[3] == _N_COLOURS):
        raise ValueError(f"lut: expected shape (levels, levels, levels, {_N_COLOURS}), got {shape}")
    _check_levels(shape[0])
    return table


# --------------------------------------------------------------------------------------------
# Steps 5-6: the histogram
# --------------------------------------------------------------------------------------------


def fuzzy_colour_histogram(
    pixels: ArrayLike, *, m: float = 2.0, lut: NDArray[np.floating] | None = None
) -> NDArray[np.float64]:
    """Fuzzy colour histogram of one domain's pixels (§4.1 steps 1-6).

    Parameters
    ----------
    pixels : ndarray of uint8, shape (K, 3)
        The domain's sRGB pixels in R, G, B order, K >= 1.
    m : float, keyword-only
        Degree of fuzziness, > 1 (§4.1 step 4).  Ignored when ``lut`` is given: the table
        already holds memberships computed with its own ``m``.
    lut : ndarray of float, shape (levels, levels, levels, 13), optional
        A table from :func:`build_membership_lut`.  Without it the memberships are computed
        exactly for every pixel.

    Returns
    -------
    histogram : ndarray of float64, shape (13,)
        Mean membership of the pixels to each categorical colour, in
        :data:`CATEGORICAL_COLOUR_NAMES` order; it sums to 1.

    Raises
    ------
    ValueError
        If ``pixels`` is not ``uint8`` of shape (K, 3), K = 0, ``m`` is not a finite value > 1,
        or ``lut`` is not a table of the expected shape.

    Notes
    -----
    Step 5 sums each pixel's memberships into the bins; step 6 divides by the pixel count K.
    With the default 64³ table each bin was within 0.0074 of the exact histogram on the 423
    PennFudan person masks and within 0.0005 on random 1000-pixel domains (see the measurement
    beside :data:`DEFAULT_LUT_LEVELS`).
    """
    RGB = _check_rgb(pixels, "pixels")
    if RGB.ndim != 2:
        raise ValueError(f"pixels: expected shape (K, 3), got {RGB.shape}")
    K = RGB.shape[0]
    if K == 0:
        raise ValueError("pixels: the domain has no pixels (K = 0); its colour histogram is undefined")
    if lut is None:
        mu = colour_memberships(RGB, m=m)
        histogram: NDArray[np.float64] = mu.sum(axis=0) / K
        return histogram
    table = _check_lut(lut)
    table_flat, levels, shift = _flat_table(table)
    if table_flat.dtype not in (np.float32, np.float64):  # the kernel gathers these two
        index = lut_flat_index(RGB, levels=levels)

        def gather(rows: NDArray[np.floating], start: int) -> int:
            n = min(len(rows), K - start)
            np.take(table_flat, index[start : start + n], axis=0, out=rows[:n])
            return n

    else:
        pixels_c = np.ascontiguousarray(RGB)

        def gather(rows: NDArray[np.floating], start: int) -> int:
            return int(_colour.gather_pixel_rows(pixels_c, table_flat, levels, shift, start, rows))

    return _summed_rows(gather, K, table_flat.dtype)


def _flat_table(table: NDArray[np.floating]) -> tuple[NDArray[np.floating], int, int]:
    """The table as contiguous ``(levels**3, 13)`` rows, its levels, and the shift of
    ``lut_flat_index`` (-1 when ``levels`` is not a power of two)."""
    levels = table.shape[0]
    flat = np.ascontiguousarray(table.reshape(-1, _N_COLOURS))
    shift = 8 - (levels.bit_length() - 1) if levels & (levels - 1) == 0 else -1
    return flat, levels, shift


def _summed_rows(
    gather: Callable[[NDArray[np.floating], int], int], K: int, dtype: np.dtype
) -> NDArray[np.float64]:
    """Steps 5-6 over table rows that ``gather(rows, start)`` writes, ``K`` pixels in all.

    The rows are gathered in cache-sized chunks and each chunk summed with a matrix-vector
    product: about 3x faster than one gather of all K rows followed by ``sum(axis=0)``.  (The
    gather is a compiled loop, ``_colour.pyx``; the sums are numpy's, so the histogram is the
    bytes that ``np.take`` of ``lut_flat_index`` rows gave.)
    """
    chunk = min(K, _GATHER_CHUNK)
    rows = np.empty((chunk, _N_COLOURS), dtype=dtype)
    ones = np.ones(chunk, dtype=dtype)
    histogram = np.zeros(_N_COLOURS, dtype=np.float64)
    for start in range(0, K, chunk):
        n = gather(rows, start)
        histogram += ones[:n] @ rows[:n]
    return histogram / K


def domain_colour_histogram(
    colour: NDArray[np.uint8],
    box: tuple[int, int, int, int],
    mask: NDArray[np.bool_],
    *,
    m: float = 2.0,
    lut: NDArray[np.floating] | None = None,
) -> NDArray[np.float64]:
    """``fuzzy_colour_histogram(colour[y0:y1 + 1, x0:x1 + 1][mask], m=m, lut=lut)`` of one domain,
    without copying its pixels out of the frame.

    Parameters
    ----------
    colour : ndarray of uint8, shape (H, W, 3)
        The frame's colour image (sRGB, registered to the depth).
    box : (x0, y0, x1, y1)
        The domain's inclusive pixel box.
    mask : ndarray of bool, shape (y1 - y0 + 1, x1 - x0 + 1)
        The domain's pixels inside the box (at least one).

    Returns
    -------
    histogram : ndarray of float64, shape (13,)
        As :func:`fuzzy_colour_histogram` (the same bytes).

    Notes
    -----
    Selecting a three-channel crop's pixels with a boolean mask costs numpy ~30 ns a pixel
    (~1 ms for a person 3 m away); with the table the kernel reads them where they are.
    """
    x0, y0, x1, y1 = box
    image = _check_rgb(colour, "colour")
    crop = image[y0 : y1 + 1, x0 : x1 + 1]
    if image.ndim != 3 or mask.shape != crop.shape[:2] or mask.dtype != np.bool_:
        raise ValueError(
            f"colour must be (H, W, 3) and mask boolean of the box's shape {crop.shape[:2]}, got "
            f"{image.shape} and {mask.dtype} {mask.shape}"
        )
    table_flat, levels, shift = _flat_table(_check_lut(lut)) if lut is not None else (None, 0, 0)
    if (
        table_flat is None
        or table_flat.dtype not in (np.float32, np.float64)
        or crop.strides[1:] != (3, 1)
        or mask.strides[1] != 1
    ):
        return fuzzy_colour_histogram(crop[mask], m=m, lut=lut)
    K = int(np.count_nonzero(mask))
    if K == 0:
        raise ValueError("pixels: the domain has no pixels (K = 0); its colour histogram is undefined")
    inside = mask.view(np.uint8)
    position = 0

    def gather(rows: NDArray[np.floating], start: int) -> int:
        nonlocal position
        position, filled = _colour.gather_masked_rows(crop, inside, table_flat, levels, shift, position, rows)
        return int(filled)

    return _summed_rows(gather, K, table_flat.dtype)


# --------------------------------------------------------------------------------------------
# Body parts: the paper's histogram and the mean L*a*b* of the upper and the lower body
# --------------------------------------------------------------------------------------------

PART_NAMES: Final[tuple[str, ...]] = ("upper", "lower")
"""The body parts of :func:`part_labels`, in feature order."""

PART_FEATURES: Final[int] = _N_COLOURS + 3
"""Features per part: the 13 bins of §4.1, then mean L*, a*, b* (each / 100, times a weight)."""


def build_part_table(
    levels: int = DEFAULT_LUT_LEVELS,
    m: float = 2.0,
    *,
    lab_weight: float = 3.0,
    lut: NDArray[np.floating] | None = None,
) -> NDArray[np.float32]:
    """The membership table of :func:`build_membership_lut` with three more columns per cell:
    ``lab_weight * (L*, a*, b*) / 100`` of the cell's centre colour.

    Returns
    -------
    table : ndarray of float32, shape (levels, levels, levels, 16)
        Gathered and averaged over a part's pixels it gives that part's fuzzy colour histogram
        (the first 13 columns, the same numbers as :func:`fuzzy_colour_histogram` with ``lut``)
        and its weighted mean L*a*b*.  ``lut`` (the membership table for ``m``) saves building it.
    """
    levels = _check_levels(levels)
    memberships = build_membership_lut(levels, m) if lut is None else _check_lut(lut)
    if memberships.shape[0] != levels:
        raise ValueError(f"lut: {memberships.shape[0]} levels, expected {levels}")
    centres = (256.0 * (np.arange(levels) + 0.5) / levels - 0.5) / 255.0
    grid_r, grid_g, grid_b = np.meshgrid(centres, centres, centres, indexing="ij")
    RGB = np.stack([grid_r.ravel(), grid_g.ravel(), grid_b.ravel()], axis=-1)
    lab = _srgb01_to_lab(RGB) * (float(lab_weight) / 100.0)
    table = np.empty((levels**3, PART_FEATURES), dtype=np.float32)
    table[:, :_N_COLOURS] = memberships.reshape(-1, _N_COLOURS)
    table[:, _N_COLOURS:] = lab
    return table.reshape(levels, levels, levels, PART_FEATURES)


def part_labels(
    fraction: NDArray[np.floating], mask: NDArray[np.bool_], bounds: tuple[float, float]
) -> NDArray[np.uint8]:
    """Each pixel's body part: 1 (upper body) where ``lower_top <= fraction < upper_top``, 2
    (lower body) where ``fraction < lower_top``, 0 elsewhere (the head, and outside ``mask``).

    ``fraction`` is the pixel's height as a fraction of the person's (0 at the floor, 1 at the
    top of the head); ``bounds`` is ``(lower_top, upper_top)``, e.g. ``(0.5, 0.85)``: the hips
    and the neck of an adult (about 0.52 and 0.87 of the stature).
    """
    lower_top, upper_top = bounds
    labels = np.zeros(mask.shape, dtype=np.uint8)
    labels[mask & (fraction >= lower_top) & (fraction < upper_top)] = 1
    labels[mask & (fraction < lower_top)] = 2
    return labels


_MIN_PART_PIXELS: Final[int] = 20


def part_features(
    colour: NDArray[np.uint8],
    box: tuple[int, int, int, int],
    labels: NDArray[np.uint8],
    table: NDArray[np.floating],
) -> NDArray[np.float64]:
    """The part features of one domain: for each part of :data:`PART_NAMES`, the mean of the
    ``table`` rows (:func:`build_part_table`) of its pixels, concatenated.

    Parameters
    ----------
    colour : ndarray of uint8, shape (H, W, 3)
        The frame's colour image (sRGB, registered to the depth).
    box : (x0, y0, x1, y1)
        The domain's inclusive pixel box.
    labels : ndarray of uint8, shape (y1 - y0 + 1, x1 - x0 + 1)
        :func:`part_labels` of the domain inside the box (0 = not in a part).

    Returns
    -------
    features : ndarray of float64, shape (2 * 16,)
        A part with fewer than 20 pixels (a person cut by the view) takes the features of all
        the labelled pixels, so that it is still compared with something of the same person.
    """
    x0, y0, x1, y1 = box
    image = _check_rgb(colour, "colour")
    crop = image[y0 : y1 + 1, x0 : x1 + 1]
    if image.ndim != 3 or labels.shape != crop.shape[:2] or labels.dtype != np.uint8:
        raise ValueError(
            f"colour must be (H, W, 3) and labels uint8 of the box's shape {crop.shape[:2]}, got "
            f"{image.shape} and {labels.dtype} {labels.shape}"
        )
    flat = np.ascontiguousarray(np.asarray(table, dtype=np.float32).reshape(-1, PART_FEATURES))
    levels = round(flat.shape[0] ** (1.0 / 3.0))
    shift = 8 - (levels.bit_length() - 1) if levels & (levels - 1) == 0 else -1
    crop_c = np.ascontiguousarray(crop)
    sums, counts = [], []
    for part in range(1, len(PART_NAMES) + 1):
        inside = np.ascontiguousarray(labels == part).view(np.uint8)
        K = int(np.count_nonzero(inside))
        counts.append(K)
        sums.append(_masked_sum(crop_c, inside, flat, levels, shift, K))
    total = sum(counts)
    if total == 0:
        raise ValueError("labels: the domain has no pixel in any body part")
    out = []
    for s, K in zip(sums, counts, strict=True):
        out.append(s / K if K >= _MIN_PART_PIXELS else sum(sums) / total)
    return np.concatenate(out)


def _masked_sum(
    crop: NDArray[np.uint8],
    inside: NDArray[np.uint8],
    flat: NDArray[np.floating],
    levels: int,
    shift: int,
    K: int,
) -> NDArray[np.float64]:
    if K == 0:
        return np.zeros(flat.shape[1], dtype=np.float64)
    if shift < 0:
        rows = flat[lut_flat_index(crop[inside.view(bool)], levels=levels)]
        return rows.sum(axis=0, dtype=np.float64)
    chunk = min(K, _GATHER_CHUNK)
    rows = np.empty((chunk, flat.shape[1]), dtype=flat.dtype)
    ones = np.ones(chunk, dtype=flat.dtype)
    total = np.zeros(flat.shape[1], dtype=np.float64)
    position, done = 0, 0
    while done < K:
        position, filled = _colour.gather_masked_rows(crop, inside, flat, levels, shift, position, rows)
        total += ones[:filled] @ rows[:filled]
        done += int(filled)
        if filled == 0:
            break
    return total


def pixels_part_features(
    pixels: NDArray[np.uint8], fraction: NDArray[np.floating], table: NDArray[np.floating],
    bounds: tuple[float, float],
) -> NDArray[np.float64]:
    """:func:`part_features` of ``(K, 3)`` sRGB pixels whose height fractions are ``fraction``
    ``(K,)`` (for people without depth, e.g. PennFudan masks, with image rows as heights)."""
    RGB = _check_rgb(pixels, "pixels")
    fraction = np.asarray(fraction, dtype=np.float64)
    if RGB.ndim != 2 or fraction.shape != RGB.shape[:1]:
        raise ValueError(f"pixels (K, 3) and fraction (K,) expected, got {RGB.shape} and {fraction.shape}")
    labels = part_labels(fraction[:, None], np.ones((len(RGB), 1), bool), bounds)
    return part_features(RGB[:, None, :], (0, 0, 0, len(RGB) - 1), labels, table)
