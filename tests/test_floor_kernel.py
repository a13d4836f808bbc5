"""The floor fit's compiled loops (``service/core/_floor.pyx``) give the numpy fit's answers.

``fit_floor`` against the numpy fit it replaced (``tests/floor_fit_reference.py``: the module
at f41acd0) on synthetic rooms and on every real depth frame, alone, near tracking priors and
with given floors, for several seeds: plane, source, support, RMS and reason identical.  Then
each kernel against the numpy expression it replaced, on random inputs that reach the edge
cases (ties, empty selections, NaN hypotheses, strided grids), bit for bit.
"""

from __future__ import annotations

import math

import floor_fit_reference as reference
import numpy as np
import pytest
from test_floor_fit import KINECT, POSES, furnished_room, render_room

from service.core import _floor, floor_fit
from service.core.floor_fit import FloorFit, fit_floor
from service.core.frame import FloorPlane, Intrinsics

POSE = FloorPlane.from_sensor_pose(0.8, 5.0, 2.0)


def same_fit(new: FloorFit, old: object) -> bool:
    """Every field equal (NaN RMS equal to NaN)."""
    plane = None if new.plane is None else new.plane.as_tuple()
    old_plane = None if old.plane is None else old.plane.as_tuple()  # type: ignore[attr-defined]
    rms_equal = (math.isnan(new.rms_mm) and math.isnan(old.rms_mm)) or new.rms_mm == old.rms_mm  # type: ignore[attr-defined]
    return (
        plane == old_plane
        and new.source == old.source  # type: ignore[attr-defined]
        and new.inliers == old.inliers  # type: ignore[attr-defined]
        and rms_equal
        and new.reason == old.reason  # type: ignore[attr-defined]
    )


def modes(depth: np.ndarray, intrinsics: Intrinsics) -> list[tuple[str, dict]]:
    """The calls a robot makes: no prior (three seeds), the frame's floor given, a tracking
    prior, and the fitted plane as given floor and as tracking prior."""
    calls = [(f"seed {seed}", {"rng_seed": seed}) for seed in range(3)]
    calls += [("given pose", {"prior": POSE, "given": True}), ("tracking pose", {"prior": POSE})]
    fitted = fit_floor(depth, intrinsics).plane
    if fitted is not None:
        calls += [("given fit", {"prior": fitted, "given": True}), ("tracking fit", {"prior": fitted})]
    return calls


def assert_same_fits(depth: np.ndarray, intrinsics: Intrinsics, name: str) -> int:
    checked = 0
    for mode, kwargs in modes(depth, intrinsics):
        new = fit_floor(depth, intrinsics, **kwargs)
        old = reference.fit_floor(depth, intrinsics, **kwargs)
        assert same_fit(new, old), f"{name}, {mode}: {new} != {old}"
        checked += 1
    return checked


@pytest.mark.parametrize(("height", "pitch", "roll"), POSES)
def test_the_fit_is_the_numpy_fit_on_furnished_rooms(height: float, pitch: float, roll: float) -> None:
    assert_same_fits(furnished_room(height, pitch, roll), KINECT, f"room {height, pitch, roll}")


def test_the_fit_is_the_numpy_fit_without_a_floor_and_on_a_strided_frame() -> None:
    no_floor = render_room(1.0, 10.0, 0.0, floor=False)
    assert fit_floor(no_floor, KINECT).source == "none"
    assert_same_fits(no_floor, KINECT, "no floor")
    wide = np.zeros((480, 1280), dtype=np.uint16)
    wide[:, ::2] = furnished_room(1.2, 20.0, 4.0)
    assert_same_fits(wide[:, ::2], KINECT, "strided depth")  # a view with column stride 4 bytes


@pytest.mark.shared_data
def test_the_fit_is_the_numpy_fit_on_every_real_frame(data_root) -> None:
    from service.datasets import depth_scenes, skeltrack_scenes, uc3m_scenes

    scenes = [s for s in depth_scenes(data_root) if not s.synthetic]
    scenes += uc3m_scenes(data_root) + skeltrack_scenes(data_root)
    checked = sources = 0
    seen = set()
    for scene in scenes:
        frame = scene.load()
        checked += assert_same_fits(frame.depth, frame.intrinsics, scene.name)
        if frame.floor is not None:
            new = fit_floor(frame.depth, frame.intrinsics, prior=frame.floor, given=True)
            old = reference.fit_floor(frame.depth, frame.intrinsics, prior=frame.floor, given=True)
            assert same_fit(new, old), scene.name
        seen.add(fit_floor(frame.depth, frame.intrinsics).source)
        sources += 1
    assert sources >= 80 and checked >= 5 * sources
    assert seen == {"fitted", "none"}  # both outcomes of the full search are exercised


