"""Target enrolment: profiles, training, the registry, HTTP, Zenoh and the CLI.

No frame in ../shared/data has people *and* registered colour, so the tests build honest
frames at run time (nothing derived from PennFudan is written into the repository):

- **colour only**: PennFudan pedestrians (RGB + instance masks, research use).  The target is
  PennPed00069 person 1 (navy polo shirt, khaki shorts, grey backpack), who walks on in
  PennPed00070 (person 1 there) beside the same companion (person 2 of both: grey T-shirt,
  white shorts).  Labelled by looking at the crops of both images with an image viewer; the
  two images are consecutive shots of the same scene.
- **depth + colour**: the depth of ``tests/fixtures/person.pcd`` (one person, depth only), with a
  colour image whose person domain is painted with pixels drawn (seeded) from one PennFudan
  person's mask and whose other pixels are a flat dark grey.
"""

from __future__ import annotations

import json
import queue
import shutil
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest
import zenoh
from servers import ThreadServer

from client import wire
from service import cli
from service.app import create_app
from service.core.detector import Detector
from service.core.frame import Frame
from service.core.io import frame_from_pcd
from service.core.loading import load_detector
from service.core.models import load_model
from service.core.results import detection_to_dict
from service.frames import frame_from_wire
from service.settings import Settings
from service.targets import (
    EnrolmentError,
    Example,
    TargetRegistry,
    decode_enrolment,
    encode_enrolment,
    load_generic_negatives,
    pennfudan_person_pixels,
    shipped_generic_negatives,
    train_target,
)
from service.zenoh_front import ZenohFront, ZenohOptions, zenoh_config

REPO = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).resolve().parent / "fixtures"
TARGET, COMPANION = "PennPed00069:1", "PennPed00069:2"
TARGET_LATER, COMPANION_LATER = "PennPed00070:1", "PennPed00070:2"
STRANGERS = ("PennPed00080:1", "PennPed00080:3", "PennPed00013:1", "PennPed00005:3")
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0


# --------------------------------------------------------------------------------------------
# fixtures: real pixels, painted frames
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def persons(data_root: Path) -> dict[str, np.ndarray]:
    stems = sorted({p.split(":")[0] for p in (TARGET, TARGET_LATER, *STRANGERS)})
    return dict(pennfudan_person_pixels(data_root, stems))


@pytest.fixture(scope="module")
def detector() -> Detector:
    return load_detector(REPO / "models")


@pytest.fixture(scope="module")
def depth_frame() -> Frame:
    return frame_from_pcd(FIXTURES / "person.pcd", frame_id="person.pcd")


@pytest.fixture(scope="module")
def person_mask(detector: Detector, depth_frame: Frame) -> np.ndarray:
    analysis = detector.analyse(depth_frame)
    (human,) = [d for d in analysis.detection.domains if d.is_human]
    x0, y0, x1, y1 = human.box
    mask = np.zeros(depth_frame.shape, bool)
    mask[y0 : y1 + 1, x0 : x1 + 1] = analysis.masks[human.id]
    return mask


@pytest.fixture(scope="module")
def paint(depth_frame: Frame, person_mask: np.ndarray, persons: dict[str, np.ndarray]) -> Any:
    def painted(person: str, seed: int = 0) -> Frame:
        rng = np.random.default_rng(seed)
        colour = np.full((*depth_frame.shape, 3), 60, np.uint8)
        pixels = persons[person]
        colour[person_mask] = pixels[rng.integers(0, len(pixels), int(person_mask.sum()))]
        return replace(depth_frame, color=colour, frame_id=f"{person}#{seed}")

    return painted


@pytest.fixture()
def models_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "models"
    folder.mkdir()
    for path in (REPO / "models").glob("*.json"):
        shutil.copy(path, folder / path.name)
    return folder


