"""Person candidates: heads rejoined to their torsos, several people in one domain split, a
single person never split; and the person checks (solid, standing on something, a head)."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_scenes import Scene

from service.core.candidates import person_candidates
from service.core.config import DetectorConfig
from service.core.detector import choose_floor, segment_frame
from service.core.frame import Frame
from service.core.labelling import label_domains
from service.core.person_checks import solidity

DEFAULT = DetectorConfig()


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


def gated_masks(frame: Frame, config: DetectorConfig = DEFAULT) -> list[np.ndarray]:
    """Full-frame masks of the domains that pass the gate and the checks."""
    seg = segment_frame(frame, config)
    masks = []
    for index in seg.gated:
        x0, y0, x1, y1 = seg.box(int(index))
        full = np.zeros(frame.shape, dtype=bool)
        full[y0 : y1 + 1, x0 : x1 + 1] = seg.domain_mask(int(index))
        masks.append(full)
    return masks


def matched(masks: list[np.ndarray], person: np.ndarray, threshold: float = 0.5) -> bool:
    return any(iou(m, person) >= threshold for m in masks)


def together(frame: Frame, first: np.ndarray, second: np.ndarray, config: DetectorConfig = DEFAULT) -> bool:
    """The 50 mm labelling (no candidates stage) puts most of both people in one domain."""
    labels = label_domains(frame.depth, frame.intrinsics, choose_floor(frame, config).plane).labels
    both = labels[first & (labels >= 0)]
    if len(both) == 0:
        return False
    domain = np.bincount(both).argmax()
    return bool(
        np.count_nonzero(first & (labels == domain)) >= 0.8 * np.count_nonzero(first)
        and np.count_nonzero(second & (labels == domain)) >= 0.8 * np.count_nonzero(second)
    )


# --------------------------------------------------------------------------------------------
# heads
# --------------------------------------------------------------------------------------------


def test_a_head_cut_at_the_chin_is_rejoined() -> None:
    scene = Scene()
    scene.person(0.0, 2.0, chin_step_m=0.1)  # the face 0.1 m nearer than the neck: two domains
    frame = scene.frame(noise_mm=2.0)
    person = scene.mask_of(lambda s: s.person(0.0, 2.0, chin_step_m=0.1))
    labelling = label_domains(frame.depth, frame.intrinsics, choose_floor(frame, DEFAULT).plane)
    shares = np.bincount(labelling.labels[person & (labelling.labels >= 0)]) / np.count_nonzero(person)
    assert np.count_nonzero(shares >= 0.03) == 2  # the torso, and the head apart from it
    assert matched(gated_masks(frame), person)
    # without the rejoin the headless torso fails the head check, and nothing is gated
    assert not gated_masks(frame, DEFAULT.with_changes(rejoin_heads=False))


def test_rejoin_leaves_a_whole_person_and_separate_objects_alone() -> None:
    scene = Scene()
    scene.person(0.0, 2.5)
    scene.box((0.5, 0.75), 1.2, 1.0, 2.0)  # a head-sized box beside him, nearer, in mid-air
    frame = scene.frame(noise_mm=2.0)
    labelling = label_domains(frame.depth, frame.intrinsics, choose_floor(frame, DEFAULT).plane)
    before = labelling.stats.pixel_count.copy()
    after = person_candidates(
        labelling, frame.depth, frame.intrinsics, None, DEFAULT.with_changes(split_people=False)
    )
    np.testing.assert_array_equal(after.stats.pixel_count, before)


# --------------------------------------------------------------------------------------------
# several people in one domain
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("overlap_m", [0.02, 0.06, 0.1])
@pytest.mark.parametrize("distance_m", [2.0, 3.5])
def test_two_people_shoulder_to_shoulder_are_split(overlap_m: float, distance_m: float) -> None:
    left, right = -0.22 + overlap_m / 2, 0.22 - overlap_m / 2
    scene = Scene()
    scene.person(left, distance_m)
    scene.person(right, distance_m, height_m=1.65)
    frame = scene.frame(noise_mm=2.0)
    first = scene.mask_of(lambda s: s.person(left, distance_m))
    second = scene.mask_of(lambda s: s.person(right, distance_m, height_m=1.65)) & ~first
    assert together(frame, first, second), "the scene must merge them"
    masks = gated_masks(frame)
    assert matched(masks, first, 0.7) and matched(masks, second, 0.7)


def test_a_person_with_an_arm_raised_is_not_split() -> None:
    scene = Scene()
    scene.person(0.0, 2.5, arm_up=True, height_m=1.5)  # 1.5 m + the arm: under the gate's maximum
    frame = scene.frame(noise_mm=2.0)
    labelling = label_domains(frame.depth, frame.intrinsics, choose_floor(frame, DEFAULT).plane)
    before = labelling.n_domains
    after = person_candidates(
        labelling, frame.depth, frame.intrinsics, choose_floor(frame, DEFAULT).plane, DEFAULT
    )
    assert after.n_domains == before


@pytest.mark.shared_data
def test_no_labelled_person_is_split(data_root) -> None:
    """On every real labelled frame, a domain cut in two never leaves a person across both."""
    from service.datasets import labelled_depth_scenes

    for scene in labelled_depth_scenes(data_root):
        if scene.synthetic or not scene.has_people:
            continue
        frame = scene.load()
        plane = choose_floor(frame, DEFAULT).plane
        labelling = label_domains(frame.depth, frame.intrinsics, plane)
        n = labelling.n_domains
        split = person_candidates(labelling, frame.depth, frame.intrinsics, plane, DEFAULT)
        if split.n_domains == n:
            continue
        for person in (p.mask for p in scene.persons(frame.depth) if not p.partial):
            labels = split.labels[person]
            labels = labels[labels >= 0]
            shares = np.bincount(labels, minlength=split.n_domains) / max(len(labels), 1)
            parts = np.flatnonzero(shares >= 0.2)
            assert len(parts) <= 1 or not (parts >= n).any(), f"{scene.name}: a person split in two"


@pytest.mark.shared_data
@pytest.mark.parametrize("gap_px", [-30, -20, -12])
def test_two_real_people_composed_side_by_side_are_split(data_root, gap_px: int) -> None:
    """Two real single-person depth domains (uc3m alberto1 and juggling1, both at 2.3-2.5 m)
    pasted side by side, overlapping by ``-gap_px`` columns, the second moved in depth so that
    the edges that meet lie at one depth: one domain without the split, two with it."""
    from service.datasets import uc3m_scenes

    scenes = {s.name: s for s in uc3m_scenes(data_root)}
    pieces = []
    for name in ("uc3m:depth/alberto1", "uc3m:depth/juggling1"):
        frame = scenes[name].load()
        mask = scenes[name].persons(frame.depth)[0].mask & (frame.depth > 0)
        rows, cols = np.nonzero(mask)
        depth = np.where(mask, frame.depth, 0)[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
        pieces.append(depth.astype(np.int32))
    # the meeting edges (the first's right side, the second's left side) at one depth
    right_edge = pieces[0][:, -15:]
    left_edge = pieces[1][:, :15]
    shift = int(np.median(right_edge[right_edge > 0])) - int(np.median(left_edge[left_edge > 0]))
    pieces[1] = np.where(pieces[1] > 0, pieces[1] + shift, 0)
    height = max(p.shape[0] for p in pieces)
    width = pieces[0].shape[1] + pieces[1].shape[1] + gap_px
    canvas = np.zeros((480, 640), dtype=np.int32)
    top, left = 470 - height, (640 - width) // 2
    boxes = []
    x = left
    for piece in pieces:
        y = top + height - piece.shape[0]
        region = canvas[y : y + piece.shape[0], x : x + piece.shape[1]]
        np.copyto(region, piece, where=(piece > 0) & ((region == 0) | (piece < region)))  # nearest wins
        box = np.zeros((480, 640), dtype=bool)
        box[y : y + piece.shape[0], x : x + piece.shape[1]] = piece > 0
        boxes.append(box)
        x += piece.shape[1] + gap_px
    first, second = boxes[0], boxes[1] & ~boxes[0]
    frame = Frame(depth=canvas.astype(np.uint16), intrinsics=scenes["uc3m:depth/alberto1"].load().intrinsics)
    config = DEFAULT.with_changes(fit_floor=False, check_head=False)  # the people and nothing else
    assert together(frame, first, second, config), "the composed frame must merge them"
    masks = gated_masks(frame, config)
    assert matched(masks, first, 0.7) and matched(masks, second, 0.7)


# --------------------------------------------------------------------------------------------
# person checks
# --------------------------------------------------------------------------------------------


def test_solidity_counts_holes() -> None:
    solid = np.ones((40, 30), dtype=bool)
    assert solidity(solid, 7) == 1.0
    holed = solid.copy()
    holed[::3, ::3] = False
    assert solidity(holed, 7) < 0.95


def test_checks_keep_a_person_and_drop_a_sensor_noise_blob() -> None:
    rng = np.random.default_rng(1)
    scene = Scene()
    scene.person(-0.6, 3.0)
    scene.box((0.3, 0.9), 1.7, 0.6, 2.5)  # a person-sized board, riddled with holes below
    frame = scene.frame(noise_mm=2.0)
    person = scene.mask_of(lambda s: s.person(-0.6, 3.0))
    depth = frame.depth.copy()
    board = scene.mask_of(lambda s: s.box((0.3, 0.9), 1.7, 0.6, 2.5))
    depth[board & (rng.random(depth.shape) < 0.3)] = 0
    seg = segment_frame(Frame(depth=depth, intrinsics=frame.intrinsics), DEFAULT)
    assert "not solid" in seg.set_aside.values()
    assert matched(gated_masks(Frame(depth=depth, intrinsics=frame.intrinsics)), person)


def test_checks_drop_a_floating_board_unless_something_nearer_hides_its_foot() -> None:
    floating = Scene()
    floating.box((-0.3, 0.3), 2.0, 1.0, 3.0)  # a board from 1.0 to 2.0 m above the floor
    seg = segment_frame(floating.frame(noise_mm=1.0), DEFAULT)
    assert list(seg.set_aside.values()) == ["floating"]
    hidden = Scene()
    hidden.box((-0.3, 0.3), 2.0, 1.0, 3.0)
    hidden.box((-0.8, 0.8), 1.0, 0.0, 2.0)  # a desk in front of it, up to its lower edge
    seg = segment_frame(hidden.frame(noise_mm=1.0), DEFAULT)
    assert "floating" not in seg.set_aside.values()


def test_checks_drop_a_cupboard_without_a_head() -> None:
    scene = Scene()
    scene.box((-0.3, 0.3), 1.6, 0.0, 3.0)  # person-sized, solid, on the floor: flat on top
    seg = segment_frame(scene.frame(noise_mm=1.0), DEFAULT)
    assert list(seg.set_aside.values()) == ["no head"]


def test_the_paper_runs_no_check() -> None:
    scene = Scene()
    scene.box((-0.3, 0.3), 1.6, 0.0, 3.0)
    frame = scene.frame(noise_mm=1.0, with_floor=True)
    seg = segment_frame(frame, DetectorConfig.paper())
    assert not seg.set_aside and len(seg.gated) == 1


# --------------------------------------------------------------------------------------------
# too deep
# --------------------------------------------------------------------------------------------


def shelf(scene: Scene, x_m: float, z_m: float, *, depth_m: float = 1.0, height_m: float = 1.0) -> None:
    """A shelf seen at an angle: 2 cm strips stepping 2 cm back and 1 cm across, ``depth_m``
    deep along the view from ``z_m``, standing on the floor (every strip within 50 mm of the
    next, so one domain)."""
    steps = round(depth_m / 0.02)
    for i in range(steps):
        scene.slab((x_m + 0.01 * i, x_m + 0.01 * i + 0.012), height_m, 0.0, z_m + 0.02 * i)


def domain_under(seg, mask: np.ndarray) -> int:  # type: ignore[no-untyped-def]
    labels = seg.labelling.labels[mask & (seg.labelling.labels >= 0)]
    label = int(np.bincount(labels).argmax())
    return int(np.flatnonzero(seg.labelling.stats.domain == label)[0])


def test_a_shelf_is_too_deep_and_a_person_is_not() -> None:
    from service.core.backproject import ray_factors
    from service.core.person_checks import depth_ratio

    scene = Scene(camera_height_m=1.0, wall_m=6.0)
    scene.person(-0.7, 2.5)
    shelf(scene, 0.3, 2.2)
    frame = scene.frame(with_floor=True)
    person = scene.mask_of(lambda s: s.person(-0.7, 2.5))
    the_shelf = scene.mask_of(lambda s: shelf(s, 0.3, 2.2))
    # without the head check the shelf passes every other check; the depth check sets it aside
    config = DEFAULT.with_changes(check_head=False)
    seg = segment_frame(frame, config)
    ku, kv = ray_factors(frame.shape, frame.intrinsics)
    floor = choose_floor(frame, config).plane
    person_index, shelf_index = domain_under(seg, person), domain_under(seg, the_shelf)
    assert depth_ratio(seg.labelling, person_index, frame.depth, ku, kv, floor) < 0.1  # a flat slab
    assert 0.8 < depth_ratio(seg.labelling, shelf_index, frame.depth, ku, kv, floor) < 1.1
    assert seg.set_aside.get(shelf_index) == "too deep"
    assert person_index in seg.gated.tolist()
    # the check off, the shelf passes
    unchecked = segment_frame(frame, config.with_changes(check_depth_ratio=None))
    assert shelf_index in unchecked.gated.tolist() and shelf_index not in unchecked.set_aside
    # cut at the bottom by the view, the looser limit holds: the same shelf, limits (0.45, 1.5)
    loose = segment_frame(frame, config.with_changes(check_depth_ratio=(0.45, 1.5)))
    assert loose.set_aside.get(shelf_index) == "too deep"  # it stands on the floor in view: whole
