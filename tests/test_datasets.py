"""The data catalogue (service.datasets) against the real shared data.

Silhouette loading takes about 0.6 s (Penn-Fudan), 2.5 s (MPEG-7) and 0.4 s (mOSD), so each
set is loaded once per module; scenes load in under 0.1 s each.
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
