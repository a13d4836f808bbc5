"""Heads and shoulders on a domain's top profile (used to split people and to check a person).

A domain's *top profile* holds, for every image column of its box, the height above the floor
(mm; along -y without a floor) of the column's top-most pixel, and that pixel's position along
the across axis (m).  Seen from a roughly level camera, a person's head is a peak of this
profile that is head-wide just below its top and shoulder-wide lower down; a raised arm is
narrow at both depths, a chair back or a cupboard is wide at both.

The idea is PCL's (the ground-based people detector's head-based subclustering finds heads as
local maxima of a height map); the widths are measured here in metres along the floor.

:func:`top_profile` and :func:`head_columns` are the rule written in numpy; the pipeline runs
the compiled kernels of ``_person.pyx`` (``_person.top_profile``, ``_person.head_columns`` and
the batches of ``candidates.split_people`` and ``person_checks.person_checks``), which give
the same columns, profiles and heads to the bit (``tests/test_person_kernel.py``: random
profiles and masks, every candidate domain of the real frames).  Measured with line_profiler
on the bench frames, the numpy version cost ~0.3 ms per domain, almost all of it call
overhead (``maximum_filter1d``, ``_span_m``'s ``flatnonzero`` / ``searchsorted``); the kernel
takes a few microseconds.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1: the domains whose top profiles are read (the
       head rule is this project's, see ``docs/pipeline.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.ndimage import maximum_filter1d

from . import _person
from .floor import floor_axes
from .frame import FloorPlane
from .kernels import require_kernel

__all__ = ["HeadRule", "TopProfile", "across_axis", "head_columns", "top_profile"]

_KERNEL_VERSION = 2
require_kernel(_person, _KERNEL_VERSION)


@dataclass(frozen=True)
class HeadRule:
    """What counts as a head (metres): a peak, the highest column within ``peak_m`` of it, that
    is ``head_width_m`` (low, high) wide ``head_depth_m`` below its top and at least
    ``shoulder_width_m`` wide ``shoulder_drop_m`` below it; heads lie ``min_gap_m`` apart."""

    head_depth_m: float
    head_width_m: tuple[float, float]
    shoulder_drop_m: float
    shoulder_width_m: float
    min_gap_m: float
    peak_m: float

    def kernel_args(self) -> tuple[float, float, float, float, float, float, float]:
        """The rule as the kernels of ``_person.pyx`` take it: ``(head_depth_m, head_low_m,
        head_high_m, shoulder_drop_m, shoulder_width_m, min_gap_m, peak_m)``."""
        low, high = self.head_width_m
        return (
            float(self.head_depth_m),
            float(low),
            float(high),
            float(self.shoulder_drop_m),
            float(self.shoulder_width_m),
            float(self.min_gap_m),
            float(self.peak_m),
        )


@dataclass(frozen=True, eq=False)
class TopProfile:
    """``top`` float64 (columns,): mm, -inf where the domain has no pixel in the column;
    ``across`` float64 (columns,): m, nan there."""

    top: np.ndarray
    across: np.ndarray


@lru_cache(maxsize=8)
def across_axis(floor: FloorPlane | None) -> np.ndarray:
    """The across axis (float32 (3,), read-only): the camera's x projected onto the floor, or x
    itself.  Cached: the candidates and the checks of one frame ask for the same floor's, and
    ``floor_axes`` costs ~10 us."""
    if floor is None:
        axis = np.array([1.0, 0.0, 0.0], dtype=np.float32)
    else:
        axis = np.ascontiguousarray(floor_axes(floor)[1], dtype=np.float32)
    axis.setflags(write=False)
    return axis


def top_profile(
    inside: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    x0: int,
    y0: int,
    ku: np.ndarray,
    kv: np.ndarray,
    axis: np.ndarray,
) -> TopProfile:
    """The top profile of a domain whose mask in its box (top-left ``(x0, y0)``) is ``inside``.

    ``height`` and ``depth`` are the frame's (H, W) heights (mm) and depth (uint16 mm); ``ku``
    (1, W) and ``kv`` (H, 1) its ray factors; ``axis`` the across axis (:func:`across_axis`).
    """
    columns = np.flatnonzero(inside.any(axis=0))
    rows = y0 + np.argmax(inside[:, columns], axis=0)
    image_columns = x0 + columns
    top = np.full(inside.shape[1], -np.inf)
    top[columns] = height[rows, image_columns]
    z = depth[rows, image_columns].astype(np.float32)
    across = np.full(inside.shape[1], np.nan)
    across[columns] = (axis[0] * ku[0, image_columns] + axis[1] * kv[rows, 0] + axis[2]) * z / 1000.0
    return TopProfile(top=top, across=across)


def head_columns(profile: TopProfile, rule: HeadRule, *, max_heads: int) -> list[int]:
    """Box columns of the heads on ``profile``, left to right (at most ``max_heads``).

    Candidates are the local maxima of the profile over a window of ``rule.peak_m`` (in
    columns at the domain's column pitch), tried from the highest down; one within ``peak_m``
    of a higher one already tried is the same peak (a flat top).  A candidate is a head when
    the contiguous columns around it reaching within ``head_depth_m`` of its top span
    ``head_width_m`` and those reaching within ``shoulder_drop_m`` span ``shoulder_width_m``,
    and it lies ``min_gap_m`` from every higher head.  The small window lets a head beside a
    raised hand count: the hand is higher, but the shoulder between them is lower than both.
    """
    top, across = profile.top, profile.across
    positions = np.flatnonzero(np.isfinite(top))
    if len(positions) < 3:
        return []
    # m per column along the across axis, for the window of the local maxima
    pitch = abs(float(across[positions[-1]] - across[positions[0]])) / max(positions[-1] - positions[0], 1)
    window = max(3, round(rule.peak_m / max(pitch, 1e-6)) | 1)
    local_max = maximum_filter1d(top, window, mode="constant", cval=-np.inf)
    peaks = positions[top[positions] >= local_max[positions]]
    low, high = rule.head_width_m
    heads: list[int] = []
    tried: list[float] = []
    for column in peaks[np.argsort(-top[peaks], kind="stable")].tolist():
        position = float(across[column])
        if any(abs(position - t) < rule.peak_m for t in tried):
            continue
        tried.append(position)
        if any(abs(position - float(across[h])) < rule.min_gap_m for h in heads):
            continue
        if not low <= _span_m(top, across, column, top[column] - 1000.0 * rule.head_depth_m) <= high:
            continue
        if _span_m(top, across, column, top[column] - 1000.0 * rule.shoulder_drop_m) >= rule.shoulder_width_m:
            heads.append(column)
            if len(heads) >= max_heads:
                break
    return sorted(heads)


def _span_m(top: np.ndarray, across: np.ndarray, column: int, level: float) -> float:
    """Across extent (m) of the contiguous columns around ``column`` whose top is >= ``level``."""
    below = np.flatnonzero(top < level)
    after = int(np.searchsorted(below, column))
    left = int(below[after - 1]) + 1 if after > 0 else 0
    right = int(below[after]) if after < len(below) else len(top)
    inside = across[left:right]
    inside = inside[~np.isnan(inside)]
    return float(inside.max() - inside.min()) if len(inside) else 0.0
