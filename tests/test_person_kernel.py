"""The person candidates', size gate's and person checks' compiled loops
(``service/core/_person.pyx``) give the numpy and OpenCV answers.

The stages against the numpy / OpenCV stages they replaced (``tests/person_reference.py``:
the modules at f41acd0) on every real depth frame, with and without a floor, in the default
configuration and in variants that split, rejoin and set aside more: the same labels,
statistics, gated domains and reasons.  Then each kernel against its reference on random
inputs: the closing against ``cv2.morphologyEx`` (every square size the word layout treats
apart), the top profile and the head rule against ``heads.py``, the floating and contact
tests, the selections on the statistics and the merge of two domains.
"""

from __future__ import annotations

import cv2
import numpy as np
import person_reference as reference
import pytest
from synthetic_scenes import Scene

from service.core import _person, candidates, gating, person_checks
from service.core.backproject import ray_factors
from service.core.config import DetectorConfig
from service.core.detector import choose_floor
from service.core.frame import FloorPlane, Frame, Intrinsics
from service.core.heads import across_axis, head_columns, top_profile
from service.core.labelling import DomainStats, Labelling, label_domains

DEFAULT = DetectorConfig()
POSE = FloorPlane.from_sensor_pose(0.8, 5.0, 2.0)
# variants that make the stages do more: people split from smaller domains, more heads
# rejoined, no solidity check (the head check then sees every gated domain), an even closing
CONFIGS = {
    "default": DEFAULT,
    "split more": DEFAULT.with_changes(split_min_person_area_m2=0.05, split_min_width_m=0.3),
    "rejoin more": DEFAULT.with_changes(rejoin_min_contact=0.1, rejoin_head_height_m=(0.05, 0.6)),
    "no solidity": DEFAULT.with_changes(check_solidity=None),
    "closing 8, no head": DEFAULT.with_changes(check_closing_px=8, check_head=False),
}


