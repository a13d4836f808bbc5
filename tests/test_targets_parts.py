"""The ``parts`` target method: body-part features, the nearest-prototype rule, its model files,
its results, and (on the shared data) one person found across frames and nobody else."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from service.core.colour import (
    PART_FEATURES,
    build_part_table,
    fuzzy_colour_histogram,
    part_features,
    part_labels,
    pixels_part_features,
    srgb_to_lab,
)
from service.core.config import DetectorConfig
from service.core.detector import Detector, colour_lut
from service.core.loading import load_detector
from service.core.models import ModelError, load_model, save_model
from service.core.results import detection_to_dict
from service.targets import EnrolmentError, Example, TargetRegistry, enrol, train_parts, train_target

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def table() -> np.ndarray:
    return build_part_table(lut=colour_lut(2.0))


def test_part_features_keep_the_papers_histogram_per_part(table: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (60, 40, 3), dtype=np.uint8)
    mask = rng.random((60, 40)) < 0.8
    fraction = np.linspace(1.0, 0.0, 60)[:, None] * np.ones((1, 40))
    labels = part_labels(fraction, mask, (0.5, 0.85))
    assert set(np.unique(labels)) == {0, 1, 2} and not labels[~mask].any()
    features = part_features(image, (0, 0, 39, 59), labels, table)
    assert features.shape == (2 * PART_FEATURES,)
    lut = colour_lut(2.0)
    for part in (1, 2):
        chunk = features[(part - 1) * PART_FEATURES : part * PART_FEATURES]
        paper = fuzzy_colour_histogram(image[labels == part], lut=lut)
        np.testing.assert_allclose(chunk[:13], paper, atol=1e-6)
        lab = srgb_to_lab(image[labels == part]).mean(axis=0) * 3.0 / 100.0
        np.testing.assert_allclose(chunk[13:], lab, atol=0.02)  # cell centres, 64 levels
    # the same from loose pixels with their height fractions
    np.testing.assert_allclose(
        pixels_part_features(image[mask], fraction[mask], table, (0.5, 0.85)), features, atol=1e-9
    )


def test_a_part_cut_by_the_view_takes_the_whole_person(table: np.ndarray) -> None:
    image = np.full((10, 4, 3), 200, np.uint8)
    labels = np.ones((10, 4), np.uint8)  # no lower body in view
    features = part_features(image, (0, 0, 3, 9), labels, table)
    np.testing.assert_allclose(features[:PART_FEATURES], features[PART_FEATURES:])


def _parts_model(threshold: float = 0.65, seen: int = 0):
    rng = np.random.default_rng(1)
    pos = rng.random((3, 32))
    neg = rng.random((20, 32)) + 0.5
    return train_parts(pos, neg, name="p", threshold=threshold, seen=seen), pos, neg


def test_nearest_rule_is_eq8_between_the_nearest_prototypes() -> None:
    model, pos, neg = _parts_model()
    x = np.random.default_rng(2).random((5, 32))
    d_t = np.sqrt(((x[:, None] - pos[None]) ** 2).sum(-1)).min(1)
    d_o = np.sqrt(((x[:, None] - neg[None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(model.membership(x), 1 / (1 + (d_t / d_o) ** 2))
    whole, parts = model.memberships(x)
    np.testing.assert_allclose(whole, model.membership(x))
    assert parts.shape == (5, 2) and model.part_names == ("upper", "lower")
    np.testing.assert_allclose(model.membership(pos), 1.0)
    np.testing.assert_allclose(model.membership(neg), 0.0)


def test_threshold_is_raised_above_the_other_people_seen() -> None:
    _, pos, neg = _parts_model()
    close = np.vstack([pos[0] + 0.01, neg])  # someone dressed like the target, seen beside them
    raised = train_parts(pos, close, name="p", seen=1)
    assert raised.threshold > 0.65 and raised.threshold <= 0.9
    assert raised.provenance["training"]["seen_others_max_membership"] > 0.6
    assert train_parts(pos, neg, name="p", seen=0).threshold == 0.65


def test_model_files_versions(tmp_path: Path) -> None:
    model, _, _ = _parts_model()
    save_model(model, tmp_path / "p.json")
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["version"] == 2 and doc["rule"] == "nearest" and doc["feature"]["kind"] == "fuzzy-colour-parts"
    loaded = load_model(tmp_path / "p.json")
    np.testing.assert_allclose(loaded.membership(model.centres), model.membership(model.centres), atol=1e-9)
    paper = train_target(np.full((1, 13), 1 / 13), np.eye(13)[:3], name="q")
    save_model(paper, tmp_path / "q.json")
    doc = json.loads((tmp_path / "q.json").read_text())
    assert doc["version"] == 1 and "rule" not in doc  # the paper's profiles are written as before
    doc["rule"] = "nearest"
    (tmp_path / "q.json").write_text(json.dumps(doc))
    with pytest.raises(ModelError, match="needs version 2"):
        load_model(tmp_path / "q.json")


def test_paper_config_enrols_the_papers_method() -> None:
    assert DetectorConfig.paper().target_method == "paper" and DetectorConfig().target_method == "parts"
    with pytest.raises(ValueError, match="target_method"):
        DetectorConfig(target_method="other")  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# real frames: uc3m_people_rgbd
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def uc3m(data_root: Path) -> dict[str, object]:
    from service.datasets import uc3m_scenes

    return {s.name: s for s in uc3m_scenes(data_root)}


@pytest.fixture(scope="module")
def detector() -> Detector:
    return load_detector(REPO / "models")


WOMAN = ("15-46-05-027", "15-46-24-254", "15-46-29-673")  # front, back, front


@pytest.mark.shared_data
def test_the_woman_is_found_in_her_other_frames_and_nobody_else(
    uc3m: dict, detector: Detector, tmp_path: Path
) -> None:
    registry = TargetRegistry.create(detector, state_dir=tmp_path)
    examples = []
    for stamp in WOMAN:
        scene = uc3m[f"uc3m:breast/2013-10-05_{stamp}"]
        frame = scene.load()
        examples.append(Example(frame, scene.persons(frame.depth)[0].mask))
    paper = enrol(detector, "her_paper", examples, generic=registry.generic, method="paper")
    result = registry.enrol("her", examples)
    assert result.model.rule == "nearest" and paper.model.rule == "fcm"
    both = result.detector.with_targets({"her": result.model, "her_paper": paper.model})
    found = 0
    for name in ("15-46-13-769", "15-46-35-989", "15-46-40-027", "15-46-45-998"):
        detection = both.detect(uc3m[f"uc3m:breast/2013-10-05_{name}"].load())
        found += any(d.targets["her"].is_target for d in detection.humans)
    assert found == 4
    for name in ("alberto1", "alvaro1", "david_arnaud2", "juggling1"):
        detection = both.detect(uc3m[f"uc3m:depth/{name}"].load())
        baseline = detector.detect(uc3m[f"uc3m:depth/{name}"].load())
        # the people stage is untouched by the targets
        assert [(d.box, d.human, d.is_human) for d in detection.domains] == [
            (d.box, d.human, d.is_human) for d in baseline.domains
        ]
        for domain in detection.humans:
            assert not domain.targets["her"].is_target
            assert set(domain.targets["her"].parts) == {"upper", "lower"}
            assert domain.targets["her_paper"].parts == {}
        out = detection_to_dict(detection)["domains"][0]["targets"]["her"]
        assert set(out["parts"]["upper"]) == {"membership", "matched"}


@pytest.mark.shared_data
def test_unknown_method_is_refused(uc3m: dict, detector: Detector) -> None:
    scene = uc3m["uc3m:depth/alberto1"]
    frame = scene.load()
    with pytest.raises(EnrolmentError, match="method"):
        enrol(detector, "x", [Example(frame, scene.persons(frame.depth)[0].mask)], method="nope")  # type: ignore[arg-type]