def _registry(detector: Detector, models_dir: Path) -> TargetRegistry:
    return TargetRegistry.for_models_dir(detector, models_dir)


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def _human(detector: Detector, frame: Frame) -> Any:
    (domain,) = [d for d in detector.detect(frame).domains if d.is_human]
    return domain


# --------------------------------------------------------------------------------------------
# colour only: the same person in the next PennFudan image
# --------------------------------------------------------------------------------------------


@pytest.mark.shared_data
def test_target_learned_in_one_image_is_found_in_the_next(persons: dict[str, np.ndarray]) -> None:
    from service.core.colour import fuzzy_colour_histogram
    from service.core.detector import colour_lut

    lut = colour_lut(2.0)
    hist = {p: fuzzy_colour_histogram(px, lut=lut) for p, px in persons.items()}
    generic = load_generic_negatives(shipped_generic_negatives()).histograms
    # as enrolment without negatives does: the other human of the frame + the generic set
    model = train_target(hist[TARGET][None], np.vstack([hist[COMPANION], generic]), name="navy")
    u = {p: float(model.membership(h[None])[0]) for p, h in hist.items()}
    assert u[TARGET_LATER] >= 0.65, u
    assert u[COMPANION_LATER] < 0.65, u
    assert all(u[s] < 0.65 for s in STRANGERS), u
    in_later = [p for p in u if p.startswith("PennPed00070:")]
    assert max(in_later, key=u.__getitem__) == TARGET_LATER


def test_training_needs_both_classes() -> None:
    with pytest.raises(EnrolmentError, match="no negatives"):
        train_target(np.full((1, 13), 1 / 13), np.zeros((0, 13)), name="x")


# --------------------------------------------------------------------------------------------
# depth + colour: enrolment, several targets, persistence
# --------------------------------------------------------------------------------------------


@pytest.mark.shared_data
def test_enrol_on_a_frame_and_find_the_person_in_others(
    detector: Detector, paint: Any, person_mask: np.ndarray, models_dir: Path
) -> None:
    registry = _registry(detector, models_dir)
    seen: list[Detector] = []
    registry.add_listener(seen.append)
    # a rough mask (the person's bounding box, background included) picks the domain
    ys, xs = np.nonzero(person_mask)
    box = np.zeros_like(person_mask)
    box[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1] = True
    result = registry.enrol("navy", [Example(paint(TARGET), box)])
    assert seen == [registry.detector] and "navy" in registry.detector.targets
    record = result.model.provenance["examples"][0]
    assert record["selected_by"] == "mask" and record["overlap_pixels"] == int(person_mask.sum())
    assert result.model.provenance["counts"]["negatives"] == {
        "given": 0,
        "same_frame_humans": 0,
        "generic": 152,
    }
    new = registry.detector
    later = _human(new, paint(TARGET_LATER, seed=1))
    assert later.is_target and later.target_name == "navy" and later.targets["navy"].is_target
    for other in (COMPANION_LATER, *STRANGERS):
        domain = _human(new, paint(other, seed=2))
        assert not domain.is_target, (other, domain.target)
    # no colour: not scored; the old detector never changed
    assert _human(new, replace(paint(TARGET), color=None)).targets == {}
    assert _human(detector, paint(TARGET_LATER)).targets == {}
    # persisted, and loaded at start-up
    saved = load_model(models_dir / "targets" / "navy.json")
    assert saved.provenance["examples"][0]["frame_id"] == f"{TARGET}#0"
    reloaded = load_detector(models_dir)
    np.testing.assert_allclose(reloaded.targets["navy"].centres, result.model.centres, rtol=1e-8)


