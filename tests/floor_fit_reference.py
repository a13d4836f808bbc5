"""The floor fit in numpy as it was before its loops were compiled (``service/core/floor_fit.py``
at f41acd0, its docstrings cut): the reference that ``tests/test_floor_kernel.py`` holds the
compiled fit to, result for result, on the real frames and the synthetic rooms.

Do not change it: it is what "the same answers" means.
"""

# ruff: noqa
# mypy: ignore-errors

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

# the settings, the result and the pose helpers were not compiled: the service's own
from service.core.floor_fit import FloorFit, FloorFitSettings, plane_angle_deg, sensor_pose

# and the helpers that were not compiled, the same functions as the service's
from service.core.floor_fit import (
    _Candidate,
    _check_inputs,
    _cone_sin2,
    _draw_table,
    _failure,
    _grid_rays,
    _pose_text,
    _score,
    _smallest_eigenvector,
    _stride,
    _support,
)
from service.core.frame import FloorPlane, FrameError, Intrinsics

__all__ = [
    "FloorFit",
    "FloorFitSettings",
    "FloorSource",
    "fit_floor",
    "plane_angle_deg",
    "sensor_pose",
]

FloorSource = Literal["given", "fitted", "refined", "none"]


# --------------------------------------------------------------------------------------------
# sampling
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Grid:
    """The sampled pixels, row-major over a ``shape`` grid of ``n`` points: ``xyz`` float32
    ``(3, n)``, camera coordinates in metres; ``valid`` and ``below_centre`` bool ``(n,)``."""

    xyz: np.ndarray
    valid: np.ndarray
    below_centre: np.ndarray
    shape: tuple[int, int]


