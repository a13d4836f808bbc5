"""The detector on real frames, its results, its model files and its bad-input errors."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from service.core.config import DetectorConfig
from service.core.detector import Detector, segment_frame
from service.core.frame import FloorPlane, Frame, FrameError, Intrinsics
from service.core.io import frame_from_files, frame_from_pcd
from service.core.loading import default_models_dir, load_detector, shape_model_path
from service.core.models import ClassifierModel, ModelError, load_model, save_model
from service.core.results import detection_to_dict

FIXTURES = Path(__file__).parent / "fixtures"
OFFICE_INTRINSICS = Intrinsics(525.0, 525.0, 320.0, 240.0)


@pytest.fixture(scope="module")
def detector() -> Detector:
    return load_detector()


@pytest.fixture(scope="module")
def person_frame() -> Frame:
    return frame_from_pcd(FIXTURES / "person.pcd", frame_id="person.pcd")


def office_frame() -> Frame:
    return frame_from_files(
        FIXTURES / "office1_depth_mm.png", FIXTURES / "office1_rgb.png", intrinsics=OFFICE_INTRINSICS
    )


def test_person_pcd_gives_one_domain_called_human(detector: Detector, person_frame: Frame) -> None:
    detection = detector.detect(person_frame)
    humans = detection.humans
    assert len(humans) == 1
    person = humans[0]
    # PCL's person stands about 0.7-1 m away, right of centre: the domain is that person.
    assert 0.6 < person.centroid_m[2] < 1.1
    assert person.box[0] >= 100 and person.box[2] <= 380
    assert person.human >= detector.human_threshold
    assert person.target is None and person.is_target is None  # no colour, no target model


def test_real_negative_frame_gives_no_human(detector: Detector) -> None:
    frame = office_frame()
    detection = detector.detect(frame)
    assert detection.humans == ()
    # doors, cupboards and clutter pass the size gate, and the person checks set them aside
    seg = segment_frame(frame, detector.config)
    assert len(seg.set_aside) >= 5 and set(seg.set_aside.values()) <= {"not solid", "floating", "no head"}
    assert len(segment_frame(frame, DetectorConfig.paper()).gated) >= 5  # the paper's gate alone


def test_result_fields_and_json(detector: Detector, person_frame: Frame) -> None:
    detection = detector.detect(person_frame)
    data = json.loads(json.dumps(detection_to_dict(detection)))
    assert set(data) == {"frame_id", "floor", "domains", "timings"}
    assert data["frame_id"] == "person.pcd"
    # a close upper body: no floor in view, so none removed (heights along -y)
    assert data["floor"] == {"plane": None, "source": "none"}
    stages = {"floor_ms", "labelling_ms", "candidates_ms", "gating_ms", "descriptors_ms", "shape_fcm_ms"}
    assert stages <= set(data["timings"])
    assert data["timings"]["total_ms"] == pytest.approx(
        sum(v for k, v in data["timings"].items() if k != "total_ms"), abs=1e-3
    )
    for domain in data["domains"]:
        assert set(domain) == {
            "id",
            "bbox",
            "contour",
            "centroid_m",
            "height_m",
            "width_m",
            "pixel_count",
            "human",
            "is_human",
            "target",
            "is_target",
            "target_name",
            "targets",
        }
        x0, y0, x1, y1 = domain["bbox"]
        contour = np.array(domain["contour"])
        assert contour.shape[1] == 2
        assert contour[:, 0].min() == x0 and contour[:, 0].max() == x1
        assert contour[:, 1].min() == y0 and contour[:, 1].max() == y1
        assert 0.0 <= domain["human"] <= 1.0
        assert domain["is_human"] == (domain["human"] >= detector.human_threshold)


def box_on_floor() -> tuple[np.ndarray, np.ndarray, Intrinsics]:
    """Depth of a floor 0.74 m below a level camera and of a 1.7 m x 0.5 m box standing on it
    2.5 m away, and the box's pixel mask."""
    height, width = 240, 320
    intrinsics = Intrinsics(250.0, 250.0, 160.0, 120.0)
    v, u = np.mgrid[:height, :width].astype(np.float64)
    ray_y = (v - intrinsics.cy) / intrinsics.fy
    with np.errstate(divide="ignore"):
        floor_z = np.where(ray_y > 0.01, 740.0 / ray_y, 0.0)
    depth = np.where((floor_z > 0) & (floor_z < 6000), floor_z, 0.0)
    ray_x = (u - intrinsics.cx) / intrinsics.fx
    box = (np.abs(ray_x * 2500) < 250) & (ray_y * 2500 > -960) & (ray_y * 2500 < 740)
    box &= (depth == 0) | (depth > 2500)
    return np.where(box, 2500.0, depth).astype(np.uint16), box, intrinsics