@pytest.mark.shared_data
def test_several_targets_each_domain_gets_every_membership(
    detector: Detector, paint: Any, person_mask: np.ndarray, models_dir: Path
) -> None:
    registry = _registry(detector, models_dir)
    registry.enrol("navy", [Example(paint(TARGET), person_mask)])
    registry.enrol("grey", [Example(paint(COMPANION), None, domain_id=0)])
    both = registry.detector
    assert set(both.targets) == {"navy", "grey"}
    navy = _human(both, paint(TARGET_LATER, 3))
    grey = _human(both, paint(COMPANION_LATER, 3))
    assert set(navy.targets) == set(grey.targets) == {"navy", "grey"}
    assert navy.target_name == "navy" and grey.target_name == "grey"
    data = detection_to_dict(both.detect(paint(TARGET_LATER, 3)))["domains"][0]
    assert data["target_name"] == "navy" and set(data["targets"]) == {"navy", "grey"}
    assert data["targets"]["navy"]["is_target"] is True
    registry.delete("grey")
    assert set(registry.detector.targets) == {"navy"} and not (models_dir / "targets" / "grey.json").exists()
    with pytest.raises(EnrolmentError) as info:
        registry.delete("grey")
    assert info.value.code == "not_found"


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("case", "code", "words"),
    [
        ("empty mask", "bad_example", "mask is empty"),
        ("no such domain", "bad_example", "domain 7 does not exist"),
        ("no colour", "bad_example", "no colour"),
        ("mask size", "bad_example", "registered"),
        ("off the person", "bad_example", "overlaps none"),
        ("bad name", "bad_name", "a-z, 0-9"),
    ],
)
def test_bad_examples_are_refused_and_keep_the_previous_profile(
    detector: Detector,
    paint: Any,
    person_mask: np.ndarray,
    models_dir: Path,
    case: str,
    code: str,
    words: str,
) -> None:
    registry = _registry(detector, models_dir)
    registry.enrol("navy", [Example(paint(TARGET), person_mask)])
    before = (models_dir / "targets" / "navy.json").read_bytes()
    current = registry.detector
    frame, name = paint(COMPANION), "navy"
    corner = np.zeros_like(person_mask)
    corner[:5, :5] = True
    example = {
        "empty mask": Example(frame, np.zeros_like(person_mask)),
        "no such domain": Example(frame, None, domain_id=7),
        "no colour": Example(replace(frame, color=None), person_mask),
        "mask size": Example(frame, person_mask[:-1]),
        "off the person": Example(frame, corner),
        "bad name": Example(frame, person_mask),
    }[case]
    if case == "bad name":
        name = "Navy Polo"
    with pytest.raises(EnrolmentError, match=words) as info:
        registry.enrol(name, [example])
    assert info.value.code == code
    assert registry.detector is current
    assert (models_dir / "targets" / "navy.json").read_bytes() == before


