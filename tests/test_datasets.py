"""The data catalogue (service.datasets) against the real shared data, and our annotation files.

Silhouette loading takes about 0.6 s (Penn-Fudan), 2.5 s (MPEG-7) and 0.4 s (mOSD), so each
set is loaded once per module; scenes load in under 0.1 s each.  The tests that read only the
annotation files or build scenes by hand run without the data.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service import datasets
from service.core.frame import Frame

pytestmark = pytest.mark.shared_data

SIDES = {"left", "right", "top", "bottom"}


@pytest.fixture(scope="module")
def pennfudan(data_root: Path) -> list[datasets.Silhouette]:
    return datasets.pennfudan_silhouettes(data_root)


@pytest.fixture(scope="module")
def mpeg7_all(data_root: Path) -> list[datasets.Silhouette]:
    return datasets.mpeg7_silhouettes(data_root, include_children=True)


@pytest.fixture(scope="module")
def mosd(data_root: Path) -> list[datasets.Silhouette]:
    return datasets.mosd_object_silhouettes(data_root)


@pytest.fixture(scope="module")
def scenes(data_root: Path) -> list[datasets.DepthScene]:
    return datasets.depth_scenes(data_root)


@pytest.fixture(scope="module")
def labelled(data_root: Path) -> list[datasets.DepthScene]:
    return datasets.labelled_depth_scenes(data_root)


def _check(silhouettes: list[datasets.Silhouette]) -> None:
    for s in silhouettes:
        assert s.mask.dtype == np.bool_ and s.mask.ndim == 2, s.source
        assert s.mask.any(), s.source
        # cropped with a False margin on every side
        m = datasets.MASK_MARGIN
        assert not s.mask[:m].any() and not s.mask[-m:].any(), s.source
        assert not s.mask[:, :m].any() and not s.mask[:, -m:].any(), s.source
        assert s.cut_sides <= SIDES, s.source


def test_data_root(data_root: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    assert datasets.data_root(data_root) == data_root
    monkeypatch.setenv("FCM_PEOPLE_DATA", str(data_root))
    assert datasets.data_root() == data_root
    missing = tmp_path / "nowhere"
    monkeypatch.setenv("FCM_PEOPLE_DATA", str(missing))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        datasets.data_root()


def test_pennfudan(pennfudan: list[datasets.Silhouette]) -> None:
    assert len(pennfudan) == 423
    assert all(s.is_human for s in pennfudan)
    assert pennfudan[0].source == "pennfudan:FudanPed00001#1"
    assert [s.source for s in pennfudan] == sorted(
        (s.source for s in pennfudan), key=lambda t: (t.split("#")[0], int(t.split("#")[1]))
    )
    assert len({s.source for s in pennfudan}) == 423
    assert 0 < sum(bool(s.cut_sides) for s in pennfudan) < 50
    _check(pennfudan)
    # pedestrians are upright: taller than wide (the MANIFEST: 180-390 px tall)
    tall = [s for s in pennfudan if s.mask.shape[0] > s.mask.shape[1]]
    assert len(tall) > 0.95 * len(pennfudan)


def test_mpeg7(mpeg7_all: list[datasets.Silhouette]) -> None:
    non_human = [s for s in mpeg7_all if not s.is_human]
    children = [s for s in mpeg7_all if s.is_human]
    assert len(non_human) == 1380 and len(children) == 20
    assert all(s.source.startswith("mpeg7:children-") for s in children)
    assert len({s.source.split(":")[1].rsplit("-", 1)[0] for s in non_human}) == 69
    assert [s.source for s in mpeg7_all] == sorted(s.source for s in mpeg7_all)
    _check(mpeg7_all[::7])


def test_mpeg7_default_leaves_children_out(data_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # decode nothing: only which files are asked for matters here
    monkeypatch.setattr(datasets, "_read_gray", lambda path: np.full((4, 4), 255, np.uint8))
    default = datasets.mpeg7_silhouettes(data_root)
    assert len(default) == 1380 and not any(s.is_human for s in default)
    assert not any("children" in s.source for s in default)


def test_mosd(mosd: list[datasets.Silhouette]) -> None:
    assert len(mosd) > 0
    assert not any(s.is_human for s in mosd)
    assert len({s.source.split("#")[0] for s in mosd}) == 18  # 20 scenes, 2 unorganized ones left out
    _check(mosd)


def test_silhouette_validation() -> None:
    with pytest.raises(ValueError, match="bool"):
        datasets.Silhouette(mask=np.ones((3, 3), np.uint8), is_human=True, source="x")
    with pytest.raises(ValueError, match="cut_sides"):
        datasets.Silhouette(
            mask=np.ones((3, 3), bool), is_human=True, source="x", cut_sides=frozenset({"up"})
        )


def test_person_boxes_json() -> None:
    doc = json.loads(datasets.PERSON_BOXES_PATH.read_text(encoding="utf-8"))
    assert doc["schema"] == 1 and doc["how"] and doc["date"]
    boxes = datasets.load_person_boxes()
    assert set(boxes) == {"pcl:person"} | {f"uva:{i:05d}" for i in range(8)}
    assert len(boxes["uva:00000"]) == 2  # the second, partly visible person far behind on the left
    for name, people in boxes.items():
        for b in people:
            assert b.x1 < 640 and b.y1 < 480, name
            assert b.cut_sides <= SIDES, name


def test_scene_catalogue(scenes: list[datasets.DepthScene]) -> None:
    names = [s.name for s in scenes]
    assert len(names) == len(set(names))
    positives = [s for s in scenes if s.has_people]
    assert [s.name for s in positives] == ["pcl:person"] + [f"uva:{i:05d}" for i in range(8)]
    assert all(s.person_boxes for s in positives)
    negatives = [s for s in scenes if not s.has_people]
    assert all(not s.person_boxes for s in negatives)
    assert sum(n.startswith("mosd:") for n in names) == 18
    assert sum(n.startswith("pcl:grabber:") for n in names) == 3
    pcl = {"pcl:office1", "pcl:milk_cartoon_all_small_clorox", "pcl:region_growing_rgb_tutorial"}
    assert pcl <= set(names)
    assert {f"pcl:capture000{i}" for i in range(1, 6)} <= set(names)
    assert {"open3d:tum", "open3d:sun", "open3d:nyu"} <= set(names)
    redwood = [s for s in scenes if s.name.startswith("open3d:redwood:")]
    assert len(redwood) == 5 and all(s.synthetic for s in redwood)
    assert not any(s.synthetic for s in scenes if s not in redwood)
    assert not any(s.shippable for s in scenes if s.name.startswith("uva:"))
    assert all(s.licence for s in scenes)


def test_positive_masks(scenes: list[datasets.DepthScene]) -> None:
    for scene in (s for s in scenes if s.has_people):
        frame = scene.load()
        assert isinstance(frame, Frame) and frame.frame_id == scene.name
        for box in scene.person_boxes:
            mask = box.mask(frame.depth)
            n = int(mask.sum())
            assert n == box.pixels, scene.name  # the count recorded when annotating
            assert 1000 <= n <= 0.5 * mask.size, (scene.name, box)
            # the box is tight around the mask (except the 00000 hair hole, kept above it)
            ys, xs = np.nonzero(mask)
            assert (xs.min(), xs.max(), ys.max()) == (box.x0, box.x1, box.y1), scene.name
            # a person is one body at one distance: the range is at most 0.6 m deep
            assert box.z_max_mm - box.z_min_mm <= 600
        if len(scene.person_boxes) > 1:
            a, b = (p.mask(frame.depth) for p in scene.person_boxes[:2])
            assert not (a & b).any(), scene.name


def test_negative_scenes_load(scenes: list[datasets.DepthScene]) -> None:
    for scene in (s for s in scenes if not s.has_people):
        frame = scene.load()
        assert isinstance(frame, Frame), scene.name
        assert frame.shape == (480, 640), scene.name
        valid = frame.depth[frame.depth > 0]
        assert valid.size > 0.5 * frame.depth.size, scene.name
        # plausible indoor depths in millimetres (catches metres/disparity/bit-order mix-ups)
        assert 300 < np.median(valid) < 6000, scene.name
        if scene.name == "open3d:nyu":
            assert frame.color is None  # raw NYU depth is not registered to its colour


# --------------------------------------------------------------------------------------------
# uc3m, skeltrack and the labelled scenes
# --------------------------------------------------------------------------------------------

BREAST = 22
TWO_PEOPLE = {"skeltrack:1399145206", "skeltrack:82823944"}


def test_uc3m_skeltrack_boxes_json() -> None:
    doc = json.loads(datasets.UC3M_SKELTRACK_BOXES_PATH.read_text(encoding="utf-8"))
    assert doc["schema"] == 1 and doc["how"] and doc["date"] and doc["annotator"] and doc["checks"]
    boxes = datasets.load_person_boxes(datasets.UC3M_SKELTRACK_BOXES_PATH)
    breast = [n for n in boxes if n.startswith("uc3m:breast/")]
    skeltrack = [n for n in boxes if n.startswith("skeltrack:")]
    assert len(breast) == BREAST and len(skeltrack) == 12
    assert set(boxes) == {"uc3m:depth/inside1", *breast, *skeltrack}
    for name, people in boxes.items():
        assert len(people) == (2 if name in TWO_PEOPLE else 1), name
        for b in people:
            assert b.x1 < 640 and b.y1 < 480 and b.pixels > 0 and b.note, name
            assert b.cut_sides <= SIDES, name
            assert b.z_max_mm - b.z_min_mm <= 800, name  # one body at one distance
    # the two people of a skeltrack frame are told apart by depth alone: disjoint ranges
    for name in TWO_PEOPLE:
        near, far = boxes[name]
        assert near.z_max_mm < far.z_min_mm, name


def test_load_labelled_boxes_merges_both_files(tmp_path: Path) -> None:
    merged = datasets.load_labelled_boxes()
    old = datasets.load_person_boxes()
    new = datasets.load_person_boxes(datasets.UC3M_SKELTRACK_BOXES_PATH)
    assert merged == {**old, **new} and len(merged) == len(old) + len(new)
    with pytest.raises(ValueError, match="annotated twice"):
        datasets.load_labelled_boxes((datasets.PERSON_BOXES_PATH, datasets.PERSON_BOXES_PATH))


@pytest.mark.parametrize(
    ("name", "group"),
    [
        ("uva:00003", "uva"),
        ("skeltrack:82823944", "skeltrack"),
        ("uc3m:breast/2013-10-05_15-46-03-286", "uc3m:breast"),
        ("uc3m:depth/alberto2", "uc3m:depth/alberto"),
        ("uc3m:depth/david_arnaud3", "uc3m:depth/david_arnaud"),
        ("uc3m:depth/juggling1", "uc3m:depth/juggling"),
        ("uc3m:depth/inside1", "uc3m:depth/juggling"),
        ("uc3m:depth/empty_lab2", "uc3m:depth/empty_lab"),
        ("pcl:grabber:frame_20121214T142255.814212", "pcl:grabber"),
        ("pcl:capture0004", "pcl:capture"),
        ("pcl:person", "pcl:person"),
        ("mosd:test/test8", "mosd:test/test8"),
        ("open3d:tum", "open3d:tum"),
    ],
)
def test_scene_group(name: str, group: str) -> None:
    assert datasets.scene_group(name) == group


def test_scene_persons_and_default_group() -> None:
    depth = np.zeros((6, 8), np.uint16)
    depth[1:4, 1:3] = 1000  # the data's own mask's person
    depth[2:5, 5:7] = 2000  # our box's person
    nite = np.zeros(depth.shape, bool)
    nite[1:4, 1:3] = True
    box = datasets.PersonBox(4, 0, 7, 5, 1500, 2500, note="ours")
    scene = datasets.DepthScene(
        name="x:1", loader=lambda: None, has_people=True, person_boxes=(box,), person_masks=lambda: [nite]
    )
    assert scene.group == "x:1"  # the scene is its own group unless told otherwise
    persons = scene.persons(depth)
    assert [p.source for p in persons] == ["nite", "box"] and persons[1].note == "ours"
    assert (persons[0].mask == nite).all()
    assert persons[1].mask.sum() == 6 and persons[1].mask[2:5, 5:7].all()
    with pytest.raises(ValueError, match="shape"):
        scene.persons(np.zeros((3, 3), np.uint16))


def test_uc3m_scenes(data_root: Path) -> None:
    scenes = datasets.uc3m_scenes(data_root)
    assert len(scenes) == 35
    assert sum(s.name.startswith("uc3m:breast/") for s in scenes) == BREAST
    assert {s.name for s in scenes if not s.has_people} == {"uc3m:depth/empty_lab", "uc3m:depth/empty_lab2"}
    # without our boxes, inside1 (empty NiTE mask) has nobody labelled
    raw = {s.name: s for s in datasets.uc3m_scenes(data_root, boxes={})}
    assert not raw["uc3m:depth/inside1"].has_people and not raw["uc3m:depth/inside1"].person_boxes
    for scene in scenes:
        frame = scene.load()
        assert frame.frame_id == scene.name and frame.shape == (480, 640), scene.name
        assert frame.depth.dtype == np.uint16, scene.name
        assert frame.intrinsics == datasets.KINECT_V1, scene.name
        if scene.name == "uc3m:depth/empty_lab2":
            assert frame.color is None  # depth only
        else:
            assert frame.color is not None and frame.color.shape == (480, 640, 3), scene.name
            assert frame.color.dtype == np.uint8
        valid = frame.depth[frame.depth > 0]
        # millimetres of a room (the 8-bit quantisation decoded with alpha, beta)
        assert 0.5 * frame.depth.size < valid.size and 1500 < np.median(valid) < 6000, scene.name
        for k, mask in enumerate(scene.person_masks() if scene.person_masks else []):
            # the MANIFEST: people at 1.8-3.1 m
            assert 1700 < np.median(frame.depth[mask]) < 3200, (scene.name, k)


def test_skeltrack_scenes(data_root: Path) -> None:
    scenes = datasets.skeltrack_scenes(data_root)
    assert len(scenes) == 12 and all(s.has_people for s in scenes)
    assert {s.name for s in scenes if len(s.person_boxes) == 2} == TWO_PEOPLE
    for scene in scenes:
        frame = scene.load()
        assert frame.depth.dtype == np.uint16 and frame.shape == (480, 640) and frame.color is None
        valid = frame.depth[frame.depth > 0]
        assert 0.15 < valid.size / frame.depth.size < 0.4, scene.name  # background cut away
        assert 700 <= valid.min() and valid.max() <= 2000, scene.name
        # every reading is a person's: the boxes cover all of them
        covered = np.zeros(frame.shape, bool)
        for p in scene.persons(frame.depth):
            covered |= p.mask
        assert (covered == (frame.depth > 0)).all(), scene.name


def test_labelled_scenes(
    data_root: Path, labelled: list[datasets.DepthScene], scenes: list[datasets.DepthScene]
) -> None:
    names = [s.name for s in labelled]
    assert len(names) == len(set(names)) == 46 + 35 + 12
    # depth_scenes, which training uses, is unchanged: the first 46, in order
    assert names[:46] == [s.name for s in scenes]
    assert not any(s.name.startswith(("uc3m:", "skeltrack:")) for s in scenes)
    assert all(s.group for s in labelled)
    assert len([s for s in labelled if s.has_people]) == 9 + 33 + 12
    typo = {"uc3m:depth/nobody": (datasets.PersonBox(0, 0, 1, 1, 1, 2),)}
    with pytest.raises(ValueError, match="not in the catalogue"):
        datasets.labelled_depth_scenes(data_root, boxes=typo)


def test_labelled_person_masks(labelled: list[datasets.DepthScene]) -> None:
    counts = {"box": 0, "nite": 0}
    for scene in (s for s in labelled if s.has_people and s.name.startswith(("uc3m:", "skeltrack:"))):
        frame = scene.load()
        persons = scene.persons(frame.depth)
        assert persons, scene.name
        union = np.zeros(frame.shape, bool)
        for k, p in enumerate(persons):
            assert p.mask.shape == frame.shape and p.mask.dtype == np.bool_, (scene.name, k)
            n = int(p.mask.sum())
            assert n >= 1000, (scene.name, k, n)
            assert (frame.depth[p.mask] > 0).all(), (scene.name, k)  # only pixels with depth
            assert not (union & p.mask).any(), (scene.name, k)  # one pixel, one person
            union |= p.mask
            counts[p.source] += 1
        for box in scene.person_boxes:
            mask = box.mask(frame.depth)
            assert int(mask.sum()) == box.pixels, scene.name  # the count recorded when annotating
            ys, xs = np.nonzero(mask)
            assert (xs.min(), ys.min(), xs.max(), ys.max()) == box.box, scene.name  # tight box
    # NiTE: 22 breast + alberto 2, alvaro 2, david_arnaud 3 x 2, juggling 3; ours: 22 + 1 + 14
    assert counts == {"nite": 35, "box": 37}


def test_labelled_groups(labelled: list[datasets.DepthScene]) -> None:
    from service.training import _folds

    group = {s.name: s.group for s in labelled}

    def members(prefix: str) -> set[str]:
        return {group[n] for n in group if n.startswith(prefix)}

    # the recurring people: every frame of one person in one group
    assert members("uc3m:breast/") == {"uc3m:breast"}
    assert members("uva:") == {"uva"} and members("skeltrack:") == {"skeltrack"}
    for person in ("alberto", "alvaro", "david_arnaud", "juggling"):
        assert len(members(f"uc3m:depth/{person}")) == 1, person
    assert group["uc3m:depth/inside1"] == group["uc3m:depth/juggling1"]
    assert group["uc3m:depth/alberto1"] != group["uc3m:depth/alvaro1"]
    assert len(members("uc3m:")) == 6  # breast, alberto, alvaro, david_arnaud, juggling, empty_lab
    # ... so a grouped split never puts one person in two folds
    names = list(group)
    folds = dict(zip(names, _folds([group[n] for n in names], 5, 0), strict=True))
    for prefix in ("uc3m:breast/", "uva:", "skeltrack:", "uc3m:depth/david_arnaud"):
        assert len({folds[n] for n in names if n.startswith(prefix)}) == 1, prefix
