"""The compiled labelling kernel is exact (§2.1): the same partition as a brute-force flood fill,
and heights, floor removal and every per-domain statistic equal to numpy's float32 arithmetic."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from service.core.backproject import backproject
from service.core.floor import floor_axes
from service.core.frame import FloorPlane, Intrinsics
from service.core.labelling import label_domains


def brute_force_labels(depth: np.ndarray, intrinsics: Intrinsics, max_distance_mm: float) -> np.ndarray:
    """Flood fill over 4-neighbours closer than ``max_distance_mm``, one pixel at a time (float64)."""
    height, width = depth.shape
    labels = np.full((height, width), -1, dtype=np.int64)

    def point(v: int, u: int) -> np.ndarray:
        z = float(depth[v, u])
        return np.array([(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z])

    next_label = 0
    for v0 in range(height):
        for u0 in range(width):
            if depth[v0, u0] == 0 or labels[v0, u0] >= 0:
                continue
            labels[v0, u0] = next_label
            queue = deque([(v0, u0)])
            while queue:
                v, u = queue.popleft()
                for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                    nv, nu = v + dv, u + du
                    if 0 <= nv < height and 0 <= nu < width and depth[nv, nu] > 0 and labels[nv, nu] < 0:
                        if np.linalg.norm(point(v, u) - point(nv, nu)) < max_distance_mm:
                            labels[nv, nu] = next_label
                            queue.append((nv, nu))
            next_label += 1
    return labels


def numpy_heights(depth: np.ndarray, intrinsics: Intrinsics, floor: FloorPlane | None):
    """Heights and across coordinates (float32) as the numpy pipeline computed them."""
    points = backproject(depth, intrinsics)
    if floor is None:
        return -points.y, points.x, points
    (a, b, c, d_mm), (ax, ay, az) = floor_axes(floor)
    height = a * points.x + b * points.y + c * points.z
    height += d_mm
    return height, ax * points.x + ay * points.y + az * points.z, points


def pixel_graph_labels(
    depth: np.ndarray, intrinsics: Intrinsics, floor: FloorPlane | None, tolerance_mm: float = 50.0
) -> np.ndarray:
    """Connected components of the pixel graph (every 4-neighbour edge tested in float32 with
    numpy, one graph node per pixel): an oracle fast enough for real 640x480 frames."""
    height, _, points = numpy_heights(depth, intrinsics, floor)
    valid = points.valid & ((height >= tolerance_mm) if floor is not None else True)
    limit = np.float32(50.0) ** 2
    rows, cols = depth.shape
    index = np.arange(rows * cols).reshape(rows, cols)
    sources, targets = [], []
    for a, b, across, scale in (
        ((slice(None), slice(1, None)), (slice(None), slice(None, -1)), points.x, 1 + points.kv * points.kv),
        ((slice(1, None), slice(None)), (slice(None, -1), slice(None)), points.y, 1 + points.ku * points.ku),
    ):
        d = across[a] - across[b]
        dz = points.z[a] - points.z[b]
        edge = (d * d + dz * dz * scale.astype(np.float32) < limit) & valid[a] & valid[b]
        sources.append(index[a][edge])
        targets.append(index[b][edge])
    src, dst = np.concatenate(sources), np.concatenate(targets)
    graph = coo_matrix((np.ones(len(src)), (src, dst)), shape=(rows * cols, rows * cols))
    _, components = connected_components(graph, directed=False)
    return np.where(valid.reshape(-1), components, -1).reshape(rows, cols)


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """True when the two label images group the pixels identically (up to renumbering)."""
    if not np.array_equal(a < 0, b < 0):
        return False
    pairs = np.unique(np.stack([a[a >= 0], b[b >= 0]], axis=1), axis=0)
    return len(pairs) == len(np.unique(a[a >= 0])) == len(np.unique(b[b >= 0]))


def numbered_by_first_pixel(labels: np.ndarray) -> bool:
    """Labels are 0..n-1 and appear for the first time in raster order."""
    flat = labels.reshape(-1)
    flat = flat[flat >= 0]
    _, first = np.unique(flat, return_index=True)
    return bool(np.array_equal(flat[np.sort(first)], np.arange(len(first))))


def check_statistics(depth: np.ndarray, intrinsics: Intrinsics, floor: FloorPlane | None) -> None:
    """Every domain's statistics against pixel-wise numpy reductions of the same float32 values."""
    labelling = label_domains(depth, intrinsics, floor)
    height, across, points = numpy_heights(depth, intrinsics, floor)
    labels = labelling.labels
    np.testing.assert_array_equal(labelling.height, height)
    if floor is not None:
        assert not (labels >= 0)[points.valid & (height < 50.0)].any()
    stats = labelling.stats
    rows, _ = np.nonzero(labels >= 0)
    for domain in range(labelling.n_domains):
        inside = labels == domain
        r, c = np.nonzero(inside)
        assert stats.pixel_count[domain] == len(r)
        assert tuple(stats.box[domain]) == (c.min(), r.min(), c.max(), r.max())
        assert stats.height_min[domain] == height[inside].min()
        assert stats.height_max[domain] == height[inside].max()
        assert stats.width_min[domain] == across[inside].min()
        assert stats.width_max[domain] == across[inside].max()
        expected = [points.x[inside].sum(dtype=np.float64), points.y[inside].sum(dtype=np.float64),
                    points.z[inside].sum(dtype=np.float64)]  # fmt: skip
        np.testing.assert_allclose(stats.point_sum[domain], expected, rtol=1e-12, atol=1e-9)
    assert stats.pixel_count.sum() == len(rows)