def test_a_failed_write_leaves_the_previous_profile(
    detector: Detector, depth_frame: Frame, person_mask: np.ndarray, models_dir: Path, monkeypatch: Any
) -> None:
    frame = replace(depth_frame, color=np.full((*depth_frame.shape, 3), 200, np.uint8))
    registry = _registry(detector, models_dir)
    registry.enrol("white", [Example(frame, person_mask)])
    current, before = registry.detector, (models_dir / "targets" / "white.json").read_bytes()

    def fail(*args: Any, **kwargs: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr("service.targets.save_model", fail)
    with pytest.raises(OSError, match="disk full"):
        registry.enrol("white", [Example(frame, person_mask)], threshold=0.9)
    assert registry.detector is current and (models_dir / "targets" / "white.json").read_bytes() == before


def test_enrolment_payload_round_trip_and_errors(depth_frame: Frame, person_mask: np.ndarray) -> None:
    frame = replace(depth_frame, color=np.zeros((*depth_frame.shape, 3), np.uint8), frame_id="f")
    data = encode_enrolment(
        [(_wire(frame), person_mask, None, "positive"), (_wire(frame), None, 3, "negative")], threshold=0.7
    )

    def decode(raw: bytes) -> Frame:
        return frame_from_wire(raw, max_bytes=1 << 26, max_pixels=1 << 22)

    examples, threshold = decode_enrolment(data, decode)
    assert threshold == 0.7 and [e.role for e in examples] == ["positive", "negative"]
    assert examples[0].mask is not None and np.array_equal(examples[0].mask != 0, person_mask)
    assert examples[1].domain_id == 3 and examples[1].frame.frame_id == "f"
    for bad, words in [
        (b"XXXX" + data[4:], "magic"),
        (data[:-1], "ends before"),
        (data + b"\0", "after the last"),
    ]:
        with pytest.raises(EnrolmentError, match=words):
            decode_enrolment(bad, decode)


def _wire(frame: Frame) -> bytes:
    return wire.encode_frame(
        frame.depth, intrinsics=frame.intrinsics.as_tuple(), color=frame.color, frame_id=frame.frame_id
    )


# --------------------------------------------------------------------------------------------
# HTTP (real uvicorn), with detections running during enrolment
# --------------------------------------------------------------------------------------------


def _intrinsics(frame: Frame) -> str:
    return ",".join(f"{v:.6f}" for v in frame.intrinsics.as_tuple())


def _files(frames: list[Frame], masks: list[np.ndarray | None]) -> list[tuple[str, Any]]:
    files: list[tuple[str, Any]] = []
    for i, (frame, mask) in enumerate(zip(frames, masks, strict=True)):
        files.append(("depth", (f"d{i}.png", _png(frame.depth), "image/png")))
        assert frame.color is not None
        files.append(("color", (f"c{i}.png", _png(frame.color[:, :, ::-1]), "image/png")))
        if mask is not None:
            files.append(("mask", (f"m{i}.png", _png(mask.astype(np.uint8) * 255), "image/png")))
    return files


@pytest.mark.shared_data
def test_http_enrol_list_detect_delete_while_detecting(
    paint: Any, person_mask: np.ndarray, models_dir: Path
) -> None:
    settings = Settings(zenoh_enabled=False, models_dir=models_dir, workers=2, max_inflight=8)
    frame, later = paint(TARGET), paint(TARGET_LATER, 1)
    fields = {"intrinsics": _intrinsics(frame)}
    detect_files = _files([later], [None])
    answers: list[tuple[int, frozenset[str]]] = []
    stop = threading.Event()
    with ThreadServer(create_app(settings)) as server, httpx.Client(base_url=server.url, timeout=30) as http:

        def detect_forever() -> None:
            with httpx.Client(base_url=server.url, timeout=30) as own:
                while not stop.is_set():
                    r = own.post("/v1/detect", files=detect_files, data=fields)
                    domain = r.json()["domains"][0] if r.status_code == 200 else {}
                    answers.append((r.status_code, frozenset(domain.get("targets", {}))))

        threads = [threading.Thread(target=detect_forever) for _ in range(2)]
        for t in threads:
            t.start()
        try:
            while len(answers) < 2:
                time.sleep(0.01)
            for _ in range(3):  # re-enrolments while detections run
                r = http.post("/v1/targets/navy", files=_files([frame], [person_mask]), data=fields)
                assert r.status_code == 200, r.text
            r = http.post("/v1/targets/grey", files=_files([paint(COMPANION)], [person_mask]), data=fields)
            assert r.status_code == 200, r.text
            after = http.post("/v1/detect", files=detect_files, data=fields).json()["domains"][0]
            n_during = len(answers)
        finally:
            stop.set()
            for t in threads:
                t.join()
        body = r.json()
        assert body["target"]["name"] == "grey" and body["replaced"] is False
        assert body["target"]["negatives"] == {"given": 0, "same_frame_humans": 0, "generic": 152}
        assert (
            set(after["targets"]) == {"navy", "grey"}
            and after["target_name"] == "navy"
            and after["is_target"]
        )
        assert n_during >= 2
        allowed = {frozenset(), frozenset({"navy"}), frozenset({"navy", "grey"})}
        assert all(status == 200 and names in allowed for status, names in answers), answers
        listed = http.get("/v1/targets").json()["targets"]
        assert [t["name"] for t in listed] == ["grey", "navy"] and listed[1]["n_positives"] == 1
        models = http.get("/v1/models").json()["models"]
        assert [(m["role"], m["name"]) for m in models][1:] == [("target", "grey"), ("target", "navy")]
        assert http.get("/v1/targets/navy").json()["provenance"]["examples"][0]["frame_id"] == "d0.png"
        assert http.delete("/v1/targets/grey").status_code == 204
        assert http.get("/v1/targets/grey").status_code == 404
        assert http.delete("/v1/targets/grey").json()["error"]["code"] == "not_found"
        after = http.post("/v1/detect", files=detect_files, data=fields).json()["domains"][0]
        assert set(after["targets"]) == {"navy"}
    assert sorted(p.name for p in (models_dir / "targets").iterdir()) == ["navy.json"]


@pytest.mark.shared_data
def test_http_bad_enrolments_get_clear_4xx(paint: Any, person_mask: np.ndarray, models_dir: Path) -> None:
    settings = Settings(zenoh_enabled=False, models_dir=models_dir)
    frame = paint(TARGET)
    fields = {"intrinsics": _intrinsics(frame)}
    good = _files([frame], [person_mask])
    empty = _files([frame], [np.zeros_like(person_mask)])
    with ThreadServer(create_app(settings)) as server, httpx.Client(base_url=server.url, timeout=30) as http:

        def post(name: str, files: Any, data: dict[str, Any] = fields) -> httpx.Response:
            return http.post(f"/v1/targets/{name}", files=files, data=data)

        cases = [
            (post("navy", empty), 422, "bad_example", "mask is empty"),
            (
                post("navy", good[:2], {**fields, "domain_id": "5"}),
                422,
                "bad_example",
                "domain 5 does not exist",
            ),
            (post("navy", good[:1] + good[2:]), 400, "bad_request", "equal numbers"),  # no colour file
            (post("navy", good + good[:1]), 400, "bad_request", "2 depth, 1 color, 1 mask"),
            (post("Bad%20Name", good), 400, "bad_name", "a-z, 0-9"),
            (post("navy", good, {**fields, "threshold": "2"}), 400, "bad_request", "threshold"),
            (post("navy", good, {"intrinsics": "1,2"}), 400, "bad_frame", "intrinsics"),
            (http.post("/v1/targets/navy", content=b"x"), 415, "unsupported_media_type", "multipart"),
            (http.delete("/v1/targets/nobody"), 404, "not_found", "nobody"),
        ]
        for response, status, code, words in cases:
            assert response.status_code == status, response.text
            error = response.json()["error"]
            assert error["code"] == code and words in error["message"], error
        assert http.get("/v1/targets").json() == {"targets": []}
    assert not (models_dir / "targets").exists()


# --------------------------------------------------------------------------------------------
# Zenoh: the enrolment queryable, with frames published during enrolment
# --------------------------------------------------------------------------------------------


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.shared_data
def test_zenoh_enrolment_while_frames_flow(
    detector: Detector, paint: Any, person_mask: np.ndarray, models_dir: Path
) -> None:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    registry = _registry(detector, models_dir)
    options = ZenohOptions(mode="peer", listen=(endpoint,), config_overrides=NO_SCOUTING)
    frame, later = paint(TARGET), paint(TARGET_LATER, 1)
    results: queue.Queue[dict[str, Any]] = queue.Queue()
    with ZenohFront(detector, options, targets=registry) as front:
        conf = zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING)
        with zenoh.open(conf) as robot:
            robot.declare_subscriber(
                "fcm/r1/detections", lambda s: results.put(json.loads(s.payload.to_bytes()))
            )
            publisher = robot.declare_publisher(
                "fcm/r1/frame", congestion_control=zenoh.CongestionControl.BLOCK
            )
            enrol_q = robot.declare_querier("fcm/targets/navy/enrol", timeout=WAIT)
            deadline = time.monotonic() + WAIT
            while not enrol_q.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            while not publisher.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.01)
            stop = threading.Event()

            def publish_forever() -> None:
                i = 0
                while not stop.is_set():
                    publisher.put(_wire(replace(later, frame_id=f"f{i}")))
                    i += 1
                    time.sleep(0.02)

            pump = threading.Thread(target=publish_forever)
            pump.start()
            try:
                first = results.get(timeout=WAIT)
                (reply,) = list(
                    enrol_q.get(payload=encode_enrolment([(_wire(frame), person_mask, None, "positive")]))
                )
                assert reply.ok is not None, reply.err and reply.err.payload.to_bytes()
                answer = json.loads(reply.ok.payload.to_bytes())
                bad = robot.declare_querier("fcm/targets/navy/enrol", timeout=WAIT)
                empty = encode_enrolment([(_wire(frame), np.zeros_like(person_mask), None, "positive")])
                (refused,) = list(bad.get(payload=empty))
                (bad_name,) = list(robot.get("fcm/targets/NAVY/enrol", payload=empty, timeout=WAIT))
                (no_colour,) = list(
                    bad.get(
                        payload=encode_enrolment(
                            [(_wire(replace(frame, color=None)), person_mask, None, "positive")]
                        )
                    )
                )
            finally:
                stop.set()
                pump.join()
            seen = [first]
            while True:
                try:
                    seen.append(results.get(timeout=2.0))
                except queue.Empty:
                    break
        assert front.detector is registry.detector
    assert answer["target"]["name"] == "navy" and answer["target"]["n_positives"] == 1
    for response, code in ((refused, "bad_example"), (bad_name, "bad_name"), (no_colour, "bad_example")):
        assert response.err is not None
        assert json.loads(response.err.payload.to_bytes())["error"]["code"] == code
    names = [frozenset(r["domains"][0]["targets"]) for r in seen if "domains" in r]
    assert all("error" not in r for r in seen)
    assert set(names) <= {frozenset(), frozenset({"navy"})}
    assert names[0] == frozenset() and names[-1] == frozenset({"navy"})
    assert (models_dir / "targets" / "navy.json").is_file()


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