def same_stats(a: DomainStats, b: DomainStats) -> None:
    for name in (
        "domain",
        "pixel_count",
        "box",
        "height_min",
        "height_max",
        "width_min",
        "width_max",
        "point_sum",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def stages(frame: Frame, floor: FloorPlane | None, config: DetectorConfig, module: object) -> tuple:
    """Candidates, size gate and checks of ``module`` (the pipeline's or the reference) on a
    fresh labelling (the candidates edit the label image in place)."""
    labelling = label_domains(frame.depth, frame.intrinsics, floor)
    if module is reference:
        edited = reference.person_candidates(labelling, frame.depth, frame.intrinsics, floor, config)
        gated = reference.size_gate(edited.stats, config, edited.reading_box)
        failed = reference.person_checks(edited, gated, frame.depth, frame.intrinsics, floor, config)
    else:
        edited = candidates.person_candidates(labelling, frame.depth, frame.intrinsics, floor, config)
        gated = gating.size_gate(edited.stats, config, edited.reading_box)
        failed = person_checks.person_checks(edited, gated, frame.depth, frame.intrinsics, floor, config)
    return edited, gated, failed


def assert_same_stages(frame: Frame, floor: FloorPlane | None, config: DetectorConfig, name: str) -> dict:
    new_labelling, new_gated, new_failed = stages(frame, floor, config, candidates)
    old_labelling, old_gated, old_failed = stages(frame, floor, config, reference)
    np.testing.assert_array_equal(new_labelling.labels, old_labelling.labels, err_msg=name)
    same_stats(new_labelling.stats, old_labelling.stats)
    assert new_gated.tolist() == old_gated.tolist(), name
    assert list(new_failed.items()) == list(old_failed.items()), name  # reasons, in order
    return {
        "split": new_labelling.n_domains > label_domains(frame.depth, frame.intrinsics, floor).n_domains,
        "rejoined": bool((new_labelling.stats.pixel_count == 0).any()),
        "reasons": set(new_failed.values()),
    }


@pytest.mark.shared_data
def test_the_stages_are_the_numpy_stages_on_every_real_frame(data_root) -> None:
    from service.datasets import depth_scenes, skeltrack_scenes, uc3m_scenes

    scenes = [s for s in depth_scenes(data_root) if not s.synthetic]
    scenes += uc3m_scenes(data_root) + skeltrack_scenes(data_root)
    seen = {"split": 0, "rejoined": 0, "reasons": set()}
    frames = 0
    for scene in scenes:
        frame = scene.load()
        fitted = choose_floor(frame, DEFAULT).plane
        for floor_name, floor in (("none", None), ("pose", POSE), ("fitted", fitted)):
            for config_name, config in CONFIGS.items():
                done = assert_same_stages(frame, floor, config, f"{scene.name}, {floor_name}, {config_name}")
                seen["split"] += done["split"]
                seen["rejoined"] += done["rejoined"]
                seen["reasons"] |= done["reasons"]  # type: ignore[operator]
        frames += 1
    assert frames >= 80
    # every path was taken: splits, rejoined heads and each reason
    assert seen["split"] > 0 and seen["rejoined"] > 0
    assert seen["reasons"] == {"not solid", "floating", "no head", "too deep"}


def scenes() -> dict[str, Frame]:
    two = Scene()
    two.person(-0.2, 2.5)
    two.person(0.22, 2.5, height_m=1.65)
    chin = Scene()
    chin.person(0.0, 2.0, chin_step_m=0.1)
    board = Scene()
    board.box((-0.3, 0.3), 2.0, 1.0, 3.0)
    hidden = Scene()
    hidden.box((-0.3, 0.3), 2.0, 1.0, 3.0)
    hidden.box((-0.8, 0.8), 1.0, 0.0, 2.0)
    arm = Scene()
    arm.person(0.0, 2.5, arm_up=True, height_m=1.5)
    return {
        "two people": two.frame(noise_mm=2.0),
        "head at the chin": chin.frame(noise_mm=2.0),
        "floating board": board.frame(noise_mm=1.0),
        "hidden board": hidden.frame(noise_mm=1.0),
        "raised arm": arm.frame(noise_mm=2.0),
    }


@pytest.mark.parametrize("name", list(scenes()))
def test_the_stages_are_the_numpy_stages_on_synthetic_scenes(name: str) -> None:
    frame = scenes()[name]
    for config_name, config in CONFIGS.items():
        floor = choose_floor(frame, config).plane
        assert_same_stages(frame, floor, config, f"{name}, {config_name}")


# --------------------------------------------------------------------------------------------
# the closing
# --------------------------------------------------------------------------------------------


def random_mask(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    if rng.random() < 0.3:
        return rng.random((height, width)) < rng.uniform(0.02, 0.98)
    mask = np.zeros((height, width), dtype=bool)
    for _ in range(int(rng.integers(1, 5))):
        y, x = int(rng.integers(0, height)), int(rng.integers(0, width))
        dy, dx = int(rng.integers(1, height // 2 + 2)), int(rng.integers(1, width // 2 + 2))
        mask[max(y - dy, 0) : y + dy, max(x - dx, 0) : x + dx] = True
    return mask & (rng.random((height, width)) < rng.uniform(0.85, 1.0))


def opencv_counts(mask: np.ndarray, size: int) -> tuple[int, int]:
    padded = cv2.copyMakeBorder(mask.astype(np.uint8), size, size, size, size, cv2.BORDER_CONSTANT, value=0)
    closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, np.ones((size, size), np.uint8))
    return int(np.count_nonzero(mask)), int(np.count_nonzero(closed))


# 1 (no window), even sizes (the anchor off centre), the unrolled 5..8, the largest of the
# one-pass row windows (32) and beyond it, and past one word of left margin (66)
SIZES = [1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 31, 32, 33, 64, 65, 66]


@pytest.mark.parametrize("size", SIZES)
def test_the_closing_counts_opencvs_pixels(size: int) -> None:
    rng = np.random.default_rng(size)
    for _ in range(150):
        height, width = (int(v) for v in rng.integers(1, 200, 2))
        mask = random_mask(rng, height, width)
        expected = opencv_counts(mask, size)
        assert _person.mask_closing(mask.view(np.uint8), size) == expected
        # the same mask as one label of a larger image, with other labels around it
        labels = rng.integers(-1, 3, (height + 9, width + 71)).astype(np.int32)
        y0, x0 = int(rng.integers(0, 10)), int(rng.integers(0, 72))
        y0, x0 = min(y0, labels.shape[0] - height), min(x0, labels.shape[1] - width)
        box = labels[y0 : y0 + height, x0 : x0 + width]
        box[box == 7] = 0
        box[mask] = 7
        assert _person.label_closing(labels, 7, x0, y0, x0 + width - 1, y0 + height - 1, size) == expected


def test_solidity_is_opencvs() -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        mask = random_mask(rng, int(rng.integers(1, 120)), int(rng.integers(1, 120)))
        assert person_checks.solidity(mask, 7) == reference.solidity(mask, 7)
    with pytest.raises(ValueError, match="closing_px"):
        person_checks.solidity(np.ones((3, 3), bool), 0)


# --------------------------------------------------------------------------------------------
# the top profile and the head rule
# --------------------------------------------------------------------------------------------


def labelled_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels (several domains, holes, columns without the domain), heights and depth."""
    rows, cols = 120, 160
    labels = np.full((rows, cols), -1, dtype=np.int32)
    for label in range(4):
        y, x = int(rng.integers(0, rows)), int(rng.integers(0, cols))
        labels[
            max(y - 30, 0) : y + int(rng.integers(1, 60)), max(x - 40, 0) : x + int(rng.integers(1, 60))
        ] = label
    labels[rng.random((rows, cols)) < 0.1] = -1
    height = (rng.normal(size=(rows, cols)) * 500 + 1000).astype(np.float32)
    depth = rng.integers(500, 6000, (rows, cols)).astype(np.uint16)
    return labels, height, depth


@pytest.mark.parametrize("floor", [None, POSE, FloorPlane.from_sensor_pose(1.2, 20.0, -8.0)])
def test_the_top_profile_is_numpy(floor: FloorPlane | None) -> None:
    rng = np.random.default_rng(12)
    intrinsics = Intrinsics(150.0, 150.0, 80.2, 59.7)
    axis = across_axis(floor)
    ku, kv = ray_factors((120, 160), intrinsics)
    for _ in range(40):
        labels, height, depth = labelled_scene(rng)
        for label in range(4):
            rows, cols = np.nonzero(labels == label)
            if len(rows) == 0:
                continue
            x0, y0 = int(cols.min()), int(rows.min())
            x1, y1 = int(cols.max()) + int(rng.integers(0, 3)), int(rows.max())  # empty columns too
            x1 = min(x1, 159)
            inside = labels[y0 : y1 + 1, x0 : x1 + 1] == label
            expected = top_profile(inside, height, depth, x0, y0, ku, kv, axis)
            top, across = np.empty(x1 - x0 + 1), np.empty(x1 - x0 + 1)
            found = _person.top_profile(
                labels,
                height,
                depth,
                ku.reshape(-1),
                kv.reshape(-1),
                axis,
                label,
                x0,
                y0,
                x1,
                y1,
                top,
                across,
            )
            assert found == np.count_nonzero(inside.any(axis=0))
            np.testing.assert_array_equal(top, expected.top)
            np.testing.assert_array_equal(across, expected.across)


def random_profile(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Bumps (heads, shoulders, arms, flat tops) on a random walk, with gaps and plateaus."""
    n = int(rng.integers(0, 400))
    x = np.arange(n, dtype=np.float64)
    top = 1000 + np.cumsum(rng.normal(size=n) * rng.uniform(0, 30))
    for _ in range(int(rng.integers(0, 5))):
        centre, width = rng.uniform(0, max(n, 1)), rng.uniform(3, 60)
        top += rng.uniform(100, 600) * np.exp(-(((x - centre) / width) ** 2))
    if rng.random() < 0.5:
        top = np.round(top / 50) * 50  # plateaus: equal heights
    top[rng.random(n) < rng.uniform(0, 0.2)] = -np.inf
    pitch = rng.choice([0.0, 1e-7, 0.002, 0.005, 0.02])
    across = (x * pitch + rng.normal(size=n) * pitch * 0.2).astype(np.float32).astype(np.float64)
    across[~np.isfinite(top)] = np.nan
    return top, across


def test_the_head_rule_is_numpy() -> None:
    rng = np.random.default_rng(13)
    rule = candidates.head_rule(DEFAULT)
    found = 0
    for _ in range(3000):
        top, across = random_profile(rng)
        profile = reference.TopProfile(top=top, across=across)
        for max_heads in (1, 2, 6):
            expected = head_columns(profile, rule, max_heads=max_heads)
            assert _person.head_columns(top, across, rule.kernel_args(), max_heads) == expected
            found += len(expected)
    assert found > 100  # the random profiles do show heads


def test_the_cuts_are_numpy() -> None:
    rng = np.random.default_rng(14)
    config = DEFAULT.with_changes(split_valley_drop_m=0.05)
    cuts = 0
    for _ in range(200):
        labels, height, depth = labelled_scene(rng)
        intrinsics = Intrinsics(150.0, 150.0, 80.2, 59.7)
        ku, kv = ray_factors((120, 160), intrinsics)
        stats = label_domains(depth, intrinsics).stats  # boxes of some size; labels replaced below
        domains = np.array([d for d in range(4) if (labels == d).any()], dtype=np.int64)
        box = np.zeros((4, 4), dtype=np.int64)
        for d in domains:
            rows, cols = np.nonzero(labels == d)
            box[d] = (cols.min(), rows.min(), cols.max(), rows.max())
        new = _person.split_cuts(
            labels, height, depth, ku.reshape(-1), kv.reshape(-1), across_axis(None), domains, box,
            candidates.head_rule_args(config), config.split_max_people, config.split_valley_drop_m,
        )  # fmt: skip
        for d, got in zip(domains.tolist(), new, strict=True):
            x0, y0, x1, y1 = box[d].tolist()
            inside = labels[y0 : y1 + 1, x0 : x1 + 1] == d
            profile = top_profile(inside, height, depth, x0, y0, ku, kv, across_axis(None))
            assert got == reference._cut_columns(profile, config)
            cuts += len(got)
        assert len(stats) > 0
    assert cuts > 0


# --------------------------------------------------------------------------------------------
# floating, contacts, the selections and the merge
# --------------------------------------------------------------------------------------------


def test_hidden_below_is_numpy() -> None:
    rng = np.random.default_rng(15)
    hidden = 0
    for _ in range(300):
        labels, _, depth = labelled_scene(rng)
        depth[rng.random(depth.shape) < 0.2] = 0
        for label in range(4):
            rows, cols = np.nonzero(labels == label)
            if len(rows) == 0:
                continue
            x0, y0, x1, y1 = int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max())
            inside = labels[y0 : y1 + 1, x0 : x1 + 1] == label
            config = DEFAULT.with_changes(
                check_hidden_px=int(rng.integers(1, 12)), check_hidden_share=float(rng.uniform(0.05, 1))
            )
            expected = reference._hidden_below(inside, depth, x0, y0, config)
            got = _person.hidden_below(
                labels, depth, label, x0, y0, x1, y1, config.check_hidden_px, config.check_hidden_mm,
                config.check_hidden_share,
            )  # fmt: skip
            assert got == expected
            hidden += got
    assert 0 < hidden < 1000


def test_head_contacts_are_numpy() -> None:
    rng = np.random.default_rng(16)
    contacts = 0
    for _ in range(300):
        labels, _, depth = labelled_scene(rng)
        for head in range(4):
            rows, cols = np.nonzero(labels == head)
            if len(rows) == 0:
                continue
            box = (int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max()))
            config = DEFAULT.with_changes(
                rejoin_gap_px=int(rng.integers(1, 10)), rejoin_step_mm=float(rng.uniform(50, 3000))
            )
            expected = reference.head_contacts(labels, depth, head, box, config)
            got = _person.head_contacts(
                labels, depth, head, *box, config.rejoin_gap_px, config.rejoin_step_mm
            )
            assert got == expected
            contacts += got[1] >= 0
    assert contacts > 0


def random_stats(rng: np.random.Generator, n: int) -> DomainStats:
    x0, y0 = rng.integers(0, 600, n), rng.integers(0, 440, n)
    box = np.stack([x0, y0, x0 + rng.integers(0, 40, n), y0 + rng.integers(0, 40, n)], axis=1).astype(np.intp)
    low = rng.normal(size=(n, 2)) * 500
    extents = np.concatenate([low, low + rng.uniform(0, 2500, (n, 2))], axis=1)[:, [0, 2, 1, 3]]
    return DomainStats(
        domain=np.arange(n),
        pixel_count=rng.integers(0, 3000, n),
        box=box,
        height_min=extents[:, 0],  # strided columns, as the labelling's are
        height_max=extents[:, 1],
        width_min=extents[:, 2],
        width_max=extents[:, 3],
        point_sum=rng.uniform(-1e6, 4e7, (n, 3)),
    )


def test_the_selections_on_the_statistics_are_numpy() -> None:
    rng = np.random.default_rng(17)
    intrinsics = Intrinsics(525.0, 525.0, 319.5, 239.5)
    for trial in range(200):
        stats = random_stats(rng, int(rng.integers(0, 500)))
        config = DEFAULT.with_changes(
            min_pixels=int(rng.integers(1, 300)),
            rejoin_min_pixels=int(rng.integers(1, 300)),
            min_height_when_cut_m=None if trial % 3 == 0 else 0.2,
            min_width_when_cut_m=None if trial % 4 == 0 else 0.15,
            border_px=int(rng.integers(0, 10)),
        )
        view = (int(rng.integers(0, 30)), int(rng.integers(0, 30)), 639 - int(rng.integers(0, 30)), 479)
        assert candidates._head_sized(stats, config).tolist() == reference._head_sized(stats, config).tolist()
        assert (
            gating.size_gate(stats, config, view).tolist()
            == reference.size_gate(stats, config, view).tolist()
        )
        labelling = Labelling(
            np.zeros((480, 640), np.int32), np.zeros((480, 640), np.float32), 1, view, stats
        )
        # the split's candidates: the reference's stop at its candidate list when no label matches
        got = _person.split_candidates(
            *stats.kernel_arrays(), stats.point_sum, intrinsics.fx, intrinsics.fy,
            config.min_pixels, 2 * config.split_min_person_area_m2, config.shoulder_drop_m,
            config.max_height_m, max(config.split_min_width_m, 2 * config.shoulder_width_m),
            config.split_max_width_m,
        )  # fmt: skip
        count = np.maximum(stats.pixel_count, 1)
        mean_z_m = stats.point_sum[:, 2] / count / 1000.0
        area = stats.pixel_count * (mean_z_m / intrinsics.fx) * (mean_z_m / intrinsics.fy)
        expected = np.flatnonzero(
            (stats.pixel_count >= config.min_pixels)
            & (area >= 2 * config.split_min_person_area_m2)
            & (stats.height_m >= config.shoulder_drop_m)
            & (stats.height_m <= config.max_height_m)
            & (stats.width_m >= max(config.split_min_width_m, 2 * config.shoulder_width_m))
            & (stats.width_m <= config.split_max_width_m)
        )
        assert got.tolist() == expected.tolist()
        assert labelling.n_domains == len(stats)


def test_merging_domains_is_numpy() -> None:
    rng = np.random.default_rng(18)
    for _ in range(200):
        stats = random_stats(rng, int(rng.integers(2, 50)))
        old, new = stats, stats
        for step in range(int(rng.integers(1, 5))):
            source, target = (int(v) for v in rng.choice(len(stats), 2, replace=False))
            old = reference._merge_stats(old, source, target)
            new = candidates._merge_stats(new, source, target, in_place=step > 0)
            same_stats(new, old)
        assert new is not stats  # the input's arrays are never changed


def numpy_spread(labels, depth, ku, kv, along, label, box, step):
    """``_person.depth_spread`` in numpy: positions as ``reference.depth_ratio`` computes them."""
    x0, y0, x1, y1 = box
    inside = labels[y0 : y1 + 1 : step, x0 : x1 + 1 : step] == label
    rows, columns = np.nonzero(inside)
    rows, columns = rows * step, columns * step
    z = depth[y0 + rows, x0 + columns].astype(np.float64)
    keep = z > 0
    rows, columns, z = rows[keep], columns[keep], z[keep]
    if len(z) < 2:
        return None, len(z)
    k_u, k_v = ku.astype(np.float64)[x0 + columns], kv.astype(np.float64)[y0 + rows]
    position = (along[0] * k_u + along[1] * k_v + along[2]) * z / 1000.0
    low, high = np.percentile(position, [5.0, 95.0])
    return (float(low), float(high)), len(z)


def test_the_depth_spread_is_numpys_percentiles() -> None:
    rng = np.random.default_rng(17)
    ku = ((np.arange(160) - 80.0) / 130.0).astype(np.float32)
    kv = ((np.arange(120) - 60.0) / 130.0).astype(np.float32)
    compared = small = 0
    for trial in range(400):
        labels, _, depth = labelled_scene(rng)
        depth[rng.random(depth.shape) < 0.2] = 0
        if trial % 4 == 0:  # many equal positions: the ties of the selection
            depth[depth > 0] = 2000
        along = rng.normal(size=3)
        along /= np.linalg.norm(along)
        step = int(rng.integers(1, 4))
        for label in range(4):
            rows, cols = np.nonzero(labels == label)
            if len(rows) == 0:
                continue
            box = (int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max()))
            if trial % 7 == 0:  # a corner of the domain: few or no pixels
                box = (box[0], box[1], min(box[0] + 1, box[2]), min(box[1] + 1, box[3]))
            expected, count = numpy_spread(labels, depth, ku, kv, along, label, box, step)
            low, high, n = _person.depth_spread(labels, depth, ku, kv, *along.tolist(), label, *box, step)
            assert n == count
            if expected is None:
                assert np.isnan(low) and np.isnan(high)
                small += 1
            else:
                assert (low, high) == expected
                compared += 1
    assert compared > 500 and small > 0
    with pytest.raises(ValueError, match="step"):
        _person.depth_spread(labels, depth, ku, kv, 0.0, 0.0, 1.0, 0, 0, 0, 5, 5, 0)
    with pytest.raises(ValueError, match="box"):
        _person.depth_spread(labels, depth, ku, kv, 0.0, 0.0, 1.0, 0, 0, 0, 500, 5, 1)