# The box of box_on_floor() is person-sized but has no head: the person checks are off here.
NO_CHECKS = DetectorConfig().with_changes(check_head=False, check_solidity=None, check_support_m=None)


def test_floor_removal_drops_the_floor() -> None:
    depth, _, intrinsics = box_on_floor()
    shape = load_model(shape_model_path(default_models_dir(), "default"))
    detector = Detector(shape, config=NO_CHECKS)
    given = detector.detect(
        Frame(depth=depth, intrinsics=intrinsics, floor=FloorPlane.from_sensor_pose(0.74))
    )
    assert len(given.domains) == 1
    # The bottom floor_tolerance_mm (50 mm) of the box goes with the floor.
    assert given.domains[0].height_m == pytest.approx(1.65, abs=0.03)
    assert given.domains[0].width_m == pytest.approx(0.5, abs=0.05)
    # With no floor given, the floor is fitted in the frame: the same box.
    fitted = detector.detect(Frame(depth=depth, intrinsics=intrinsics))
    assert [d.box for d in fitted.domains] == [d.box for d in given.domains]
    # Without a floor at all (no fit) the box and the floor form one domain far wider.
    unfitted = Detector(shape, config=NO_CHECKS.with_changes(fit_floor=False))
    assert all(
        abs(d.height_m - 1.7) > 0.05
        for d in unfitted.detect(Frame(depth=depth, intrinsics=intrinsics)).domains
    )


def test_target_membership_only_for_humans_with_colour() -> None:
    from service.core.colour import fuzzy_colour_histogram
    from service.core.models import TARGET_FORMAT, colour_feature_spec

    depth, box, intrinsics = box_on_floor()
    color = np.zeros((*depth.shape, 3), np.uint8)
    color[box] = (200, 30, 30)  # a red box
    red = fuzzy_colour_histogram(np.array([[200, 30, 30]], np.uint8))
    blue = fuzzy_colour_histogram(np.array([[30, 30, 200]], np.uint8))
    config = NO_CHECKS
    target = ClassifierModel(
        format=TARGET_FORMAT,
        name="red",
        feature=colour_feature_spec(config),
        fuzziness=2.0,
        threshold=0.65,
        classes=("target", "other"),
        cluster_classes=np.array([0, 1]),
        centres=np.vstack([red, blue]),
    )
    shape = load_model(shape_model_path(default_models_dir(), "default"))
    floor = FloorPlane.from_sensor_pose(0.74)
    everyone_human = Detector(replace(shape, threshold=0.0), target, config=config)
    (domain,) = everyone_human.detect(
        Frame(depth=depth, intrinsics=intrinsics, color=color, floor=floor)
    ).domains
    assert domain.is_human and domain.target is not None and domain.target > 0.9 and domain.is_target
    (no_colour,) = everyone_human.detect(Frame(depth=depth, intrinsics=intrinsics, floor=floor)).domains
    assert no_colour.target is None and no_colour.is_target is None
    nobody_human = Detector(replace(shape, threshold=1.0), target, config=config)
    (domain,) = nobody_human.detect(
        Frame(depth=depth, intrinsics=intrinsics, color=color, floor=floor)
    ).domains
    assert not domain.is_human and domain.target is None and domain.is_target is None