@pytest.mark.shared_data
def test_cli_enrol(
    paint: Any, person_mask: np.ndarray, models_dir: Path, tmp_path: Path, capsys: Any
) -> None:
    frame = paint(TARGET)
    assert frame.color is not None
    cv2.imwrite(str(tmp_path / "d.png"), frame.depth)
    cv2.imwrite(str(tmp_path / "c.png"), frame.color[:, :, ::-1])
    cv2.imwrite(str(tmp_path / "m.png"), person_mask.astype(np.uint8) * 255)
    cv2.imwrite(str(tmp_path / "empty.png"), np.zeros(frame.shape, np.uint8))
    common = ["--intrinsics", _intrinsics(frame), "--models", str(models_dir)]
    files = ["--depth", str(tmp_path / "d.png"), "--color", str(tmp_path / "c.png")]
    assert cli.main(["enrol", "navy", *files, "--mask", str(tmp_path / "m.png"), *common]) == 0
    assert "target navy enrolled: 1 positive(s)" in capsys.readouterr().out
    assert load_model(models_dir / "targets" / "navy.json").provenance["command"] == "fcm-people enrol"
    for argv, words in [
        (["enrol", "navy", *files, "--mask", str(tmp_path / "empty.png"), *common], "mask is empty"),
        (["enrol", "navy", *files, *common], "must be given the same number of times"),
        (["enrol", "Navy!", *files, "--mask", str(tmp_path / "m.png"), *common], "target name"),
        (["enrol", "navy", *files, "--domain-id", "9", *common], "domain 9 does not exist"),
    ]:
        assert cli.main(argv) == 2
        assert words in capsys.readouterr().err