def _sample(depth: np.ndarray, intrinsics: Intrinsics, settings: FloorFitSettings) -> _Grid:
    size = (int(depth.shape[0]), int(depth.shape[1]))
    stride = _stride(size, settings.max_samples)
    kx, ky, below = _grid_rays(size, intrinsics, stride)
    raw = depth[stride // 2 :: stride, stride // 2 :: stride]
    xyz = np.empty((3, *raw.shape), dtype=np.float32)
    x, y, z = xyz
    np.multiply(raw, np.float32(0.001), out=z, casting="unsafe")
    np.multiply(kx, z, out=x)
    np.multiply(ky, z, out=y)
    valid = (raw > 0) & (raw <= settings.max_depth_mm)
    return _Grid(xyz.reshape(3, -1), valid.ravel(), below, (int(raw.shape[0]), int(raw.shape[1])))


@dataclass(frozen=True, eq=False)
class _Voters:
    """The grid points allowed to vote (``mask``, bool over the grid) and their coordinates
    (``xyz``, float32 ``(3, m)``)."""

    mask: np.ndarray
    xyz: np.ndarray

    @classmethod
    def of(cls, grid: _Grid, mask: np.ndarray) -> _Voters:
        return cls(mask, grid.xyz.compress(mask, axis=1))


class _Draws:
    """Uniform [0, 1) numbers for one call, read in order from a table that a seeded
    ``numpy.random.Generator`` fills once per seed: making a Generator costs ~12 us here, a
    thirtieth of the budget; the same seed always gives the same numbers, and the global RNG
    is never touched."""

    _SIZE = 16384

    def __init__(self, seed: int) -> None:
        self._table = _draw_table(seed, self._SIZE)
        self._cursor = 0

    def take(self, rows: int, cols: int) -> np.ndarray:
        """The next ``rows * cols`` numbers as a ``(rows, cols)`` array (wrapping round)."""
        size = rows * cols
        if size > self._SIZE:
            raise ValueError(f"at most {self._SIZE} random numbers at once, asked for {size}")
        if self._cursor + size > self._SIZE:
            self._cursor = 0
        block = self._table[self._cursor : self._cursor + size].reshape(rows, cols)
        self._cursor += size
        return block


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
    seeds = np.zeros_like(voters)
    used = np.flatnonzero(voters[: (rows - 1) * cols].reshape(rows - 1, cols).any(axis=1))
    if len(used) == 0:
        return seeds
    first, last = int(used[0]) * cols, (int(used[-1]) + 1) * cols
    here = grid.xyz[:, first:last]
    step = grid.xyz[:, first + cols : last + cols] - here
    along = bounds.cone_axis @ step
    level = along * along <= np.float32(bounds.cone_sin2) * (step * step).sum(axis=0)
    seeds[first:last] = level & voters[first:last] & grid.valid[first + cols : last + cols]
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
    index = seeds.nonzero()[0]
    if len(index) < 3:
        return np.zeros((3, 0), np.float32), np.zeros(0, np.float32)
    local = count // 2
    uniform = draws.take(5, count)  # three picks, then the two steps of the local triples
    picks = index.take((uniform[:3] * len(index)).astype(np.intp))
    half = uniform[3:, :local] - 0.5
    steps = (2 + (np.abs(half) * (2 * radius - 2)).astype(np.intp)) * np.where(half < 0, -1, 1)
    picks[1, :local] = picks[0, :local] + steps[0]
    picks[2, :local] = picks[0, :local] + steps[1] * grid.shape[1]
    triple = grid.xyz.take(picks, axis=1, mode="clip")  # (3 coordinates, 3 points, count)
    u = triple[:, 1] - triple[:, 0]
    v = triple[:, 2] - triple[:, 0]
    normals = np.empty_like(u)
    np.subtract(u[1] * v[2], u[2] * v[1], out=normals[0])
    np.subtract(u[2] * v[0], u[0] * v[2], out=normals[1])
    np.subtract(u[0] * v[1], u[1] * v[0], out=normals[2])
    length = np.sqrt((normals * normals).sum(axis=0))
    sound = (length > 2e-4) & seeds.take(picks[1], mode="clip") & seeds.take(picks[2], mode="clip")
    with np.errstate(divide="ignore", invalid="ignore"):
        normals *= np.where(sound, -np.sign(normals[1]) / length, np.nan)
    return normals, -(normals * triple[:, 0]).sum(axis=0)


# --------------------------------------------------------------------------------------------
# one search: preemptive scoring, least squares
# --------------------------------------------------------------------------------------------


# The narrowest inlier band of the least-squares passes, metres.
_MIN_BAND = 0.010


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
    Returns ``(normal, d, signed distances of all points)``."""
    near, distance = xyz, np.array(normal, dtype=np.float32) @ xyz + np.float32(d)
    band = tolerance
    for iteration in range(iterations):
        inside = np.abs(distance) < band
        inliers = near.compress(inside, axis=1).astype(np.float64)
        count = inliers.shape[1]
        if count < 3:
            break
        centre = inliers.sum(axis=1) / count
        inliers -= centre[:, None]
        normal = _smallest_eigenvector(inliers @ inliers.T, normal)
        d = -(normal[0] * centre[0] + normal[1] * centre[1] + normal[2] * centre[2])
        if iteration + 1 < iterations:
            distance = np.array(normal, dtype=np.float32) @ near + np.float32(d)
            residual = np.abs(distance.compress(inside))
            residual.partition(count // 2)
            band = min(tolerance, max(_MIN_BAND, 3.0 * 1.4826 * float(residual[count // 2])))
            if iteration == 0:
                close = np.abs(distance) < 3 * tolerance
                near, distance = near.compress(close, axis=1), distance.compress(close)
    return normal, float(d), np.array(normal, dtype=np.float32) @ xyz + np.float32(d)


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
    cells = np.floor(np.array([across, along], dtype=np.float32) / np.float32(cell) @ xyz).astype(np.intp)
    cells -= cells.min(axis=1)[:, None]
    width = int(cells[1].max()) + 1
    occupied = np.zeros((int(cells[0].max()) + 1) * width, dtype=bool)
    occupied[cells[0] * width + cells[1]] = True
    return float(np.count_nonzero(occupied)) * cell * cell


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
    admitted = bounds.admit(normals, d)
    if not admitted.any():
        return None
    normals, d = normals.compress(admitted, axis=1), d.compress(admitted)
    tolerance = np.float32(settings.inlier_mm / 1000.0)
    below = np.float32(settings.below_mm / 1000.0)
    points = voters.xyz
    # Preemptive scoring (Nister 2003): every hypothesis is scored on a few random voters, the
    # best few again on all of them.
    if len(d) > settings.rescored:
        picks = (draws.take(1, settings.preemptive_points)[0] * points.shape[1]).astype(np.intp)
        probe = points.take(picks, axis=1)
        order = _score(normals.T @ probe + d[:, None], tolerance, below).argsort(kind="stable")
        top = order[::-1][: settings.rescored]
        normals, d = normals.take(top, axis=1), d.take(top)
    best = int(_score(normals.T @ points + d[:, None], tolerance, below).argmax())
    start = (float(normals[0, best]), float(normals[1, best]), float(normals[2, best]))
    normal, offset, distance = _least_squares(
        valid_xyz, start, float(d[best]), float(tolerance), settings.refine_iterations
    )
    if not bounds.admit(np.array(normal)[:, None], np.array([offset]))[0]:
        return None
    return _measure(valid_xyz, normal, offset, distance, settings)


def _measure(
    xyz: np.ndarray,
    normal: tuple[float, float, float],
    d: float,
    distance: np.ndarray,
    settings: FloorFitSettings,
) -> _Candidate | None:
    """The support of a plane among the points ``xyz`` (``distance``: their signed distances)."""
    tolerance = np.float32(settings.inlier_mm / 1000.0)
    inside = np.abs(distance) < tolerance
    on_plane = distance.compress(inside)
    inliers = len(on_plane)
    if inliers < 3:
        return None
    return _Candidate(
        normal,
        d,
        inliers,
        math.sqrt(float(on_plane @ on_plane) / inliers) * 1000.0,
        _covered_area(xyz.compress(inside, axis=1), normal, settings.area_cell_m),
        int(np.count_nonzero(np.abs(distance - 2 * tolerance) < tolerance)),
        int(np.count_nonzero(distance < np.float32(-settings.below_mm / 1000.0))),
    )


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
        height = np.array(current.normal, dtype=np.float32) @ grid.xyz + np.float32(current.d)
        under = (height < below) & grid.valid
        voters = _Voters.of(grid, under)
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


def _prior_voters(grid: _Grid, prior: FloorPlane, settings: FloorFitSettings) -> np.ndarray:
    """Valid points that some plane within the prior's bounds could support: ``|h| <= offset +
    2 sin(angle / 2) |p| + inlier``, ``h`` the height above the prior, ``|p|`` the range."""
    xyz = grid.xyz
    height = np.array(prior.as_tuple()[:3], dtype=np.float32) @ xyz + np.float32(prior.d)
    reach = np.sqrt((xyz * xyz).sum(axis=0))
    reach *= np.float32(2.0 * math.sin(math.radians(settings.prior_max_angle_deg) / 2.0))
    reach += np.float32(settings.prior_max_offset_m + settings.inlier_mm / 1000.0)
    return grid.valid & (np.abs(height) <= reach)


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
    if not grid.valid.any():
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
    valid_xyz = grid.xyz.compress(grid.valid, axis=1)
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

    voters = _Voters.of(grid, grid.valid & grid.below_centre)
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