def test_sensor_pose_and_plane_agree() -> None:
    plane = FloorPlane.from_sensor_pose(0.74, pitch_deg=10.0)
    assert np.linalg.norm(plane.normal) == pytest.approx(1.0)
    assert plane.d == pytest.approx(0.74)
    # A point straight below the camera, on the floor: height 0.
    below = -plane.d * plane.normal
    assert float(plane.normal @ below + plane.d) == pytest.approx(0.0)
    # The same plane given with the other sign normalises to the same coefficients.
    flipped = FloorPlane(-plane.a, -plane.b, -plane.c, -plane.d)
    assert flipped.as_tuple() == pytest.approx(plane.as_tuple())


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Frame(depth=np.zeros((4, 4), np.float32), intrinsics=OFFICE_INTRINSICS), "uint16"),
        (
            lambda: Frame(depth=np.zeros((4, 4, 1), np.uint16), intrinsics=OFFICE_INTRINSICS),
            r"shape \(H, W\)",
        ),
        (lambda: Frame(depth=[[1, 2]], intrinsics=OFFICE_INTRINSICS), "numpy array"),  # type: ignore[arg-type]
        (
            lambda: Frame(
                depth=np.ones((4, 4), np.uint16),
                intrinsics=OFFICE_INTRINSICS,
                color=np.zeros((4, 5, 3), np.uint8),
            ),
            "registered",
        ),
        (
            lambda: Frame(
                depth=np.ones((4, 4), np.uint16),
                intrinsics=OFFICE_INTRINSICS,
                color=np.zeros((4, 4, 3), np.float32),
            ),
            "uint8",
        ),
        (lambda: Intrinsics(float("nan"), 1.0, 0.0, 0.0), "finite"),
        (lambda: Intrinsics(-1.0, 1.0, 0.0, 0.0), "positive"),
        (lambda: Intrinsics.parse("525,525,320"), "expected 4"),
        (lambda: FloorPlane(0.0, 0.0, 0.0, 1.0), "normal"),
        (lambda: FloorPlane.parse("0,-1,0,nan"), "finite"),
        (lambda: FloorPlane.from_sensor_pose(-0.5), "positive"),
        (lambda: FloorPlane.from_sensor_pose(0.7, pitch_deg=95.0), "pitch"),
    ],
)
def test_bad_frames_are_rejected(make: object, message: str) -> None:
    with pytest.raises(FrameError, match=message):
        make()  # type: ignore[operator]


def test_all_zero_depth_is_an_error(detector: Detector) -> None:
    frame = Frame(depth=np.zeros((48, 64), np.uint16), intrinsics=OFFICE_INTRINSICS)
    with pytest.raises(FrameError, match="no reading"):
        detector.detect(frame)


def test_frame_without_any_gated_domain_gives_empty_result(detector: Detector) -> None:
    # A flat wall 3 m away fills the view: one domain, far wider than a person.
    frame = Frame(depth=np.full((120, 160), 3000, np.uint16), intrinsics=Intrinsics(100.0, 100.0, 80.0, 60.0))
    detection = detector.detect(frame)
    assert detection.domains == () and detection.n_domains == 1


def test_detect_needs_a_frame(detector: Detector) -> None:
    with pytest.raises(FrameError, match="expected a Frame"):
        detector.detect(np.zeros((4, 4), np.uint16))  # type: ignore[arg-type]


def test_model_whose_spec_does_not_match_is_refused() -> None:
    paper = load_model(shape_model_path(default_models_dir(), "paper"))
    with pytest.raises(ModelError, match=r"contour: model has 'closed'|normalised_rows: model has 0"):
        Detector(paper, config=DetectorConfig())
    wrong_width = replace(paper, feature={**paper.feature, "n_features": 80, "order": 10})
    with pytest.raises(ModelError, match="order: model has 10, extractor uses 20"):
        Detector(wrong_width, config=DetectorConfig.paper())