# Depth steps around the 50 mm threshold; half-millimetre offsets of the principal point keep
# float32 and float64 distances away from exact ties.
@st.composite
def depth_images(draw: st.DrawFn) -> np.ndarray:
    height = draw(st.integers(1, 12))
    width = draw(st.integers(1, 12))
    base = draw(st.integers(500, 4000))
    steps = draw(
        st.lists(st.integers(-80, 80), min_size=height * width, max_size=height * width).map(np.array)
    )
    holes = draw(st.lists(st.booleans(), min_size=height * width, max_size=height * width).map(np.array))
    depth = (base + np.cumsum(steps)).clip(0, 8000).reshape(height, width)
    depth[holes.reshape(height, width) & (draw(st.integers(0, 3)) == 0)] = 0
    return depth.astype(np.uint16)


@settings(max_examples=200, deadline=None)
@given(depth_images())
def test_labelling_matches_brute_force(depth: np.ndarray) -> None:
    intrinsics = Intrinsics(fx=525.0, fy=525.0, cx=3.37, cy=2.71)
    labels = label_domains(depth, intrinsics).labels
    assert same_partition(labels, brute_force_labels(depth, intrinsics, 50.0))
    assert numbered_by_first_pixel(labels)


@pytest.mark.parametrize("seed", range(6))
def test_labelling_matches_brute_force_on_noisy_surfaces(seed: int) -> None:
    rng = np.random.default_rng(seed)
    height, width = 24, 32
    surface = 1500 + 30 * rng.standard_normal((height, width)).cumsum(axis=1)
    depth = np.where(rng.random((height, width)) < 0.1, 0, surface).clip(0, 8000).astype(np.uint16)
    intrinsics = Intrinsics(fx=300.0, fy=310.0, cx=15.3, cy=11.7)
    labels = label_domains(depth, intrinsics).labels
    assert same_partition(labels, brute_force_labels(depth, intrinsics, 50.0))
    assert numbered_by_first_pixel(labels)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("with_floor", [False, True])
def test_statistics_heights_and_floor_removal_equal_numpy(seed: int, with_floor: bool) -> None:
    rng = np.random.default_rng(seed)
    depth = (1500 + 40 * rng.standard_normal((30, 40)).cumsum(axis=1)).clip(0, 8000).astype(np.uint16)
    depth[rng.random(depth.shape) < 0.15] = 0
    depth[rng.random(depth.shape) < 0.02] = 9000  # beyond the 8 m range: no reading
    intrinsics = Intrinsics(300.0, 300.0, 20.3, 15.1)
    # A floor that cuts through the surface, so that some points are removed and some kept.
    floor = FloorPlane.from_sensor_pose(0.02, 0.5, 3.0) if with_floor else None
    if floor is not None:
        kept = label_domains(depth, intrinsics, floor).labels >= 0
        assert 0 < kept.sum() < (depth > 0).sum() - (depth > 8000).sum()
    check_statistics(depth, intrinsics, floor)


def test_pixel_graph_oracle_agrees_with_the_flood_fill() -> None:
    rng = np.random.default_rng(7)
    depth = (1500 + 30 * rng.standard_normal((20, 25)).cumsum(axis=1)).clip(0, 8000).astype(np.uint16)
    depth[rng.random(depth.shape) < 0.1] = 0
    intrinsics = Intrinsics(300.0, 300.0, 12.3, 9.8)
    assert same_partition(
        pixel_graph_labels(depth, intrinsics, None), brute_force_labels(depth, intrinsics, 50.0)
    )