# --------------------------------------------------------------------------------------------
# the kernels, one by one
# --------------------------------------------------------------------------------------------


def random_depth(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    depth = rng.integers(300, 9000, shape).astype(np.uint16)
    depth[rng.random(shape) < 0.2] = 0
    return depth


def test_sample_is_numpy_on_strided_depth() -> None:
    rng = np.random.default_rng(0)
    for shape in [(480, 640), (97, 131), (2, 2)]:
        depth = random_depth(rng, shape)
        settings = floor_fit.FloorFitSettings(max_samples=max(100, depth.size // 3))
        new = floor_fit._sample(depth, KINECT, settings)
        old = reference._sample(depth, KINECT, settings)
        np.testing.assert_array_equal(new.xyz, old.xyz)
        np.testing.assert_array_equal(new.valid, old.valid)
        assert new.n_valid == np.count_nonzero(old.valid)
        np.testing.assert_array_equal(new.valid_xyz, old.xyz.compress(old.valid, axis=1))
        down = old.valid & old.below_centre
        np.testing.assert_array_equal(new.down.mask, down)
        np.testing.assert_array_equal(new.down.xyz, old.xyz.compress(down, axis=1))


def test_compress_is_numpy() -> None:
    rng = np.random.default_rng(1)
    for n in [0, 1, 2, 7, 100, 4800]:
        for rows in (1, 3, 4):
            xyz = rng.normal(size=(rows, n)).astype(np.float32)
            for density in (0.0, 0.5, 1.0):
                mask = rng.random(n) < density
                out = _floor.compress(xyz, mask.view(np.uint8))
                assert out.flags.c_contiguous
                np.testing.assert_array_equal(out, xyz.compress(mask, axis=1))


def grid_of(depth: np.ndarray) -> tuple[floor_fit._Grid, object]:
    settings = floor_fit.FloorFitSettings()
    return floor_fit._sample(depth, KINECT, settings), reference._sample(depth, KINECT, settings)


@pytest.mark.parametrize("prior", [None, POSE, FloorPlane.from_sensor_pose(1.1, 30.0, -12.0)])
def test_seeds_are_numpy(prior: FloorPlane | None) -> None:
    settings = floor_fit.FloorFitSettings()
    rng = np.random.default_rng(2)
    for depth in [furnished_room(1.0, 12.0, 3.0), random_depth(rng, (480, 640))]:
        grid, old_grid = grid_of(depth)
        if prior is None:
            bounds, old_bounds = floor_fit._absolute_bounds(settings), reference._absolute_bounds(settings)
        else:
            bounds = floor_fit._prior_bounds(prior, settings, absolute=False)
            old_bounds = reference._prior_bounds(prior, settings, absolute=False)
        for voters in [grid.valid & grid.below_centre, grid.valid, np.zeros_like(grid.valid)]:
            np.testing.assert_array_equal(
                floor_fit._seeds(grid, voters, bounds), reference._seeds(old_grid, voters, old_bounds)
            )


def test_hypotheses_and_bounds_are_numpy() -> None:
    settings = floor_fit.FloorFitSettings()
    rng = np.random.default_rng(3)
    grid, old_grid = grid_of(furnished_room(1.3, 25.0, -6.0))
    absolute, old_absolute = floor_fit._absolute_bounds(settings), reference._absolute_bounds(settings)
    near = floor_fit._prior_bounds(POSE, settings, absolute=True)
    old_near = reference._prior_bounds(POSE, settings, absolute=True)
    for trial in range(40):
        seeds = grid.valid & (rng.random(grid.valid.size) < rng.uniform(0.0005, 0.9))
        count, radius = int(rng.integers(2, 300)), int(rng.integers(1, 9))
        draws, old_draws = floor_fit._Draws(trial), reference._Draws(trial)
        for _ in range(3):  # the draw cursors move alike, also when there are too few seeds
            normals, d = floor_fit._hypotheses(grid, seeds, count, radius, draws)
            old_normals, old_d = reference._hypotheses(old_grid, seeds, count, radius, old_draws)
            np.testing.assert_array_equal(normals, old_normals)  # NaN where not sound, equal
            np.testing.assert_array_equal(d, old_d)
            assert draws.cursor == old_draws._cursor
        for bounds, old_bounds in [(absolute, old_absolute), (near, old_near)]:
            ok = old_bounds.admit(old_normals, old_d)
            new_normals, new_d = bounds.admitted(normals, d)
            np.testing.assert_array_equal(new_normals, old_normals.compress(ok, axis=1))
            np.testing.assert_array_equal(new_d, old_d.compress(ok))
            for j in range(min(len(d), 20)):
                plane = tuple(float(v) for v in normals[:, j].astype(np.float64))
                offset = float(d[j])
                expected = old_bounds.admit(np.array(plane)[:, None], np.array([offset]))[0]
                assert bounds.admits(plane, offset) == expected  # type: ignore[arg-type]


def test_preemptive_and_final_scores_are_numpy() -> None:
    rng = np.random.default_rng(4)
    tolerance, below = np.float32(0.03), np.float32(0.1)
    for _trial in range(60):
        k, m = int(rng.integers(1, 300)), int(rng.integers(0, 400))
        normals = rng.normal(size=(3, k)).astype(np.float32)
        d = (rng.normal(size=k) * 0.05).astype(np.float32)
        # coarse values: many equal scores, to check the order of equals
        g = (np.round(rng.normal(size=(k, m)) * 20) / 400).astype(np.float32)
        order = reference._score(g + d[:, None], tolerance, below).argsort(kind="stable")
        top = order[::-1][:8]
        new_normals, new_d = _floor.top_rows(g, d, normals, tolerance, below, 8)
        np.testing.assert_array_equal(new_normals, normals.take(top, axis=1))
        np.testing.assert_array_equal(new_d, d.take(top))
        best = int(reference._score(g + d[:, None], tolerance, below).argmax())
        assert _floor.best_row(g, d, tolerance, below) == best


@pytest.mark.parametrize("n", [*range(1, 40), 127, 128, 129, 255, 256, 1000, 2047, 4800, 9000, 40000])
def test_centred_inliers_sum_as_numpy_does(n: int) -> None:
    rng = np.random.default_rng(n)
    near = (rng.normal(size=(3, n)) * 10 ** rng.uniform(-1, 1)).astype(np.float32)
    distance = (rng.normal(size=n) * 0.04).astype(np.float32)
    inside = np.empty(n, dtype=np.uint8)
    expected_distance = distance + np.float32(0.005)
    keep = np.abs(expected_distance) < 0.03
    new_distance = distance.copy()
    inliers, centre = _floor.centred_inliers(near, new_distance, np.float32(0.005), 0.03, inside)
    np.testing.assert_array_equal(new_distance, expected_distance)
    np.testing.assert_array_equal(inside.view(bool), keep)
    old = near.compress(keep, axis=1).astype(np.float64)
    if old.shape[1] == 0:
        assert centre is None and inliers.shape == (3, 0)
        return
    old_centre = old.sum(axis=1) / old.shape[1]
    old -= old_centre[:, None]
    assert centre == tuple(old_centre.tolist())
    np.testing.assert_array_equal(inliers, old)
    assert inliers.flags.c_contiguous


def test_band_middle_is_numpy() -> None:
    rng = np.random.default_rng(5)
    for trial in range(300):
        m = int(rng.integers(1, 3000))
        near = rng.normal(size=(3, m)).astype(np.float32)
        distance = (rng.normal(size=m) * 0.05).astype(np.float32)
        if trial % 3 == 0:
            distance = np.round(distance, 2).astype(np.float32)  # equal values
        inside = rng.random(m) < rng.uniform(0.05, 1.0)
        inside[int(rng.integers(0, m))] = True
        count = int(np.count_nonzero(inside))
        offset = np.float32(rng.normal() * 0.01)
        limit = 0.09 if trial % 2 else 0.0
        shifted = distance + offset
        residual = np.abs(shifted.compress(inside))
        residual.partition(count // 2)
        new = distance.copy()
        value, close_near, close_distance = _floor.band_middle(
            near, new, offset, inside.view(np.uint8), count // 2, limit
        )
        np.testing.assert_array_equal(new, shifted)
        assert value == float(residual[count // 2])
        if limit:
            close = np.abs(shifted) < limit
            np.testing.assert_array_equal(close_near, near.compress(close, axis=1))
            np.testing.assert_array_equal(close_distance, shifted.compress(close))
        else:
            assert close_near is None and close_distance is None


def test_measure_and_covered_area_are_numpy() -> None:
    settings = floor_fit.FloorFitSettings()
    rng = np.random.default_rng(6)
    grid, _ = grid_of(furnished_room(0.74, 0.0, 0.0))
    xyz = grid.valid_xyz
    for trial in range(30):
        normal = tuple(float(v) for v in (rng.normal(size=3) * [0.1, 1, 0.2] - [0, 3, 0]))
        norm = math.sqrt(sum(v * v for v in normal))
        normal = tuple(v / norm for v in normal)
        d = float(rng.uniform(0.3, 1.2)) if trial else 0.74
        g = np.array(normal, dtype=np.float32) @ xyz
        old = reference._measure(xyz, normal, d, g + np.float32(d), settings)
        new = floor_fit._measure(xyz, normal, d, g.copy(), settings)
        assert (new is None) == (old is None)
        if new is not None:
            assert (new.inliers, new.rms_mm, new.area_m2, new.above, new.under) == (
                old.inliers, old.rms_mm, old.area_m2, old.above, old.under,
            )  # fmt: skip
    for n in (0, 1, 5, 3000):
        points = (rng.normal(size=(3, n)) * 3).astype(np.float32)
        normal = (0.1, -0.98, 0.17)
        assert floor_fit._covered_area(points, normal, 0.2) == reference._covered_area(points, normal, 0.2)


def test_least_squares_is_numpy() -> None:
    rng = np.random.default_rng(7)
    grid, _ = grid_of(furnished_room(1.6, 30.0, 0.0))
    plane = FloorPlane.from_sensor_pose(1.6, 30.0, 0.0)
    for _trial in range(20):
        normal = tuple(v + float(rng.normal()) * 0.01 for v in plane.as_tuple()[:3])
        d = plane.d + float(rng.normal()) * 0.02
        iterations = int(rng.integers(1, 5))
        new = floor_fit._least_squares(grid.valid_xyz, normal, d, 0.03, iterations)
        old = reference._least_squares(grid.valid_xyz, normal, d, 0.03, iterations)
        assert new[:2] == old[:2]
        np.testing.assert_array_equal(new[2] + np.float32(new[1]), old[2])


def test_lower_voters_are_numpy() -> None:
    rng = np.random.default_rng(8)
    grid, _ = grid_of(random_depth(rng, (480, 640)))
    for _ in range(10):
        height = rng.normal(size=grid.valid.size).astype(np.float32)
        offset, below = np.float32(rng.normal() * 0.1), np.float32(-0.1)
        under = np.empty(grid.valid.size, dtype=bool)
        new_height = height.copy()
        points = _floor.under_voters(
            new_height, offset, below, grid.valid.view(np.uint8), grid.xyz, under.view(np.uint8)
        )
        expected = ((height + offset) < below) & grid.valid
        np.testing.assert_array_equal(new_height, height + offset)
        np.testing.assert_array_equal(under, expected)
        np.testing.assert_array_equal(points, grid.xyz.compress(expected, axis=1))


def test_probe_is_take() -> None:
    rng = np.random.default_rng(9)
    points = rng.normal(size=(3, 777)).astype(np.float32)
    uniform = rng.random(160)
    np.testing.assert_array_equal(
        _floor.probe(points, uniform), points.take((uniform * 777).astype(np.intp), axis=1)
    )


def test_a_grid_without_valid_points_keeps_its_errors_and_results() -> None:
    depth = np.zeros((60, 80), dtype=np.uint16)
    depth[::8, ::8] = 0
    depth[1, 1] = 1000  # a reading the grid does not sample
    for kwargs in ({}, {"prior": POSE, "given": True}):
        new, old = fit_floor(depth, KINECT, **kwargs), reference.fit_floor(depth, KINECT, **kwargs)
        assert same_fit(new, old)
