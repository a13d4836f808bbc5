"""Size gating (§2.1): setting aside the domains provably too tall or too wide changes nothing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from service.core.backproject import backproject
from service.core.config import DetectorConfig
from service.core.floor import height_and_width_axes
from service.core.frame import Intrinsics
from service.core.gating import domain_stats, size_gate
from service.core.labelling import label_domains


def boxes_scene(seed: int) -> np.ndarray:
    """A noisy far wall with boxes of random sizes in front of it (some person-sized, some too
    tall or too wide, some cut by the border), each a slanted noisy surface."""
    rng = np.random.default_rng(seed)
    height, width = 120, 100
    depth = 5000 + 8 * rng.standard_normal((height, width))
    for _ in range(8):
        z = rng.uniform(1200, 4200)
        box_h, box_w = rng.integers(4, 120), rng.integers(4, 100)
        top, left = rng.integers(-5, height - 2), rng.integers(-5, width - 2)
        rows = slice(max(top, 0), max(top + box_h, 0))
        cols = slice(max(left, 0), max(left + box_w, 0))
        slope = rng.uniform(-15, 15)
        patch = depth[rows, cols]
        depth[rows, cols] = z + slope * np.arange(patch.shape[1]) + 4 * rng.standard_normal(patch.shape)
    depth[rng.random((height, width)) < 0.03] = 0
    return depth.clip(0, 8000).astype(np.uint16)


@pytest.mark.parametrize("seed", range(12))
def test_setting_aside_too_large_domains_keeps_the_gate(seed: int) -> None:
    config = dataclasses.replace(DetectorConfig(), min_pixels=10)
    points = backproject(boxes_scene(seed), Intrinsics(150.0, 150.0, 50.2, 59.7))
    height, across = height_and_width_axes(points, None)
    labelling = label_domains(points, points.valid, config.neighbour_distance_mm)
    every = domain_stats(labelling, height, across, min_pixels=config.min_pixels)
    bounded = domain_stats(
        labelling,
        height,
        across,
        min_pixels=config.min_pixels,
        max_height_m=config.max_height_m,
        max_width_m=config.max_width_m,
    )
    # Only domains that are really too tall or too wide were set aside ...
    set_aside = ~np.isin(every.domain, bounded.domain)
    assert ((every.height_m > config.max_height_m) | (every.width_m > config.max_width_m))[set_aside].all()
    # ... and the scenes do exercise it.
    assert set_aside.any()
    # The gate keeps the same domains, with the same measurements.
    shape = labelling.shape
    kept_every = every.domain[size_gate(every, config, shape)]
    kept_bounded_index = size_gate(bounded, config, shape)
    np.testing.assert_array_equal(bounded.domain[kept_bounded_index], kept_every)
    position = np.searchsorted(every.domain, bounded.domain)
    np.testing.assert_array_equal(every.domain[position], bounded.domain)
    for name in ("pixel_count", "box", "height_min", "height_max", "width_min", "width_max"):
        np.testing.assert_array_equal(getattr(bounded, name), getattr(every, name)[position], err_msg=name)
    np.testing.assert_array_equal(bounded.runs.pixel_counts(), bounded.pixel_count)