def test_model_files_round_trip_and_bad_files_are_refused(tmp_path: Path) -> None:
    model = load_model(shape_model_path(default_models_dir(), "default"))
    save_model(model, tmp_path / "m.json")
    again = load_model(tmp_path / "m.json")
    np.testing.assert_allclose(again.centres, model.centres, rtol=1e-9)
    assert again.to_json() == model.to_json()
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ModelError, match="not a readable JSON"):
        load_model(tmp_path / "bad.json")
    (tmp_path / "pickle.json").write_bytes(b"\x80\x04\x95")
    with pytest.raises(ModelError, match="not a readable JSON"):
        load_model(tmp_path / "pickle.json")
    data = model.to_json()
    data["version"] = 99
    (tmp_path / "v99.json").write_text(json.dumps(data))
    with pytest.raises(ModelError, match="unsupported model version 99"):
        load_model(tmp_path / "v99.json")
    data = model.to_json()
    data["centres"] = [row[:-1] for row in data["centres"]]
    (tmp_path / "short.json").write_text(json.dumps(data))
    with pytest.raises(ModelError, match="79 features, the feature spec says 80"):
        load_model(tmp_path / "short.json")
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "missing.json")
    with pytest.raises(ModelError, match="expects 80 features"):
        model.membership(np.zeros((2, 3)))


def test_nearest_prototype_decides(detector: Detector) -> None:
    model: ClassifierModel = detector.shape_model
    human_centre = model.centres[model.cluster_classes == 0][0]
    other_centre = model.centres[model.cluster_classes == 1][0]
    membership = model.membership(np.vstack([human_centre, other_centre]))
    assert membership[0] == pytest.approx(1.0) and membership[1] == pytest.approx(0.0)


@pytest.mark.shared_data
def test_real_negative_scenes_give_few_humans(detector: Detector, data_root: Path) -> None:
    """The real depth frames without people (PCL, mOSD, TUM, SUN, NYU, the uc3m empty lab): at
    most the false humans measured when the shipped model was trained (4 on 34 frames, of which
    2 in the empty lab: its humanoid robot and a chair; see docs/quality.md).

    These scenes are also training negatives of the shipped model; the out-of-sample figures
    are the cross-validated ones in docs/quality.md.
    """
    from service.datasets import labelled_depth_scenes

    scenes = [s for s in labelled_depth_scenes(data_root) if not s.has_people and not s.synthetic]
    assert len(scenes) == 34
    called_human = {s.name: len(detector.detect(s.load()).humans) for s in scenes}
    assert sum(called_human.values()) <= 4, {k: v for k, v in called_human.items() if v}


@pytest.mark.shared_data
def test_annotated_people_are_found(detector: Detector, data_root: Path) -> None:
    """The labelled people of the real depth frames (PCL, UvA, uc3m, skeltrack; the partial ones
    are don't care) are a domain called human (IoU >= 0.5): at least the 53 of 59 measured when
    the shipped model was trained (in-sample for the frames it learnt from; the cross-validated
    figure is in docs/quality.md)."""
    from service.datasets import labelled_depth_scenes

    found, total = 0, 0
    for scene in (s for s in labelled_depth_scenes(data_root) if s.has_people):
        frame = scene.load()
        detection = detector.detect(frame)
        for person in (p.mask for p in scene.persons(frame.depth) if not p.partial):
            total += 1
            for domain in detection.humans:
                x0, y0, x1, y1 = domain.box
                inside = person[y0 : y1 + 1, x0 : x1 + 1].sum()
                if inside / (person.sum() + domain.pixel_count - inside) >= 0.5:
                    found += 1
                    break
    assert total == 59
    assert found >= 53, f"found {found} of {total}"
