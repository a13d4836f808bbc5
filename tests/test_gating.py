"""Size gating (§2.1) on the kernel's statistics: the domains whose pixel-wise extents fit,
with the relaxed minima for a domain cut by the view (the box of the pixels with a reading)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from service.core.backproject import backproject
from service.core.config import DetectorConfig
from service.core.frame import Intrinsics
from service.core.gating import gate_reasons, size_gate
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
def test_gate_keeps_the_domains_whose_pixel_extents_fit(seed: int) -> None:
    config = dataclasses.replace(DetectorConfig(), min_pixels=10)
    depth = boxes_scene(seed)
    intrinsics = Intrinsics(150.0, 150.0, 50.2, 59.7)
    labelling = label_domains(depth, intrinsics)
    points = backproject(depth, intrinsics)
    gated = size_gate(labelling.stats, config, labelling.reading_box)
    expected = []
    view_x0, view_y0, view_x1, view_y1 = labelling.reading_box
    for domain in range(labelling.n_domains):
        inside = labelling.labels == domain
        r, c = np.nonzero(inside)
        tall = (float((-points.y[inside]).max()) - float((-points.y[inside]).min())) / 1000.0
        wide = (float(points.x[inside].max()) - float(points.x[inside].min())) / 1000.0
        cut_vertically = r.min() <= view_y0 + config.border_px or r.max() >= view_y1 - config.border_px
        cut_sideways = c.min() <= view_x0 + config.border_px or c.max() >= view_x1 - config.border_px
        min_tall = config.min_height_when_cut_m if cut_vertically else config.min_height_m
        min_wide = config.min_width_when_cut_m if cut_sideways else config.min_width_m
        if (
            len(r) >= config.min_pixels
            and min_tall <= tall <= config.max_height_m
            and min_wide <= wide <= config.max_width_m
        ):
            expected.append((-len(r), domain))
    # largest first, ties in label order
    assert [domain for _, domain in sorted(expected)] == gated.tolist()


def test_scenes_exercise_every_rule() -> None:
    config = DetectorConfig()
    reasons = set()
    for seed in range(12):
        labelling = label_domains(boxes_scene(seed), Intrinsics(150.0, 150.0, 50.2, 59.7))
        stats = labelling.stats
        big = stats.pixel_count >= config.min_pixels
        reasons |= {"too tall"} if (big & (stats.height_m > config.max_height_m)).any() else set()
        reasons |= {"too wide"} if (big & (stats.width_m > config.max_width_m)).any() else set()
        reasons |= {"gated"} if len(size_gate(stats, config, labelling.reading_box)) else set()
    assert reasons == {"too tall", "too wide", "gated"}


def test_a_domain_at_the_edge_of_the_readings_counts_as_cut() -> None:
    """Registered depth has no reading along its borders: a person leaving the view ends there."""
    depth = np.zeros((120, 100), dtype=np.uint16)
    depth[10:110, 12:88] = 5000  # the readings stop 10-12 px from the image border
    depth[85:110, 40:60] = 2000  # 0.33 m tall, touching the readings' lower edge
    labelling = label_domains(depth, Intrinsics(150.0, 150.0, 50.0, 60.0))
    config = DetectorConfig()
    assert labelling.reading_box == (12, 10, 87, 109)
    gated = size_gate(labelling.stats, config, labelling.reading_box)
    assert [tuple(labelling.stats.box[i]) for i in gated] == [(40, 85, 59, 109)]
    # against the image border it would not be cut, and too short for the gate
    assert len(size_gate(labelling.stats, config, (0, 0, 99, 119))) == 0


def test_gate_reasons_name_the_failed_rules() -> None:
    config = DetectorConfig()
    labelling = label_domains(boxes_scene(3), Intrinsics(150.0, 150.0, 50.2, 59.7))
    stats = labelling.stats
    every = np.arange(len(stats))
    reasons = gate_reasons(stats, config, labelling.reading_box, every)
    gated = set(size_gate(stats, config, labelling.reading_box).tolist())
    assert all((reason == "") == (i in gated) for i, reason in zip(every, reasons, strict=True))
    names = {"too few pixels", "too short", "too tall", "too narrow", "too wide"}
    assert any(reasons) and all(set(r.split(", ")) <= names for r in reasons if r)
