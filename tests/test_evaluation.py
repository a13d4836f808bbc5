"""Evaluation: IoU matching, the paper's four metrics (§6.2), stage attribution, the
data set layout round trip and bad input.  The baselines (HOG+SVM, PCL) are optional installs and
are not run here."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from service import cli as fcm_cli
from service.core.frame import Frame, Intrinsics
from service.core.io import frame_from_files, frame_from_pcd
from service.core.loading import load_detector
from service.datasets import load_person_boxes
from service.evaluation.build import check_outside_repo
from service.evaluation.layout import (
    DatasetError,
    FrameRecord,
    read_rgbd_dataset,
    write_rgbd_dataset,
    write_silhouette_set,
)
from service.evaluation.metrics import (
    attribute_person,
    box_iou,
    box_iou_matrix,
    greedy_match,
    human_curve,
    mask_iou,
    paper_metrics,
    target_curve,
)
from service.evaluation.run import NO_COLOUR_WITH_PEOPLE, evaluate_frame

FIXTURES = Path(__file__).parent / "fixtures"
REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------------------------
# IoU and matching
# --------------------------------------------------------------------------------------------


def test_box_iou_inclusive_pixels():
    assert box_iou((0, 0, 9, 9), (0, 0, 9, 9)) == 1.0
    # 10x10 and 10x10 sharing a 5x10 strip: 50 / 150
    assert box_iou((0, 0, 9, 9), (5, 0, 14, 9)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 9, 9), (10, 0, 19, 9)) == 0.0
    assert box_iou_matrix(np.zeros((0, 4)), np.array([[0, 0, 1, 1]])).shape == (0, 1)


def test_mask_iou():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    a[:2] = True
    b[1:3] = True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    assert mask_iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 0.0
    with pytest.raises(ValueError, match="shape"):
        mask_iou(a, np.zeros((3, 3), bool))


def test_greedy_match_is_one_to_one_by_descending_iou():
    iou = np.array(
        [
            [0.9, 0.6, 0.0],
            [0.8, 0.7, 0.0],
            [0.0, 0.0, 0.4],  # below 0.5: never a pair
        ]
    )
    # greedy takes (0, 0) = 0.9 first, so row 1 gets column 1 (0.7), not its best column 0
    assert greedy_match(iou) == [(0, 0, 0.9), (1, 1, 0.7)]
    assert greedy_match(np.array([[0.5]])) == [(0, 0, 0.5)]  # IoU >= 0.5 counts
    assert greedy_match(np.zeros((0, 3))) == []


# --------------------------------------------------------------------------------------------
# the four metrics
# --------------------------------------------------------------------------------------------


def test_paper_metrics_on_a_hand_made_case():
    #               domain: 0  1  2  3  4  5  6  7  8  9
    is_human = np.array([1, 1, 1, 0, 0, 0, 0, 0, 0, 0], bool)
    said_human = np.array([1, 0, 1, 0, 0, 1, 0, 0, 0, 0], bool)
    is_target = np.array([1, 1, 0, 0, 0, 0, 0, 0, 0, 0], bool)
    # domain 1 "said target" is ignored: the target detector only runs on domains judged human
    said_target = np.array([1, 1, 0, 0, 0, 1, 0, 0, 0, 0], bool)
    m = paper_metrics(is_human, said_human, is_target, said_target, np.ones(10, bool))
    assert (m.n_domains, m.n_human, m.n_non_human, m.n_target) == (10, 3, 7, 2)
    assert m.accuracy == pytest.approx(8 / 10)
    assert m.true_human == pytest.approx(2 / 3)
    assert m.true_non_human == pytest.approx(6 / 7)
    assert m.true_specific_person == pytest.approx(1 / 2)
    assert m.target_note == ""


def test_true_specific_person_is_not_made_up_without_colour():
    is_human = np.array([1, 0], bool)
    m = paper_metrics(
        is_human, is_human, np.array([1, 0], bool), None, None, target_note=NO_COLOUR_WITH_PEOPLE
    )
    assert m.true_specific_person is None
    assert m.target_note == NO_COLOUR_WITH_PEOPLE
    with pytest.raises(ValueError, match="target domain must be a human"):
        paper_metrics(np.array([0], bool), np.array([0], bool), np.array([1], bool))


def test_curves():
    membership = np.array([0.9, 0.6, 0.2, 0.1])
    is_human = np.array([1, 1, 0, 0], bool)
    curve = {round(r["threshold"], 2): r for r in human_curve(membership, is_human)}
    assert curve[0.5]["accuracy"] == 1.0
    assert curve[0.0]["accuracy"] == 0.5 and curve[0.0]["true_human"] == 1.0
    assert curve[0.7]["true_human"] == 0.5
    # Fig. 8(b): target = judged human and target membership >= t
    rows = target_curve(np.array([0.8, np.nan, 0.3]), np.array([1, 0, 1], bool), np.array([1, 0, 0], bool))
    at = {round(r["threshold"], 2): r for r in rows}
    assert at[0.5]["accuracy"] == 1.0 and at[0.5]["true_specific_person"] == 1.0
    assert at[0.2]["accuracy"] == pytest.approx(2 / 3)


# --------------------------------------------------------------------------------------------
# stage attribution
# --------------------------------------------------------------------------------------------


def _attr(overlap, person, domains, gated, human, matched=None):
    return attribute_person(
        np.array(overlap), person, np.array(domains), np.array(gated, bool), np.array(human, bool), matched
    )


def test_attribution_by_hand():
    # detected / rejected: matched to a gated domain
    assert _attr([100, 0], 100, [110, 50], [1, 1], [1, 0], matched=0).stage == "detected"
    assert _attr([100, 0], 100, [110, 50], [1, 1], [0, 0], matched=0).stage == "classifier rejected"
    # gating: a domain with IoU 100/110 exists but is not gated
    assert _attr([100, 0], 100, [110, 50], [0, 1], [0, 0]).stage == "gating dropped"
    # merged: 90 % of the person in a domain four times its size (IoU 0.22)
    merged = _attr([90, 10], 100, [400, 50], [1, 1], [0, 0])
    assert merged.stage == "segmentation merged" and merged.share == pytest.approx(0.9)
    # split: three domains of a third each
    split = _attr([34, 33, 33], 100, [34, 33, 33], [0, 0, 0], [0, 0, 0])
    assert split.stage == "segmentation split" and split.pieces == 3


def _synthetic_frame() -> tuple[Frame, dict[str, np.ndarray]]:
    """Flat boards on an empty background (fx = fy = 525), and a 'person' mask for each stage."""
    depth = np.zeros((480, 640), np.uint16)
    masks = {name: np.zeros(depth.shape, bool) for name in ("rejected", "merged", "split", "gating")}
    # a 1 m x 1 m square board at 2 m: gated, a square is not a person's outline
    depth[100:362, 20:282] = 2000
    masks["rejected"][100:362, 20:282] = True
    # a 1.2 m x 1.5 m wall at 3 m; the 'person' is its left third
    depth[100:362, 350:560] = 3000
    masks["merged"][100:362, 350:420] = True
    # three strips 100 mm apart in depth: three domains, a third of the person each
    for n, z in enumerate((1500, 1600, 1700)):
        depth[400:470, 20 + 30 * n : 50 + 30 * n] = z
    masks["split"][400:470, 20:110] = True
    # a 0.1 m object at 1 m: its own domain, too small for the gate
    depth[400:452, 600:630] = 1000
    masks["gating"][400:452, 600:630] = True
    return Frame(depth=depth, intrinsics=Intrinsics(525.0, 525.0, 320.0, 240.0), frame_id="synthetic"), masks


def test_stage_attribution_on_a_synthetic_frame():
    frame, masks = _synthetic_frame()
    result = evaluate_frame(load_detector(mode="paper"), frame, list(masks.values()))
    stages = {name: p.stage for name, p in zip(masks, result.persons, strict=True)}
    assert stages == {
        "rejected": "classifier rejected",
        "merged": "segmentation merged",
        "split": "segmentation split",
        "gating": "gating dropped",
    }
    # the square board is the human domain (it matches a labelled person) and was rejected
    truth = [d for d in result.domains if d.truth_human]
    assert len(truth) == 1 and not truth[0].is_human


def test_gating_misses_say_which_rule_or_check():
    frame, masks = _synthetic_frame()
    result = evaluate_frame(
        load_detector(mode="default"), frame, list(masks.values()), partial=[False, False, False, True]
    )
    reasons = {name: (p.stage, p.reason) for name, p in zip(masks, result.persons, strict=True)}
    # the default's person checks set the square board aside: a flat top is no head
    assert reasons["rejected"] == ("gating dropped", "no head")
    assert reasons["gating"] == ("gating dropped", "too short, too narrow")
    assert result.persons[3].partial and not result.persons[0].partial


# --------------------------------------------------------------------------------------------
# the layout round trip
# --------------------------------------------------------------------------------------------


def _tiny_dataset(out: Path) -> Path:
    person = frame_from_pcd(FIXTURES / "person.pcd", frame_id="person")
    (box,) = load_person_boxes()["pcl:person"]
    office = frame_from_files(
        FIXTURES / "office1_depth_mm.png",
        FIXTURES / "office1_rgb.png",
        intrinsics=Intrinsics(525.0, 525.0, 320.0, 240.0),
        frame_id="office1",
    )
    records = [
        FrameRecord("fixture:person", person, [box.mask(person.depth)], [False], [box.note], group="people"),
        FrameRecord("fixture:office1", office, group="negatives"),
    ]
    return write_rgbd_dataset(out, records, name="tiny")


def test_round_trip_build_and_evaluate(tmp_path, capsys):
    index = _tiny_dataset(tmp_path / "set")
    dataset = read_rgbd_dataset(index.parent)
    assert [f.id for f in dataset.frames] == ["fixture:person", "fixture:office1"]
    frame, masks = dataset.frames[0].load()
    assert frame.color is None and len(masks) == 1 and masks[0].shape == frame.shape
    assert dataset.frames[1].load()[0].color is not None

    out = tmp_path / "results"
    code = fcm_cli.main(["evaluate", str(index.parent), "--out", str(out), "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "true non-human" in printed and NO_COLOUR_WITH_PEOPLE in printed
    for name in (
        "metrics.json",
        "frames.csv",
        "persons.csv",
        "domains.csv",
        "human_curve.csv",
        "human_curve.png",
        "target_curve.csv",
        "target_curve.png",
    ):
        assert (out / name).is_file(), name
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["metrics"]["true_specific_person"] is None
    assert doc["persons"]["labelled"] == 1
    assert doc["persons"]["stages"]["detected"] == 1  # the fixture person is found
    with open(out / "frames.csv", newline="") as fp:
        frames = list(csv.DictReader(fp))
    assert [r["frame"] for r in frames] == ["fixture:person", "fixture:office1"]
    with open(out / "human_curve.csv", newline="") as fp:
        assert len(list(csv.DictReader(fp))) == 101
    assert cv2.imread(str(out / "human_curve.png")).shape == (480, 720, 3)


def test_silhouette_set_round_trip(tmp_path, capsys):
    rng = np.random.default_rng(0)
    items = []
    for n in range(12):
        mask = np.zeros((80, 60), bool)
        if n % 2:  # a 'person': head on shoulders
            mask[10:30, 22:38] = True
            mask[30:78, 8:52] = True
        else:  # a box of random size
            mask[10 : 30 + int(rng.integers(0, 40)), 10 : 20 + int(rng.integers(0, 30))] = True
        items.append((mask, bool(n % 2), f"synthetic#{n}", f"g{n}"))
    root = write_silhouette_set(tmp_path / "sil", items).parent
    out = tmp_path / "res"
    argv = ["evaluate", str(root), "--pipeline", "paper", "--out", str(out), "--no-progress"]
    assert fcm_cli.main(argv) == 0
    assert "n/a (silhouettes have no colour)" in capsys.readouterr().out
    assert (out / "human_curve.png").is_file() and (out / "silhouettes.csv").is_file()


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------


def test_missing_index_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match=r"no dataset\.json"):
        read_rgbd_dataset(tmp_path)
    assert fcm_cli.main(["evaluate", str(tmp_path), "--no-progress"]) == 2
    assert "dataset.json" in capsys.readouterr().err


def test_mask_of_the_wrong_shape_is_a_clear_error(tmp_path):
    root = _tiny_dataset(tmp_path / "set").parent
    doc = json.loads((root / "dataset.json").read_text())
    cv2.imwrite(str(root / doc["frames"][0]["persons"][0]["mask"]), np.zeros((10, 20), np.uint8))
    frame = read_rgbd_dataset(root).frames[0]
    with pytest.raises(DatasetError, match=r"shape \(10, 20\).*\(480, 640\)"):
        frame.load()


def test_index_naming_a_missing_file(tmp_path):
    root = _tiny_dataset(tmp_path / "set").parent
    doc = json.loads((root / "dataset.json").read_text())
    doc["frames"][1]["depth"] = "frames/nope.png"
    (root / "dataset.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="does not exist"):
        read_rgbd_dataset(root)


def test_builders_refuse_the_repository():
    with pytest.raises(ValueError, match="inside the repository"):
        check_outside_repo(REPO / "scratch" / "sets")


# --------------------------------------------------------------------------------------------
# real data
# --------------------------------------------------------------------------------------------


def _fake_scenes(root: Path) -> list:
    """Three hand-made scenes in the catalogue's shape: a NiTE-masked person plus one of our
    boxes, a box-only person and a negative, written as files under ``root``."""
    from service.datasets import DepthScene, PersonBox

    depth = np.zeros((48, 64), np.uint16)
    depth[5:40, 5:20] = 2000
    depth[10:30, 40:55] = 600
    nite = np.zeros(depth.shape, bool)
    nite[5:40, 5:20] = True
    frame = Frame(depth=depth, intrinsics=Intrinsics(50.0, 50.0, 32.0, 24.0), frame_id="")
    box = PersonBox(35, 0, 63, 47, 500, 700, note="seated")
    (root / "d").mkdir(parents=True, exist_ok=True)

    def scene(name: str, **kw) -> DepthScene:
        return DepthScene(
            name=name,
            loader=lambda: frame,
            path=root / "d" / f"{name.replace(':', '_')}.png",
            licence="test",
            **kw,
        )

    return [
        scene("uc3m:breast/a", has_people=True, person_boxes=(box,), person_masks=lambda: [nite], group="g1"),
        scene("skeltrack:b", has_people=True, person_boxes=(box,), group="g1"),
        scene("uc3m:depth/empty_lab", has_people=False, group="g2"),
    ]


def test_build_writes_groups_and_every_person(tmp_path, monkeypatch):
    from service.evaluation import build

    scenes = _fake_scenes(tmp_path / "data")
    monkeypatch.setattr(build, "labelled_depth_scenes", lambda root: scenes)
    index = build.build_rgbd_set(tmp_path / "data", tmp_path / "set", progress=False)
    dataset = read_rgbd_dataset(index.parent)
    by_id = {f.id: f for f in dataset.frames}
    assert list(by_id) == ["uc3m:breast/a", "skeltrack:b", "uc3m:depth/empty_lab"]
    assert [f.group for f in dataset.frames] == ["g1", "g1", "g2"]
    assert [f.extra["family"] for f in dataset.frames] == ["uc3m breast", "skeltrack", "uc3m depth"]
    assert [f.extra["in_shipped_training"] for f in dataset.frames] == [True, True, True]
    first = by_id["uc3m:breast/a"]
    assert first.extra["person_sources"] == ["nite", "box"]
    _, masks = first.load()
    assert [int(m.sum()) for m in masks] == [35 * 15, 20 * 15]  # the NiTE mask, then box ∩ range
    assert masks[0][5:40, 5:20].all() and masks[1][10:30, 40:55].all()
    assert len(by_id["skeltrack:b"].persons) == 1 and not by_id["uc3m:depth/empty_lab"].persons
    with pytest.raises(ValueError, match="inside the repository"):
        build.build_rgbd_set(tmp_path / "data", REPO / "scratch-set", progress=False)
    assert not (REPO / "scratch-set").exists()


@pytest.mark.shared_data
def test_real_rgbd_set(data_root, tmp_path):
    from service.datasets import labelled_depth_scenes
    from service.evaluation.build import build_rgbd_set
    from service.evaluation.run import NO_TARGET_LABELLED, evaluate_rgbd

    index = build_rgbd_set(data_root, tmp_path / "rgbd", progress=False)
    dataset = read_rgbd_dataset(index.parent)
    assert len(dataset) == 88  # 93 scenes without the 5 rendered Redwood frames
    frames = {f.id: f for f in dataset.frames}
    people = [f for f in dataset.frames if f.persons]
    assert len(people) == 54 and sum(len(f.persons) for f in people) == 84
    per_family = {}
    for f in people:
        per_family[f.extra["family"]] = per_family.get(f.extra["family"], 0) + len(f.persons)
    assert per_family == {"pcl": 1, "uva": 11, "uc3m breast": 44, "uc3m depth": 14, "skeltrack": 14}
    # the new frames, with their persons: NiTE masks plus ours
    assert frames["uc3m:depth/inside1"].extra["person_sources"] == ["box"]
    assert frames["uc3m:depth/david_arnaud1"].extra["person_sources"] == ["nite", "nite"]
    breast = [f for f in people if f.id.startswith("uc3m:breast/")]
    assert len(breast) == 22 and all(f.extra["person_sources"] == ["nite", "box"] for f in breast)
    assert {f.id for f in people if len(f.persons) == 2} >= {"skeltrack:1399145206", "skeltrack:82823944"}
    assert not frames["uc3m:depth/empty_lab"].persons and not frames["uc3m:depth/empty_lab2"].persons
    assert all(f.persons for f in dataset.frames if f.id.startswith("skeltrack:"))  # never negatives
    # the written masks are the catalogue's, and lie on valid depth
    scenes = {s.name: s for s in labelled_depth_scenes(data_root)}
    for frame_id in ("uc3m:depth/david_arnaud1", "uc3m:breast/2013-10-05_15-46-35-989", "skeltrack:82823944"):
        frame, masks = frames[frame_id].load()
        expected = scenes[frame_id].persons(frame.depth)
        assert len(masks) == len(expected)
        for written, person in zip(masks, expected, strict=True):
            assert (written == person.mask).all() and (frame.depth[written] > 0).all(), frame_id
    # groups: recurring people share one
    assert {f.group for f in dataset.frames if f.id.startswith("uc3m:breast/")} == {"uc3m:breast"}
    assert {f.group for f in dataset.frames if f.id.startswith("uva:")} == {"uva"}
    assert frames["uc3m:depth/inside1"].group == frames["uc3m:depth/juggling2"].group
    # only the frames the shipped models were trained on are flagged in-sample
    trained = {f.id for f in dataset.frames if f.extra["in_shipped_training"]}
    assert len(trained) == 88
    # the uc3m frames have colour, but no target is labelled: the target metric stays n/a
    assert all(f.color is not None for f in breast)
    evaluation = evaluate_rgbd(dataset, load_detector(mode="default"), progress=False)
    m = evaluation.metrics()
    assert m.true_specific_person is None and m.target_note == NO_TARGET_LABELLED
    assert sum(evaluation.stage_counts().values()) == 59  # 84 labelled, 25 of them partial
    assert m.n_human == sum(1 for p in evaluation.required_persons if p.domain is not None)
    assert any("88 of 88 frames" in n for n in evaluation.notes)