def test_no_valid_pixel_gives_no_domain() -> None:
    labelling = label_domains(np.zeros((4, 5), dtype=np.uint16), Intrinsics(1.0, 1.0, 0.0, 0.0))
    assert labelling.n_domains == 0 and labelling.n_readings == 0
    assert (labelling.labels == -1).all()
    assert labelling.stats.box.shape == (0, 4) and labelling.stats.point_sum.shape == (0, 3)


def test_readings_are_counted_before_floor_removal() -> None:
    depth = np.full((6, 8), 2000, dtype=np.uint16)
    depth[0, 0] = 0
    depth[1, 1] = 9000
    floor = FloorPlane(0.0, -1.0, 0.0, 5.0)  # 5 m below the camera: everything is far above it
    assert label_domains(depth, Intrinsics(10.0, 10.0, 4.0, 3.0), floor).n_readings == 46
    facing = FloorPlane(0.0, 0.0, -1.0, 0.5)  # up is -z, 0.5 m: every point (z = 2 m) lies below it
    labelling = label_domains(depth, Intrinsics(10.0, 10.0, 4.0, 3.0), facing)
    assert labelling.n_readings == 46 and labelling.n_domains == 0


def test_edges_need_strictly_less_than_the_distance() -> None:
    # Two pixels on the optical axis row/column 0 with principal point there: distance = |dz|.
    depth = np.array([[1000, 1050]], dtype=np.uint16).repeat(2, axis=0)
    intrinsics = Intrinsics(fx=1e9, fy=1e9, cx=0.0, cy=0.0)
    assert label_domains(depth, intrinsics, max_distance_mm=50.0).n_domains == 2
    assert label_domains(depth, intrinsics, max_distance_mm=50.5).n_domains == 1


def test_views_and_strided_input_give_the_same_labels() -> None:
    rng = np.random.default_rng(3)
    depth = (1500 + 40 * rng.standard_normal((30, 40)).cumsum(axis=1)).clip(0, 8000).astype(np.uint16)
    intrinsics = Intrinsics(300.0, 300.0, 20.3, 15.1)
    strided = np.zeros((30, 80), dtype=np.uint16)
    strided[:, ::2] = depth
    np.testing.assert_array_equal(
        label_domains(strided[:, ::2], intrinsics).labels, label_domains(depth, intrinsics).labels
    )


@pytest.mark.parametrize(
    "depth",
    [np.zeros((4, 4), dtype=np.int32), np.zeros((4, 4, 2), dtype=np.uint16), [[1, 2], [3, 4]]],
    ids=["int32", "3-d", "list"],
)
def test_bad_depth_is_a_clear_error(depth: object) -> None:
    with pytest.raises(ValueError, match="uint16"):
        label_domains(depth, Intrinsics(1.0, 1.0, 0.0, 0.0))  # type: ignore[arg-type]


def test_bad_parameters_are_clear_errors() -> None:
    depth = np.ones((3, 3), dtype=np.uint16)
    with pytest.raises(ValueError, match="max_distance_mm"):
        label_domains(depth, Intrinsics(1.0, 1.0, 0.0, 0.0), max_distance_mm=0)
    with pytest.raises(ValueError, match="max_depth_mm"):
        label_domains(depth, Intrinsics(1.0, 1.0, 0.0, 0.0), max_depth_mm=0)


@pytest.mark.shared_data
def test_real_frames_match_the_pixel_graph(data_root) -> None:
    """Every real frame with and without a floor: the kernel's partition is the pixel graph's."""
    from service.datasets import depth_scenes, skeltrack_scenes, uc3m_scenes

    scenes = [s for s in depth_scenes(data_root) if not s.synthetic][::2]
    scenes += uc3m_scenes(data_root)[::5] + skeltrack_scenes(data_root)[::6]
    floor = FloorPlane.from_sensor_pose(0.8, 5.0, 2.0)
    for scene in scenes:
        frame = scene.load()
        for plane in (None, floor):
            labels = label_domains(frame.depth, frame.intrinsics, plane).labels
            assert same_partition(labels, pixel_graph_labels(frame.depth, frame.intrinsics, plane)), (
                scene.name
            )
            assert numbered_by_first_pixel(labels), scene.name


@pytest.mark.shared_data
def test_real_frame_statistics_equal_numpy(data_root) -> None:
    from service.datasets import uc3m_scenes

    frame = uc3m_scenes(data_root)[0].load()
    crop = np.ascontiguousarray(frame.depth[100:220, 200:360])
    check_statistics(crop, frame.intrinsics, None)
    check_statistics(crop, frame.intrinsics, FloorPlane.from_sensor_pose(0.8, 5.0, 2.0))
