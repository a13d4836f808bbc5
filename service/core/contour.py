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
"""

from __future__ import annotations

import cv2
import numpy as np

from .config import ContourKind

__all__ = ["ContourError", "dilate", "outer_contour", "shape_outline", "signed_area", "upper_half"]


class ContourError(ValueError):
    """A mask has no usable contour."""


def _as_uint8(mask: np.ndarray) -> np.ndarray:
    """A boolean or 0/1 mask as contiguous ``uint8`` without copying when possible."""
    mask = np.ascontiguousarray(mask)
    return mask.view(np.uint8) if mask.dtype == np.bool_ else mask.astype(np.uint8)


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


def outer_contour(mask: np.ndarray, *, simplify: bool = False) -> np.ndarray:
    """Outer boundary of the largest connected part of ``mask``, int32 ``(K, 2)`` ``[x, y]``.

    Starts at the top-most, then left-most boundary pixel and runs clockwise on screen.
    ``simplify`` keeps only the corners of straight runs (``CHAIN_APPROX_SIMPLE``).
    """
    if mask.ndim != 2:
        raise ContourError(f"mask must be 2-D, got shape {mask.shape}")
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
    if not upper_mask.any():
        raise ContourError("upper half is empty: no contour")
    margin = dilation_px + 2
    contour = outer_contour(dilate(_pad(upper_mask, margin), dilation_px)) - margin
    if kind == "closed":
        return contour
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
