"""Upper half, dilation and contour of a domain (paper §2.2 and §5.2).

"The features of a seated person were extracted from the contours on the upper half of the
extracted domains" (§2.2) and "the domains were expanded by morphology processing to prevent
domain loss" (§5.2).  The paper leaves open which outline of the upper half is described and
where it starts; decided here (see ``DetectorConfig.contour``):

- ``closed``: the outer boundary of the dilated upper half, starting at its top-most, then
  left-most pixel and running clockwise on screen (rightwards along the top; x right, y down).
- ``open``: the same boundary without the cut, i.e. from the left end of the cut, up and over
  the top, down to the right end.  Boundary points within ``dilation_px + 1`` pixels of the
  domain's lower half are the cut.  A prototype measured true non-human 0.84 with the open
  outline against 0.41 with the closed one on real depth negatives (doors, cupboards).

Contours are ``(K, 2)`` arrays of ``[x, y]`` pixel coordinates.

Speed: the border following and the dilation run in a compiled kernel
(``_outline.pyx``) that finds the mask's 8-connected parts over its runs and traces the outer
border of the largest exactly as ``cv2.findContours`` traces it, without OpenCV's copies of the
image: a few microseconds for a domain's outline where OpenCV took 30-100 us.  Two parts of
exactly the same area are left to OpenCV (its order decides which is "the largest").
``tests/test_outline_kernel.py`` checks the kernel against OpenCV on random masks and on every
gated domain of the real frames.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.2: the contour of the upper half of a domain, from
       which the descriptors are taken.
.. [2] §5.2: the contour returned with each domain.
"""

from __future__ import annotations

import cv2
import numpy as np

from . import _outline
from .config import ContourKind
from .kernels import require_kernel

__all__ = [
    "ContourError",
    "dilate",
    "dilated_outer_contour",
    "outer_contour",
    "shape_outline",
    "signed_area",
    "upper_half",
]

_KERNEL_VERSION = 1
require_kernel(_outline, _KERNEL_VERSION)


class ContourError(ValueError):
    """A mask has no usable contour."""


def _as_uint8(mask: np.ndarray) -> np.ndarray:
    """A boolean or 0/1 mask as contiguous ``uint8`` without copying when possible."""
    mask = np.ascontiguousarray(mask)
    return mask.view(np.uint8) if mask.dtype == np.bool_ else mask.astype(np.uint8)


def _uint8_rows(mask: np.ndarray) -> np.ndarray:
    """A 2-D boolean or ``uint8`` mask as ``uint8`` whose rows are contiguous (a view of a box
    of a larger mask stays a view), anything else as ``_as_uint8``: what the kernels take."""
    if mask.dtype in (np.bool_, np.uint8) and mask.strides[1] == 1 and mask.strides[0] >= mask.shape[1]:
        return mask.view(np.uint8)
    return _as_uint8(mask)


def _pad(mask: np.ndarray, width: int) -> np.ndarray:
    """``uint8`` copy of ``mask`` with ``width`` zero pixels on every side."""
    return cv2.copyMakeBorder(_as_uint8(mask), width, width, width, width, cv2.BORDER_CONSTANT, value=0)


def dilate(mask: np.ndarray, size: int) -> np.ndarray:
    """Binary dilation by a ``size`` x ``size`` square (§5.2); the mask keeps its shape."""
    if size <= 1:
        return mask.astype(bool, copy=True)
    return cv2.dilate(_as_uint8(mask), np.ones((size, size), dtype=np.uint8)).view(bool)


def signed_area(contour: np.ndarray) -> float:
    """Shoelace area of a closed contour; positive when clockwise on screen (y down)."""
    return float(cv2.contourArea(contour.reshape(-1, 1, 2).astype(np.int32), oriented=True))


def outer_contour(
    mask: np.ndarray, *, simplify: bool = False, offset: tuple[int, int] = (0, 0)
) -> np.ndarray:
    """Outer boundary of the largest connected part of ``mask``, int32 ``(K, 2)`` ``[x, y]``.

    Starts at the top-most, then left-most boundary pixel and runs clockwise on screen.
    ``simplify`` keeps only the corners of straight runs (``CHAIN_APPROX_SIMPLE``).  ``offset``
    ``(x0, y0)`` is added to every point (a box's corner: the contour in the image's pixels).
    """
    if mask.ndim != 2:
        raise ContourError(f"mask must be 2-D, got shape {mask.shape}")
    x0, y0 = offset
    # The kernel traces the largest part as OpenCV does (OpenCV decides a tie, see the kernel).
    components, contour = _outline.mask_outline(_uint8_rows(mask), not simplify, x0, y0)
    if components == 0:
        raise ContourError("mask is empty: no contour")
    if contour is not None:
        return contour
    contour = _opencv_outer_contour(mask, simplify=simplify)
    return contour + np.array([x0, y0], dtype=np.int32) if offset != (0, 0) else contour


