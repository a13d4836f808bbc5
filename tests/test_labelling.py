"""The run-based labelling is exact: the same partition as a brute-force flood fill (§2.1)."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.core.backproject import backproject
from service.core.frame import Intrinsics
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


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """True when the two label images group the pixels identically (up to renumbering)."""
    if not np.array_equal(a < 0, b < 0):
        return False
    pairs = np.unique(np.stack([a[a >= 0], b[b >= 0]], axis=1), axis=0)
    return len(pairs) == len(np.unique(a[a >= 0])) == len(np.unique(b[b >= 0]))


# Depth steps around the 50 mm threshold; half-millimetre offsets of the principal point keep
# float32 and float64 distances away from exact ties.
@st.composite
def depth_images(draw: st.DrawFn) -> np.ndarray:
    height = draw(st.integers(2, 12))
    width = draw(st.integers(2, 12))
    base = draw(st.integers(500, 4000))
    steps = draw(
        st.lists(st.integers(-80, 80), min_size=height * width, max_size=height * width).map(np.array)
    )
    holes = draw(st.lists(st.booleans(), min_size=height * width, max_size=height * width).map(np.array))
    depth = (base + np.cumsum(steps)).clip(0, 8000).reshape(height, width)
    depth[holes.reshape(height, width) & (draw(st.integers(0, 3)) == 0)] = 0
    return depth.astype(np.uint16)


@settings(max_examples=150, deadline=None)
@given(depth_images())
def test_labelling_matches_brute_force(depth: np.ndarray) -> None:
    intrinsics = Intrinsics(fx=525.0, fy=525.0, cx=3.37, cy=2.71)
    points = backproject(depth, intrinsics)
    labelling = label_domains(points, points.valid, 50.0)
    assert same_partition(labelling.labels(), brute_force_labels(depth, intrinsics, 50.0))


@pytest.mark.parametrize("seed", range(5))
def test_labelling_matches_brute_force_on_noisy_surfaces(seed: int) -> None:
    rng = np.random.default_rng(seed)
    height, width = 24, 32
    surface = 1500 + 30 * rng.standard_normal((height, width)).cumsum(axis=1)
    depth = np.where(rng.random((height, width)) < 0.1, 0, surface).clip(0, 8000).astype(np.uint16)
    intrinsics = Intrinsics(fx=300.0, fy=310.0, cx=15.3, cy=11.7)
    points = backproject(depth, intrinsics)
    labelling = label_domains(points, points.valid, 50.0)
    labels = labelling.labels()
    assert same_partition(labels, brute_force_labels(depth, intrinsics, 50.0))
    # Per-domain reductions agree with pixel-wise ones.
    runs = labelling.runs
    counts = runs.pixel_counts()
    z_min, _ = runs.min_max(points.z)
    _, x_max = runs.min_max(points.x)
    y_sum = runs.sum(points.y)
    for domain in range(labelling.n_domains):
        inside = labels == domain
        assert counts[domain] == inside.sum()
        assert z_min[domain] == points.z[inside].min()
        assert x_max[domain] == points.x[inside].max()
        assert y_sum[domain] == pytest.approx(points.y[inside].sum(dtype=np.float64))


def test_no_valid_pixel_gives_no_domain() -> None:
    depth = np.zeros((4, 5), dtype=np.uint16)
    points = backproject(depth, Intrinsics(1.0, 1.0, 0.0, 0.0))
    labelling = label_domains(points, points.valid, 50.0)
    assert labelling.n_domains == 0
    assert (labelling.labels() == -1).all()


def test_edges_need_strictly_less_than_the_distance() -> None:
    # Two pixels on the optical axis row/column 0 with principal point there: distance = |dz|.
    depth = np.array([[1000, 1050]], dtype=np.uint16).repeat(2, axis=0)
    intrinsics = Intrinsics(fx=1e9, fy=1e9, cx=0.0, cy=0.0)
    points = backproject(depth, intrinsics)
    assert label_domains(points, points.valid, 50.0).n_domains == 2
    assert label_domains(points, points.valid, 50.5).n_domains == 1


@pytest.mark.parametrize("seed", range(3))
def test_reductions_over_a_subset_of_domains(seed: int) -> None:
    # Runs.subset (what the gate and the centroids use) reduces exactly the chosen domains.
    rng = np.random.default_rng(seed)
    depth = (1500 + 40 * rng.standard_normal((30, 40)).cumsum(axis=1)).clip(0, 8000).astype(np.uint16)
    depth[rng.random(depth.shape) < 0.15] = 0
    points = backproject(depth, Intrinsics(300.0, 300.0, 20.3, 15.1))
    labelling = label_domains(points, points.valid, 50.0)
    chosen = rng.permutation(labelling.n_domains)[: max(labelling.n_domains // 3, 1)]
    subset = labelling.runs.subset(chosen)
    low, high = subset.min_max(points.x)
    all_low, all_high = labelling.runs.min_max(points.x)
    np.testing.assert_array_equal(low, all_low[chosen])
    np.testing.assert_array_equal(high, all_high[chosen])
    np.testing.assert_allclose(subset.sum(points.z), labelling.runs.sum(points.z)[chosen], rtol=1e-12)
    np.testing.assert_array_equal(subset.pixel_counts(), labelling.runs.pixel_counts()[chosen])
    empty = labelling.runs.subset(np.zeros(0, dtype=int))
    assert empty.sum(points.x).shape == (0,) and empty.min_max(points.x)[0].shape == (0,)
