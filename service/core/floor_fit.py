"""The floor found in the depth frame itself (paper §2.1, floor removal).

The paper removes "the floor part which constituted a point group existing at a certain
height ... based on the assumption that the height at which the RGB-D sensor was installed was
known" (§2.1).  Robots rarely know their floor plane to the 50 mm of the floor tolerance, so
this module fits the plane ``a*x + b*y + c*z + d = 0`` (camera frame, metres, x right, y down,
z forward; unit normal up, ``d`` = camera height, see :class:`~service.core.frame.FloorPlane`)
from the depth image, alone or near a prior plane.  The caller passes the resulting plane to
floor removal (``floor.remove_floor``) and the size gate's up axis (``floor.height_and_width_axes``).

Modes
-----
The caller says what it knows with ``prior`` and ``given``:

- ``fit_floor(depth, k, prior=P, given=True)``: the frame came with a floor ``P`` (the robot's
  sensor height, pitch and roll).  Result ``"refined"``: the plane within ``prior_max_angle_deg``
  and ``prior_max_offset_m`` of ``P`` that the frame shows; or ``"given"``: no such plane
  passes the checks (no floor in view, or the floor is farther from ``P`` than the bounds), and
  ``P`` is returned unchanged.  Never a plane outside ``P``'s bounds, and never ``"none"``.
- ``fit_floor(depth, k, prior=P)``: no floor came with the frame; ``P`` is a tracking prior
  (``service.floor_tracker.FloorTracker.prior``: the smoothed plane of earlier frames).  The
  search looks near ``P`` first (48 hypotheses instead of 256, voters in the band that the
  bounds allow), then, if nothing near ``P`` passes, as with no prior.  Result ``"fitted"`` or
  ``"none"``.
- ``fit_floor(depth, k)``: the full search.  Result ``"fitted"`` or ``"none"``.

A ``"fitted"`` plane always lies within the settings' absolute bounds (camera height 0.2-2.5 m,
pitch and roll within 35 degrees); a ``"refined"`` one within the bounds around the given plane
only, so a camera that says it looks 47 degrees down is refined although a full search rejects
that tilt.

Method
------
1. **Sample.**  Every ``stride``-th pixel in both directions (about ``max_samples`` grid points:
   8 px on 640x480) is back-projected to metres.
2. **Voters.**  Only plausible floor points vote: with no prior, the valid points below the
   optical centre (a level-ish camera sees its floor there; ceilings and the tops of the room
   are left out, and the scoring costs half); near a prior, the points within the band that a
   plane inside the prior's bounds can reach.
3. **Seeds.**  Hypotheses are drawn from the voters whose step to the grid point one row below
   is nearly horizontal (within the largest pitch, plus ``seed_margin_deg``, of the horizontal):
   true on a floor, false on walls and people.  On office1 a third of the voters are seeds and
   the floor's share rises from 10 % of the voters to 26 % of the seeds.
4. **Hypotheses.**  ``hypotheses`` seed triples at once: half local right triangles on the grid
   (a small floor patch, 4 % of office1, is then still hit by several all-floor triples; uniform
   triples need thousands), half drawn anywhere.  Each plane is oriented up (``b < 0``) and kept
   only within the bounds.
5. **Preemptive scoring** (Nistér 2003).  Each hypothesis is scored on ``preemptive_points``
   random voters, the best ``rescored`` again on all of them.  The score counts the inliers
   (within ``inlier_mm``) minus the points just above the plane (one to three tolerances: the
   rest of a wall or person that a plane through a horizontal slice of it cuts) minus the points
   more than ``below_mm`` under it (nothing is seen through a floor).
6. **Least squares.**  ``refine_iterations`` total-least-squares passes (the smallest eigenvector
   of the inliers' scatter) on all valid points, the inlier band narrowing to three robust
   standard deviations of the residuals.
7. **The lowest plane wins.**  While at least the minimum support lies more than ``below_mm``
   under the plane, the search is repeated among those points; a lower plane that passes the
   checks replaces it.
8. **Checks.**  A floor needs ``min_support`` of the frame's grid points as inliers, covers
   ``min_area_m2`` (its inliers binned in ``area_cell_m`` squares on the plane), has at most
   ``max_under_fraction`` of its inlier count under it and at most ``max_above_fraction`` in
   the band just above it.

Decisions, with the measurements behind them
--------------------------------------------
(``bench/bench_floor_fit.py`` on the real frames of ``../shared/data`` and the hand-made reference
planes of ``service/floor_references.json``.)

- **Table or floor: the lowest well-supported plane.**  A table top is horizontal and below the
  camera too, and often larger in view than the floor.  The camera cannot see through the floor,
  so nothing real lies under it, while a table has the floor beside, beyond or beneath it: a plane
  with more than a tenth of its inlier count under it is not a floor, and a lower plane that passes
  the checks replaces it.  A synthetic table filling seven times the floor's pixels gives the floor
  (tests/test_floor_fit.py).  When no floor is in view at all (a camera looking down on a table
  top), a single frame cannot tell and the table top is returned: on the 18 organized mOSD tabletop
  frames the fit gives the table (0.59 m below the camera) in the 4 whose camera pitch is 34
  degrees and nothing in the other 14 (13 pitched 36-43 degrees, past the bound, and test60,
  whose table lies at 33 degrees pitch and 8 degrees roll, at the bound); with
  ``max_pitch_deg = 60`` it gives the table in all 18.  A given floor keeps a robot out of that
  trap (a table top 0.6-0.8 m above the floor is far outside the 0.25 m offset bound, so the
  result is ``"given"``); a tracking prior does not, since nothing near it is found and the full
  search takes over.
- **Floor thresholds** (every accepted real floor against every rejected plane, seed 0):
  covered area of the accepted floors 1.16 m^2 or more (capture0002's strip; UvA 00000's plane
  0.56), of the rejected slices through close people (skeltrack) 0.44 m^2 or less:
  ``min_area_m2 = 0.5``.  Points just above, per inlier: accepted floors at most 0.61 (boxes
  standing on capture0002's floor strip), rejected slices 0.73 or more:
  ``max_above_fraction = 0.7``.  Points under, per inlier: accepted floors at most 0.083 (uc3m
  empty_lab2, its floor a strip at the bottom), rejected planes through people and furniture
  (UvA, pcl:person) from 0.18: ``max_under_fraction = 0.1``.
- **Close upper bodies** (skeltrack, UvA): a horizontal slice through a torso has enough inliers
  (over the 1 % minimum) but is a curve on the plane, not a surface (the area check), and has the
  rest of the body just above it: all 12 skeltrack frames give ``"none"``.  Of the 8 UvA frames
  (a handheld camera walking round a seated person), 5 give ``"none"``; 00000 and 00001 give a
  horizontal surface at the lower left 1.0 and 0.94 m down (furniture, by the look of the
  rendered depth), 00007 a strip along the bottom 2.2 m down; no ground truth says what these
  are, and the seeds disagree on 00000 and 00002 (bench/bench_floor_fit.py).
- **Voters below the optical centre** (no prior): the reference frames' floors lie there (the
  PCL ones, pitched 32-47 degrees down, see floor above it too; least squares and the checks use
  all valid points).

Cost
----
``bench/bench_floor_fit.py``, one thread, 640x480: 0.46-0.84 ms per frame without a prior
(median 0.60 ms on 9 real frames, 0.77 ms on the 7 synthetic rooms; 1.14 ms on uva:00003,
whose rejected planes send it through the lower-plane search); about the same with a tracking
prior or a confirmed given floor; 0.14-0.27 ms when a given floor is kept.  Measured while other
jobs kept both cores busy: the bench's reference workload ran in 3.5 ms against 1.92 ms on the
idle machine (README), so idle figures should be near half of these.  The time goes to the
number of numpy calls (about 360 Python-level calls a frame, on arrays of 250-5000 elements),
not to the pixels: ``max_samples = 3072`` instead of 4800 saved 13 % and fitted office1 and
empty_lab worse.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1: the floor the paper removes, which it assumes known (the
       fit is this project's, see ``docs/pipeline.md``).
.. [2] D. Nistér, "Preemptive RANSAC for live structure and motion estimation", ICCV 2003.
.. [3] M. A. Fischler and R. C. Bolles, "Random sample consensus", Comm. ACM 24(6), 1981.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from . import _floor
from .frame import FloorPlane, FrameError, Intrinsics
from .kernels import require_kernel

__all__ = [
    "FloorFit",
    "FloorFitSettings",
    "FloorSource",
    "fit_floor",
    "plane_angle_deg",
    "sensor_pose",
]

FloorSource = Literal["given", "fitted", "refined", "none"]

_KERNEL_VERSION = 1
require_kernel(_floor, _KERNEL_VERSION)


@dataclass(frozen=True)
class FloorFitSettings:
    """Parameters of :func:`fit_floor`; every length in the unit its name says.  The module
    docstring gives the measurements behind the thresholds.

    Attributes
    ----------
    max_samples : int
        About this many grid points are sampled from a frame (stride = ceil(sqrt(H W /
        max_samples)): 8 px on 640x480).
    max_depth_mm : int
        Readings beyond this are ignored (as ``DetectorConfig.max_depth_mm``).
    min_height_m, max_height_m : float
        Plausible camera heights above the floor (the fitted real floors: 0.46-2.21 m).
    max_pitch_deg, max_roll_deg : float
        Largest camera pitch (either way) and roll accepted without a prior.
    inlier_mm : float
        A point supports a plane when it lies closer than this to it: three times the RMS of
        the reference fits on their marked floor (1-12 mm, Kinect v1 and 8-bit uc3m depth).
    below_mm : float
        A point more than this under a plane counts against it and starts the search for a
        lower one.
    min_support : float
        Fraction of the frame's grid points (valid or not) that must support the plane (1 %:
        48 points on 640x480; the smallest real floor, uc3m empty_lab2's strip, has 108).
    min_area_m2 : float
        Floor area the inliers must cover, counted in ``area_cell_m`` squares on the plane.
    area_cell_m : float
        Side of those squares.
    max_under_fraction, max_above_fraction : float
        Most points under the plane, and in the band one to three ``inlier_mm`` above it, per
        inlier.
    seed_margin_deg : float
        Seeds take steps down the image up to ``max_pitch_deg`` plus this from the horizontal
        (the prior's angle bound plus this near a prior).
    hypotheses : int
        Seed triples drawn per search (half of them local, see ``local_radius``).
    prior_hypotheses : int
        Seed triples drawn per search near a prior.
    local_radius : int
        The second and third points of a local triple lie 2 to this many grid cells from the
        first (along its row and its column).
    preemptive_points : int
        Random voters on which every hypothesis is scored first.
    rescored : int
        The best hypotheses of that first score are scored again on all voters.
    refine_iterations : int
        Least-squares passes on the winner's inliers.
    max_lower_searches : int
        How many times a lower plane may replace the current one.
    prior_max_angle_deg, prior_max_offset_m : float
        A plane is "near" a prior when their normals differ by at most this angle and their
        offsets ``d`` (camera heights) by at most this much.
    """

    max_samples: int = 4800
    max_depth_mm: int = 8000
    min_height_m: float = 0.2
    max_height_m: float = 2.5
    max_pitch_deg: float = 35.0
    max_roll_deg: float = 35.0
    inlier_mm: float = 30.0
    below_mm: float = 100.0
    min_support: float = 0.01
    min_area_m2: float = 0.5
    area_cell_m: float = 0.2
    max_under_fraction: float = 0.1
    max_above_fraction: float = 0.7
    seed_margin_deg: float = 10.0
    hypotheses: int = 256
    prior_hypotheses: int = 48
    local_radius: int = 6
    preemptive_points: int = 160
    rescored: int = 8
    refine_iterations: int = 3
    max_lower_searches: int = 2
    prior_max_angle_deg: float = 10.0
    prior_max_offset_m: float = 0.25

    def __post_init__(self) -> None:
        checks = [
            (self.max_samples >= 100, "max_samples must be >= 100"),
            (self.max_depth_mm > 0, "max_depth_mm must be > 0"),
            (0 < self.min_height_m < self.max_height_m, "need 0 < min_height_m < max_height_m"),
            (0 <= self.max_pitch_deg < 90, "max_pitch_deg must lie in [0, 90)"),
            (0 <= self.max_roll_deg < 90, "max_roll_deg must lie in [0, 90)"),
            (self.inlier_mm > 0, "inlier_mm must be > 0"),
            (self.below_mm > 0, "below_mm must be > 0"),
            (0 < self.min_support < 1, "min_support must lie in (0, 1)"),
            (self.min_area_m2 >= 0, "min_area_m2 must be >= 0"),
            (self.area_cell_m > 0, "area_cell_m must be > 0"),
            (self.max_under_fraction >= 0, "max_under_fraction must be >= 0"),
            (self.max_above_fraction >= 0, "max_above_fraction must be >= 0"),
            (0 <= self.seed_margin_deg < 90, "seed_margin_deg must lie in [0, 90)"),
            (self.hypotheses >= 2, "hypotheses must be >= 2"),
            (self.prior_hypotheses >= 2, "prior_hypotheses must be >= 2"),
            (self.local_radius >= 1, "local_radius must be >= 1"),
            (self.preemptive_points >= 10, "preemptive_points must be >= 10"),
            (self.rescored >= 1, "rescored must be >= 1"),
            (self.refine_iterations >= 1, "refine_iterations must be >= 1"),
            (self.max_lower_searches >= 0, "max_lower_searches must be >= 0"),
            (0 < self.prior_max_angle_deg < 90, "prior_max_angle_deg must lie in (0, 90)"),
            (self.prior_max_offset_m > 0, "prior_max_offset_m must be > 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"FloorFitSettings: {message}")


@dataclass(frozen=True)
class FloorFit:
    """What :func:`fit_floor` found.

    Attributes
    ----------
    plane : FloorPlane or None
        The plane to use; ``None`` exactly when ``source`` is ``"none"``.
    source : {"given", "fitted", "refined", "none"}
        Where the plane comes from (see the module docstring's table).
    inliers : int
        Sampled grid points within ``inlier_mm`` of ``plane`` (0 when there is none).
    rms_mm : float
        RMS distance of those points to the plane, mm (``nan`` without inliers).
    reason : str
        One sentence saying why this source.
    """

    plane: FloorPlane | None
    source: FloorSource
    inliers: int
    rms_mm: float
    reason: str

    def __post_init__(self) -> None:
        if self.source not in ("given", "fitted", "refined", "none"):
            raise ValueError(f"FloorFit: unknown source {self.source!r}")
        if (self.plane is None) != (self.source == "none"):
            raise ValueError(f"FloorFit: source {self.source!r} with plane {self.plane!r}")


def sensor_pose(plane: FloorPlane) -> tuple[float, float, float]:
    """``(height_m, pitch_deg, roll_deg)`` of the camera above ``plane``.

    The inverse of :meth:`FloorPlane.from_sensor_pose`: pitch > 0 tilts the optical axis down,
    roll > 0 turns the camera clockwise about it as seen from behind.
    """
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, -plane.c))))
    roll = math.degrees(math.atan2(-plane.a, -plane.b))
    return plane.d, pitch, roll


def plane_angle_deg(first: FloorPlane, second: FloorPlane) -> float:
    """The angle between the two planes' up normals, degrees."""
    cosine = first.a * second.a + first.b * second.b + first.c * second.c
    return math.degrees(math.acos(max(-1.0, min(1.0, cosine))))


# --------------------------------------------------------------------------------------------
# sampling
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Grid:
    """The sampled pixels, row-major over a ``shape`` grid of ``n`` points: ``xyz`` float32
    ``(3, n)``, camera coordinates in metres; ``valid`` and ``below_centre`` bool ``(n,)``;
    ``n_valid`` the number of valid points; ``valid_xyz`` their coordinates and ``down`` the
    voters without a prior (the valid points below the optical centre, see the module
    docstring)."""

    xyz: np.ndarray
    valid: np.ndarray
    below_centre: np.ndarray
    shape: tuple[int, int]
    n_valid: int
    valid_xyz: np.ndarray
    down: _Voters


def _stride(shape: tuple[int, int], max_samples: int) -> int:
    return max(1, math.ceil(math.sqrt(shape[0] * shape[1] / max_samples)))


@lru_cache(maxsize=16)
def _grid_rays(
    shape: tuple[int, int], intrinsics: Intrinsics, stride: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray factors ``x/z`` ``(1, w)`` and ``y/z`` ``(h, 1)`` of the sampled pixels (the centre
    pixel of each ``stride`` block) and which grid points lie below the optical centre."""
    offset = stride // 2
    cols = np.arange(offset, shape[1], stride, dtype=np.float64)
    rows = np.arange(offset, shape[0], stride, dtype=np.float64)
    kx = ((cols - intrinsics.cx) / intrinsics.fx).astype(np.float32)[None, :]
    ky = ((rows - intrinsics.cy) / intrinsics.fy).astype(np.float32)[:, None]
    below = np.repeat(rows > intrinsics.cy, len(cols))
    for array in (kx, ky, below):
        array.setflags(write=False)
    return kx, ky, below


def _sample(depth: np.ndarray, intrinsics: Intrinsics, settings: FloorFitSettings) -> _Grid:
    size = (int(depth.shape[0]), int(depth.shape[1]))
    stride = _stride(size, settings.max_samples)
    kx, ky, below = _grid_rays(size, intrinsics, stride)
    raw = depth[stride // 2 :: stride, stride // 2 :: stride]
    # one compiled pass for numpy's z = raw * float32(0.001), x = kx z, y = ky z,
    # valid = (raw > 0) & (raw <= max_depth_mm), down = valid & below_centre and the points
    # of both (xyz.compress(valid, axis=1), xyz.compress(down, axis=1))
    xyz = np.empty((3, raw.shape[0] * raw.shape[1]), dtype=np.float32)
    valid = np.empty(xyz.shape[1], dtype=bool)
    down = np.empty(xyz.shape[1], dtype=bool)
    n_valid, valid_xyz, down_xyz = _floor.sample(
        raw, kx.reshape(-1), ky.reshape(-1), settings.max_depth_mm, below.view(np.uint8), xyz,
        valid.view(np.uint8), down.view(np.uint8),
    )  # fmt: skip
    shape = (int(raw.shape[0]), int(raw.shape[1]))
    return _Grid(xyz, valid, below, shape, n_valid, valid_xyz, _Voters(down, down_xyz))


@dataclass(frozen=True, eq=False)
class _Voters:
    """The grid points allowed to vote (``mask``, bool over the grid) and their coordinates
    (``xyz``, float32 ``(3, m)``)."""

    mask: np.ndarray
    xyz: np.ndarray

    @classmethod
    def of(cls, grid: _Grid, mask: np.ndarray) -> _Voters:
        return cls(mask, _floor.compress(grid.xyz, mask.view(np.uint8)))


class _Draws:
    """Uniform [0, 1) numbers for one call, read in order from a table that a seeded
    ``numpy.random.Generator`` fills once per seed: making a Generator costs ~12 us here, a
    thirtieth of the budget; the same seed always gives the same numbers, and the global RNG
    is never touched."""

    _SIZE = 16384

    def __init__(self, seed: int) -> None:
        self._table = _draw_table(seed, self._SIZE)
        self.cursor = 0

    def take(self, rows: int, cols: int) -> np.ndarray:
        """The next ``rows * cols`` numbers as a ``(rows, cols)`` array (wrapping round)."""
        size = rows * cols
        if size > self._SIZE:
            raise ValueError(f"at most {self._SIZE} random numbers at once, asked for {size}")
        if self.cursor + size > self._SIZE:
            self.cursor = 0
        block = self._table[self.cursor : self.cursor + size].reshape(rows, cols)
        self.cursor += size
        return block


@lru_cache(maxsize=4)
def _draw_table(seed: int, size: int) -> np.ndarray:
    table = np.random.default_rng(seed).random(size)
    table.setflags(write=False)
    return table


# --------------------------------------------------------------------------------------------
# bounds, seeds and hypotheses
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Bounds:
    """Which planes are admissible (absolute bounds, None where not applied, and the bounds
    around a prior), and the cone (axis, sin^2 of the half-angle) of the seeds' test."""

    min_d: float
    max_d: float
    max_abs_c: float | None  # sin(max pitch): |c| = |sin(pitch)|
    tan_roll: float | None  # tan(max roll): |a| <= tan_roll * (-b)
    cone_axis: np.ndarray
    cone_sin2: float
    prior: np.ndarray | None = None  # (a, b, c) of the prior; its offset bound is min_d, max_d
    min_cos: float = 1.0

    def admit(self, normals: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Bool mask over hypotheses: ``normals`` ``(3, k)`` (unit, up), offsets ``d`` ``(k,)``;
        NaN normals or offsets are never admitted."""
        ok = (d >= self.min_d) & (d <= self.max_d)
        if self.max_abs_c is not None:
            ok &= np.abs(normals[2]) <= self.max_abs_c
        if self.tan_roll is not None:
            ok &= np.abs(normals[0]) <= self.tan_roll * -normals[1]
        if self.prior is not None:
            ok &= self.prior @ normals >= self.min_cos
        return ok

    def admitted(self, normals: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The admitted hypotheses: ``normals.compress(ok, axis=1), d.compress(ok)`` with ``ok
        = admit(normals, d)`` for float32 ``normals`` ``(3, k)`` and ``d`` ``(k,)``, in one
        compiled pass (the prior's cosines stay numpy's ``@``)."""
        prior_cos = None if self.prior is None else self.prior @ normals
        return _floor.admit(
            normals,
            d,
            self.min_d,
            self.max_d,
            0.0 if self.max_abs_c is None else self.max_abs_c,
            self.max_abs_c is not None,
            0.0 if self.tan_roll is None else self.tan_roll,
            self.tan_roll is not None,
            prior_cos,
            self.min_cos,
        )

    def admits(self, normal: tuple[float, float, float], d: float) -> bool:
        """``admit`` of one plane given in float64 (the refined plane), in Python floats
        without a prior (the same float64 comparisons as numpy's)."""
        if self.prior is not None:
            return bool(self.admit(np.array(normal)[:, None], np.array([d]))[0])
        a, _, c = normal
        ok = d >= self.min_d and d <= self.max_d
        if self.max_abs_c is not None:
            ok = ok and abs(c) <= self.max_abs_c
        if self.tan_roll is not None:
            ok = ok and abs(a) <= self.tan_roll * -normal[1]
        return bool(ok)


def _cone_sin2(angle: float, margin_deg: float) -> float:
    return math.sin(min(math.radians(89.0), angle + math.radians(margin_deg))) ** 2


@lru_cache(maxsize=8)
def _absolute_bounds(settings: FloorFitSettings) -> _Bounds:
    pitch = math.radians(settings.max_pitch_deg)
    return _Bounds(
        min_d=settings.min_height_m,
        max_d=settings.max_height_m,
        max_abs_c=math.sin(pitch),
        tan_roll=math.tan(math.radians(settings.max_roll_deg)),
        # a step down the image along a floor rises from the horizontal by at most the pitch
        cone_axis=np.array([0.0, -1.0, 0.0], dtype=np.float32),
        cone_sin2=_cone_sin2(pitch, settings.seed_margin_deg),
    )


def _prior_bounds(prior: FloorPlane, settings: FloorFitSettings, *, absolute: bool) -> _Bounds:
    """Planes within ``prior_max_angle_deg`` and ``prior_max_offset_m`` of ``prior`` (and within
    the absolute bounds too when ``absolute``)."""
    offset = settings.prior_max_offset_m
    angle = math.radians(settings.prior_max_angle_deg)
    axis = np.array(prior.as_tuple()[:3], dtype=np.float32)
    if absolute:
        base = _absolute_bounds(settings)
        min_d, max_d = max(prior.d - offset, base.min_d), min(prior.d + offset, base.max_d)
        max_abs_c, tan_roll = base.max_abs_c, base.tan_roll
    else:
        min_d, max_d, max_abs_c, tan_roll = max(prior.d - offset, 1e-3), prior.d + offset, None, None
    return _Bounds(
        min_d=min_d,
        max_d=max_d,
        max_abs_c=max_abs_c,
        tan_roll=tan_roll,
        cone_axis=axis,
        cone_sin2=_cone_sin2(angle, settings.seed_margin_deg),
        prior=axis,
        min_cos=math.cos(angle),
    )


def _seeds(grid: _Grid, voters: np.ndarray, bounds: _Bounds) -> np.ndarray:
    """The voters that draw hypotheses: those whose step to the grid point one row below runs
    along a surface whose normal may lie in the bounds' cone (``|axis . step| <= sin(cone)
    |step|``).  On a floor that step is (nearly) horizontal, on a wall or a person (nearly)
    vertical: on office1 a third of the voters are seeds, and the floor's share among them
    is 26 % instead of 10 % among the voters."""
    rows, cols = grid.shape
    # the rows holding voters, but the last: grid indices first .. last (found by the kernel
    # for the cone axis (0, -1, 0), whose product with a step is -dy exactly)
    first, last, along = -1, -1, None
    if bounds.cone_axis.tolist() != [0.0, -1.0, 0.0]:
        first, last = _floor.seed_span(voters.view(np.uint8), rows, cols)
        if first < last:
            step = grid.xyz[:, first + cols : last + cols] - grid.xyz[:, first:last]
            along = bounds.cone_axis @ step
    # level = along^2 <= float32(sin^2) (step * step).sum(axis=0), and a voter above a valid point
    seeds = np.empty_like(voters)
    _floor.seeds(
        grid.xyz,
        grid.valid.view(np.uint8),
        voters.view(np.uint8),
        cols,
        first,
        last,
        np.float32(bounds.cone_sin2),
        along,
        seeds.view(np.uint8),
    )
    return seeds


def _hypotheses(
    grid: _Grid, seeds: np.ndarray, count: int, radius: int, draws: _Draws
) -> tuple[np.ndarray, np.ndarray]:
    """Up-oriented unit normals ``(3, count)`` and offsets ``(count,)`` of planes through
    triples of ``seeds`` (bool over the grid).  The first half are local right triangles on
    the grid: the second point 2..``radius`` columns left or right of the first, the third
    2..``radius`` rows above or below it (clipped at the first and last rows; a column step
    past a row's end wraps to the next row).  The rest are drawn anywhere among the seeds.
    Triples with a point off the seeds or of less than 1 cm^2 (|u x v| is twice the
    triangle's area) get NaN, which no bound admits."""
    cursor = draws.cursor
    uniform = draws.take(5, count)  # three picks, then the two steps of the local triples
    normals = np.empty((3, count), dtype=np.float32)
    d = np.empty(count, dtype=np.float32)
    # one compiled pass for numpy's picks, clipped takes, cross products, lengths and offsets
    if not _floor.hypotheses(
        grid.xyz, seeds.view(np.uint8), uniform, count, radius, grid.shape[1], normals, d
    ):
        draws.cursor = cursor  # fewer than 3 seeds: nothing drawn
        return np.zeros((3, 0), np.float32), np.zeros(0, np.float32)
    return normals, d


# --------------------------------------------------------------------------------------------
# one search: preemptive scoring, least squares
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Candidate:
    normal: tuple[float, float, float]  # unit, up
    d: float
    inliers: int
    rms_mm: float
    area_m2: float
    above: int  # valid points between one and three inlier tolerances above the plane
    under: int  # valid points more than below_mm under the plane

    def plane(self) -> FloorPlane:
        return FloorPlane(*self.normal, self.d)


def _score(distance: np.ndarray, tolerance: np.float32, below: np.float32) -> np.ndarray:
    """Per row of signed distances ``(k, n)``: the inliers, minus the points in the band just
    above (one to three tolerances: the rest of a vertical surface that the plane cuts), minus
    the points more than ``below`` under the plane (nothing is seen through a floor)."""
    weight = (np.abs(distance) < tolerance).astype(np.float32)
    weight -= np.abs(distance - 2 * tolerance) < tolerance
    weight -= distance < -below
    return weight.sum(axis=1)


def _smallest_eigenvector(
    scatter: np.ndarray, guess: tuple[float, float, float]
) -> tuple[float, float, float]:
    """The unit eigenvector, oriented up (``b <= 0``), of the smallest eigenvalue of a 3x3
    scatter matrix: two steps of inverse iteration from ``guess`` with the adjugate (which has
    the inverse's eigenvectors).  A plane's smallest eigenvalue is ~1e-3 of the next (noise
    against extent), so two steps reach float precision; ``numpy.linalg.eigh`` costs ~8 us a
    call here, this ~1.5 us."""
    (a, b, c), (_, e, f), (_, _, i) = scatter.tolist()
    m00, m01, m02 = e * i - f * f, c * f - b * i, b * f - c * e
    m11, m12, m22 = a * i - c * c, b * c - a * f, a * e - b * b
    x, y, z = guess
    for _ in range(2):
        x, y, z = m00 * x + m01 * y + m02 * z, m01 * x + m11 * y + m12 * z, m02 * x + m12 * y + m22 * z
        norm = math.sqrt(x * x + y * y + z * z)
        if not norm > 0:
            return guess
        x, y, z = x / norm, y / norm, z / norm
    return (-x, -y, -z) if y > 0 else (x, y, z)


# The narrowest inlier band of the least-squares passes, metres.
_MIN_BAND = 0.010
# the largest bounding box, in cells, that _covered_area counts with the compiled pass (one byte
# per cell); beyond it, and beyond 4 cells per point, it sorts the points' cells instead
_MAX_GRID_CELLS = 1 << 24


def _least_squares(
    xyz: np.ndarray, normal: tuple[float, float, float], d: float, tolerance: float, iterations: int
) -> tuple[tuple[float, float, float], float, np.ndarray]:
    """Total least-squares refinement of a plane on its inliers among ``xyz`` (float32
    ``(3, n)``), ``iterations`` times.  The first pass takes the points within ``tolerance``;
    later passes only look at the points within three tolerances of the first pass's plane,
    and their inlier band narrows to three robust standard deviations of the inliers'
    residuals (1.4826 median |r|), within [``_MIN_BAND``, ``tolerance``], so the bottoms of
    boxes, feet and chair legs on a floor strip stop tilting it (the fitted height of
    capture0001, whose floor is a strip along the bottom, spread over 0.77-1.05 m across 12
    seeds with a fixed band, over 0.80-0.94 m with this one).
    Returns ``(normal, d, signed distances of all points less d)`` (``normal @ xyz``: the
    caller adds ``float32(d)``)."""
    near, distance, offset = xyz, np.array(normal, dtype=np.float32) @ xyz, np.float32(d)
    band = tolerance
    inside = np.empty(xyz.shape[1], dtype=np.uint8)
    for iteration in range(iterations):
        # compiled: distance += offset; inside = |distance| < band; the inliers
        # near.compress(inside, axis=1).astype(np.float64), centred on inliers.sum(axis=1) / count
        inliers, centre = _floor.centred_inliers(near, distance, offset, band, inside[: len(distance)])
        count = inliers.shape[1]
        if count < 3 or centre is None:
            break
        normal = _smallest_eigenvector(inliers @ inliers.T, normal)
        d = -(normal[0] * centre[0] + normal[1] * centre[1] + normal[2] * centre[2])
        if iteration + 1 < iterations:
            distance, offset = np.array(normal, dtype=np.float32) @ near, np.float32(0.0)
            # compiled: distance += float32(d); np.abs(distance.compress(inside)) partitioned
            # at count // 2 (adding 0 later changes no |distance|); after the first pass also
            # close = |distance| < 3 tolerance and near, distance compressed to it
            middle, close_near, close_distance = _floor.band_middle(
                near, distance, np.float32(d), inside[: len(distance)], count // 2,
                3 * tolerance if iteration == 0 else 0.0,
            )  # fmt: skip
            band = min(tolerance, max(_MIN_BAND, 3.0 * 1.4826 * middle))
            if close_near is not None and close_distance is not None:
                near, distance = close_near, close_distance
    return normal, float(d), np.array(normal, dtype=np.float32) @ xyz


def _covered_area(xyz: np.ndarray, normal: tuple[float, float, float], cell: float) -> float:
    """Area (m^2) of the ``cell``-sided squares on the plane with unit ``normal`` that hold at
    least one of the points ``xyz`` ``(3, n)``; the squares' sides run along the camera's x axis
    projected onto the plane and across it."""
    if xyz.shape[1] == 0:
        return 0.0
    a, b, c = normal
    norm = math.sqrt((1.0 - a * a) ** 2 + (a * b) ** 2 + (a * c) ** 2) or 1.0
    across = ((1.0 - a * a) / norm, -a * b / norm, -a * c / norm)
    along = (b * across[2] - c * across[1], c * across[0] - a * across[2], a * across[1] - b * across[0])
    scaled = np.array([across, along], dtype=np.float32) / np.float32(cell) @ xyz
    low, high = scaled.min(axis=1), scaled.max(axis=1)
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        return 0.0  # coordinates past float32: no area can be measured (refused intrinsics, mostly)
    cells = (np.floor(high) - np.floor(low) + 1.0).prod()
    if cells > max(_MAX_GRID_CELLS, 4 * scaled.shape[1]):
        # points spread over a vast plane (a degenerate camera model): the compiled pass would
        # allocate one byte per cell of their bounding box; count the distinct cells by sorting
        pairs = np.floor(np.clip(scaled, -(2.0**62), 2.0**62)).astype(np.int64)
        return float(np.unique(pairs, axis=1).shape[1]) * cell * cell
    # the distinct floor(scaled) pairs, counted in one compiled pass
    return float(_floor.occupied_cells(scaled)) * cell * cell


def _search(
    grid: _Grid,
    voters: _Voters,
    seeds: np.ndarray,
    valid_xyz: np.ndarray,
    bounds: _Bounds,
    count: int,
    settings: FloorFitSettings,
    draws: _Draws,
) -> _Candidate | None:
    """The best admissible plane through triples of ``seeds``, scored on the ``voters``,
    refined by least squares on all valid points (``valid_xyz``) and measured on them; None
    when no hypothesis, or the refined plane, is admissible."""
    normals, d = _hypotheses(grid, seeds, count, settings.local_radius, draws)
    normals, d = bounds.admitted(normals, d)
    if len(d) == 0:
        return None
    tolerance = np.float32(settings.inlier_mm / 1000.0)
    below = np.float32(settings.below_mm / 1000.0)
    points = voters.xyz
    # Preemptive scoring (Nister 2003): every hypothesis is scored on a few random voters, the
    # best few again on all of them.
    if len(d) > settings.rescored:
        # points.take((draws * points.shape[1]).astype(np.intp), axis=1), compiled
        probe = _floor.probe(points, draws.take(1, settings.preemptive_points)[0])
        # _score(normals.T @ probe + d[:, None]).argsort(kind="stable")[::-1][:rescored], compiled
        normals, d = _floor.top_rows(normals.T @ probe, d, normals, tolerance, below, settings.rescored)
    # int(_score(normals.T @ points + d[:, None]).argmax()), compiled
    best = _floor.best_row(normals.T @ points, d, tolerance, below)
    start = (float(normals[0, best]), float(normals[1, best]), float(normals[2, best]))
    normal, offset, distance = _least_squares(
        valid_xyz, start, float(d[best]), float(tolerance), settings.refine_iterations
    )
    if not bounds.admits(normal, offset):
        return None
    return _measure(valid_xyz, normal, offset, distance, settings)


def _measure(
    xyz: np.ndarray,
    normal: tuple[float, float, float],
    d: float,
    distance: np.ndarray,
    settings: FloorFitSettings,
) -> _Candidate | None:
    """The support of a plane among the points ``xyz`` (``distance``: their signed distances
    less ``d``, ``normal @ xyz`` in float32; modified in place)."""
    tolerance = np.float32(settings.inlier_mm / 1000.0)
    # distance += float32(d); inside = |distance| < tolerance; the inliers' distances and
    # points, the points just above (|distance - 2 tolerance| < tolerance) and those under
    # (distance < float32(-below)), in one compiled pass
    on_plane, points, above, under = _floor.measure(
        xyz, distance, np.float32(d), tolerance, np.float32(settings.below_mm / 1000.0)
    )
    inliers = len(on_plane)
    if inliers < 3:
        return None
    return _Candidate(
        normal,
        d,
        inliers,
        math.sqrt(float(on_plane @ on_plane) / inliers) * 1000.0,
        _covered_area(points, normal, settings.area_cell_m),
        above,
        under,
    )


def _failure(candidate: _Candidate | None, min_inliers: int, settings: FloorFitSettings) -> str | None:
    """Why ``candidate`` is not a floor, or None when it is one."""
    if candidate is None:
        return "no admissible plane"
    if candidate.inliers < min_inliers:
        return f"the best plane has {candidate.inliers} supporting points (< {min_inliers})"
    if candidate.area_m2 < settings.min_area_m2:
        return f"the best plane covers {candidate.area_m2:.2f} m^2 (< {settings.min_area_m2} m^2)"
    if candidate.under > settings.max_under_fraction * candidate.inliers:
        return f"the best plane has {candidate.under} points under it ({candidate.inliers} on it)"
    if candidate.above > settings.max_above_fraction * candidate.inliers:
        return (
            f"the best plane cuts a vertical surface ({candidate.above} points just above it, "
            f"{candidate.inliers} on it)"
        )
    return None


def _lowest(
    grid: _Grid,
    valid_xyz: np.ndarray,
    current: _Candidate,
    bounds: _Bounds,
    min_inliers: int,
    settings: FloorFitSettings,
    draws: _Draws,
) -> tuple[_Candidate, int]:
    """Replace ``current`` by a floor lower down while at least ``min_inliers`` valid points
    lie more than ``below_mm`` under it: hypotheses from the seeds among those points (anywhere
    in the image: beyond a table, the floor may show above the optical centre), scored on them.
    Returns the plane and how many times it was replaced."""
    replaced = 0
    below = np.float32(-settings.below_mm / 1000.0)
    for _ in range(settings.max_lower_searches):
        if current.under < min_inliers:
            break
        height = np.array(current.normal, dtype=np.float32) @ grid.xyz
        under = np.empty(len(height), dtype=bool)
        # compiled: height += float32(d); under = (height < below) & valid; their points
        voters = _Voters(
            under,
            _floor.under_voters(height, np.float32(current.d), below, grid.valid.view(np.uint8), grid.xyz,
                                under.view(np.uint8)),
        )  # fmt: skip
        lower = _search(
            grid, voters, _seeds(grid, under, bounds), valid_xyz, bounds, settings.hypotheses, settings, draws
        )
        if lower is None or _failure(lower, min_inliers, settings) is not None:
            break
        current, replaced = lower, replaced + 1
    return current, replaced


# --------------------------------------------------------------------------------------------
# the entry point
# --------------------------------------------------------------------------------------------


def _check_inputs(depth: object, intrinsics: object, prior: object, given: object, settings: object) -> None:
    if not isinstance(depth, np.ndarray):
        raise FrameError(f"depth must be a numpy array, got {type(depth).__name__}")
    if depth.ndim != 2 or depth.dtype != np.uint16:
        raise FrameError(
            f"depth must be uint16 millimetres of shape (H, W), got dtype {depth.dtype} shape {depth.shape}"
        )
    if depth.shape[0] < 2 or depth.shape[1] < 2:
        raise FrameError(f"depth must be at least 2x2 pixels, got shape {depth.shape}")
    if not isinstance(intrinsics, Intrinsics):
        raise FrameError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    if prior is not None and not isinstance(prior, FloorPlane):
        raise FrameError(f"prior must be a FloorPlane or None, got {type(prior).__name__}")
    if not isinstance(given, bool):
        raise ValueError(f"given must be a bool, got {type(given).__name__}")
    if given and prior is None:
        raise ValueError("given=True needs the frame's floor as prior")
    if not isinstance(settings, FloorFitSettings):
        raise ValueError(f"settings must be a FloorFitSettings, got {type(settings).__name__}")


def _prior_voters(grid: _Grid, prior: FloorPlane, settings: FloorFitSettings) -> np.ndarray:
    """Valid points that some plane within the prior's bounds could support: ``|h| <= offset +
    2 sin(angle / 2) |p| + inlier``, ``h`` the height above the prior, ``|p|`` the range."""
    xyz = grid.xyz
    height = np.array(prior.as_tuple()[:3], dtype=np.float32) @ xyz + np.float32(prior.d)
    reach = np.sqrt((xyz * xyz).sum(axis=0))
    reach *= np.float32(2.0 * math.sin(math.radians(settings.prior_max_angle_deg) / 2.0))
    reach += np.float32(settings.prior_max_offset_m + settings.inlier_mm / 1000.0)
    return grid.valid & (np.abs(height) <= reach)


def _support(valid_xyz: np.ndarray, plane: FloorPlane, tolerance_mm: float) -> tuple[int, float]:
    """Inlier count and RMS (mm) of ``plane`` among the valid grid points ``valid_xyz``."""
    distance = np.array(plane.as_tuple()[:3], dtype=np.float32) @ valid_xyz + np.float32(plane.d)
    on_plane = distance.compress(np.abs(distance) < tolerance_mm / 1000.0).astype(np.float64)
    if len(on_plane) == 0:
        return 0, math.nan
    return len(on_plane), math.sqrt(float(on_plane @ on_plane) / len(on_plane)) * 1000.0


def _pose_text(candidate: _Candidate) -> str:
    height, pitch, roll = sensor_pose(candidate.plane())
    return f"{height:.2f} m below the camera, pitch {pitch:.1f} deg, roll {roll:.1f} deg"


def fit_floor(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    *,
    prior: FloorPlane | None = None,
    given: bool = False,
    settings: FloorFitSettings = FloorFitSettings(),  # frozen: safe to share as a default
    rng_seed: int = 0,
) -> FloorFit:
    """Find the floor plane in one depth frame (paper §2.1: the floor to remove).

    Parameters
    ----------
    depth : ndarray of uint16, shape (H, W)
        Depth in millimetres, 0 = no reading.
    intrinsics : Intrinsics
        Pinhole intrinsics of the depth image, pixels.
    prior : FloorPlane, optional
        A plane to look near: the frame's own floor (``given=True``) or a tracking prior
        (``given=False``), see the module docstring's table.
    given : bool
        True when ``prior`` came with the frame (the robot's sensor height, pitch and roll):
        the result is then ``"refined"`` or ``"given"`` (``prior`` unchanged), never a plane
        outside the prior's bounds.  Needs ``prior``.
    settings : FloorFitSettings
        Bounds, tolerances and effort.
    rng_seed : int
        Seed of the ``numpy.random.Generator`` behind the random samples: the same frame,
        prior, settings and seed always give the same result.

    Returns
    -------
    FloorFit
        The plane (``None`` when no floor is visible), its source, support, RMS and reason.

    Raises
    ------
    FrameError
        If ``depth`` is not a uint16 (H, W) array of at least 2x2 pixels, has no reading
        between 1 and ``settings.max_depth_mm`` mm, or ``intrinsics`` or ``prior`` are of the
        wrong type.
    ValueError
        If ``given`` is True without a ``prior``, or ``settings`` is not a FloorFitSettings.

    Notes
    -----
    See the module docstring for the method and the measured decisions (table versus floor,
    close upper bodies).  The function keeps no state between calls (its caches hold ray
    factors and random tables only), so several threads may call it at once.
    """
    _check_inputs(depth, intrinsics, prior, given, settings)
    grid = _sample(depth, intrinsics, settings)
    if grid.n_valid == 0:
        if not np.any((depth > 0) & (depth <= settings.max_depth_mm)):
            raise FrameError(
                f"depth has no reading between 1 and {settings.max_depth_mm} mm (all zero or out of "
                "range): expected uint16 millimetres"
            )
        if given:
            assert prior is not None
            return FloorFit(
                prior, "given", 0, math.nan, "kept the given floor: no sampled pixel has a reading"
            )
        return FloorFit(
            None, "none", 0, math.nan, "no floor below the camera: no sampled pixel has a reading"
        )
    draws = _Draws(rng_seed)
    min_inliers = max(3, math.ceil(settings.min_support * grid.valid.size))
    absolute = _absolute_bounds(settings)
    valid_xyz = grid.valid_xyz
    near_failure: str | None = None

    if prior is not None:
        bounds = _prior_bounds(prior, settings, absolute=not given)
        near_voters = _Voters.of(grid, _prior_voters(grid, prior, settings))
        near_seeds = _seeds(grid, near_voters.mask, bounds)
        near = _search(
            grid, near_voters, near_seeds, valid_xyz, bounds, settings.prior_hypotheses, settings, draws
        )
        near_failure = failure = _failure(near, min_inliers, settings)
        if near is not None and failure is None:
            if given:
                angle = plane_angle_deg(prior, near.plane())
                return FloorFit(
                    near.plane(),
                    "refined",
                    near.inliers,
                    near.rms_mm,
                    f"the given floor turned by {angle:.1f} deg and moved by "
                    f"{abs(near.d - prior.d) * 1000:.0f} mm to fit {near.inliers} points",
                )
            lowest, replaced = _lowest(grid, valid_xyz, near, absolute, min_inliers, settings, draws)
            where = "a plane under the tracked floor" if replaced else "the plane near the tracked floor"
            return FloorFit(
                lowest.plane(),
                "fitted",
                lowest.inliers,
                lowest.rms_mm,
                f"{where}, {lowest.inliers} points, {_pose_text(lowest)}",
            )
        if given:
            count, rms = _support(valid_xyz, prior, settings.inlier_mm)
            return FloorFit(prior, "given", count, rms, f"kept the given floor: near it {failure}")

    voters = grid.down  # the valid points below the optical centre
    seeds = _seeds(grid, voters.mask, absolute)
    best = _search(grid, voters, seeds, valid_xyz, absolute, settings.hypotheses, settings, draws)
    if best is not None:
        best, _ = _lowest(grid, valid_xyz, best, absolute, min_inliers, settings, draws)
    failure = _failure(best, min_inliers, settings)
    if best is None or failure is not None:
        return FloorFit(None, "none", 0, math.nan, f"no floor below the camera: {failure}")
    searched = f"nothing near the tracked floor ({near_failure}); " if prior is not None else ""
    return FloorFit(
        best.plane(),
        "fitted",
        best.inliers,
        best.rms_mm,
        f"{searched}the lowest well-supported plane, {best.inliers} points, {_pose_text(best)}",
    )