def _opencv_outer_contour(mask: np.ndarray, *, simplify: bool) -> np.ndarray:
    """``outer_contour`` by ``cv2.findContours`` (the reference; used for masks of several parts)."""
    method = cv2.CHAIN_APPROX_SIMPLE if simplify else cv2.CHAIN_APPROX_NONE
    # cv2.findContours frames the image with one zero pixel itself (cv::findContours calls
    # copyMakeBorder, OpenCV >= 3.2; checked on 5.1), so pixels on the mask's border are traced
    # and the mask is passed as it is: a bool mask is viewed as uint8, not copied.  (Padding it
    # here as well cost a second copy of every box for the same points.)
    contours, _ = cv2.findContours(_as_uint8(mask), cv2.RETR_EXTERNAL, method)
    if not contours:
        raise ContourError("mask is empty: no contour")
    largest = max(contours, key=cv2.contourArea) if len(contours) > 1 else contours[0]
    points = largest.reshape(-1, 2)
    if len(points) >= 3 and cv2.contourArea(largest, oriented=True) < 0:
        points = points[::-1]
    start = int(np.argmin(points[:, 1].astype(np.int64) * (mask.shape[1] + 2) + points[:, 0]))
    return np.concatenate([points[start:], points[:start]]).astype(np.int32, copy=False)


def dilated_outer_contour(levels: np.ndarray, *, threshold: int, dilation_px: int) -> np.ndarray:
    """``outer_contour`` of ``levels >= threshold`` dilated by a ``dilation_px`` square (§5.2),
    in the pixels of ``levels`` (the dilation may reach outside them: nothing is clipped).

    ``levels`` is a 2-D ``uint8`` (or boolean, with ``threshold`` 1) image: a resized mask's grey
    levels (threshold 128) or a mask.  The same points as ``outer_contour(dilate(pad(levels >=
    threshold, dilation_px + 2), dilation_px)) - (dilation_px + 2)``, computed in one kernel call.
    """
    if levels.ndim != 2:
        raise ContourError(f"mask must be 2-D, got shape {levels.shape}")
    if not 1 <= threshold <= 255:
        raise ValueError(f"threshold must be in 1..255, got {threshold}")
    image = _uint8_rows(levels)
    components, contour = _outline.dilated_outline(image, threshold, dilation_px)
    if components == 0:
        raise ContourError("upper half is empty: no contour")
    if contour is not None:
        return contour
    margin = dilation_px + 2
    padded = _pad(image >= threshold, margin)
    return _opencv_outer_contour(dilate(padded, dilation_px), simplify=False) - margin


def _longest_false_run(flags: np.ndarray) -> tuple[int, int]:
    """Start and length of the longest cyclic run of False in ``flags`` (which has a True)."""
    n = len(flags)
    doubled = np.concatenate([flags, flags])
    edges = np.flatnonzero(np.diff(np.concatenate([[True], doubled, [True]]).astype(np.int8)))
    starts, ends = edges[0::2], edges[1::2]
    lengths = np.minimum(ends - starts, n)
    best = int(np.argmax(lengths))
    return int(starts[best]) % n, int(lengths[best])


def shape_outline(
    domain_mask: np.ndarray,
    upper_mask: np.ndarray,
    *,
    dilation_px: int,
    kind: ContourKind,
) -> np.ndarray:
    """The outline of the dilated upper half that feeds the descriptors (see module docstring).

    ``domain_mask`` is the whole domain and ``upper_mask`` its upper half, both boolean of one
    shape.  Returns ``(K, 2)`` ``[x, y]``; for ``open`` the first point is the left end of the cut.
    Falls back to the closed outline when no cut is found (the domain has no lower half).
    """
    if domain_mask.shape != upper_mask.shape:
        raise ContourError(
            f"domain and upper-half masks differ in shape: {domain_mask.shape} vs {upper_mask.shape}"
        )
    contour = dilated_outer_contour(upper_mask, threshold=1, dilation_px=dilation_px)
    if kind == "closed":
        return contour
    margin = dilation_px + 2
    lower = _pad(domain_mask & ~upper_mask, margin)
    near_cut = dilate(lower, 2 * dilation_px + 3)
    on_cut = near_cut[contour[:, 1] + margin, contour[:, 0] + margin]
    if on_cut.all() or not on_cut.any():
        return contour
    start, length = _longest_false_run(on_cut)
    return np.concatenate([contour[start:], contour[:start]])[:length]


def upper_half(
    domain_mask: np.ndarray, height: np.ndarray, height_min: float, height_max: float
) -> np.ndarray:
    """The part of a domain above its metric mid-height (§2.2): ``height > (min + max) / 2``."""
    return domain_mask & (height > 0.5 * (height_min + height_max))
