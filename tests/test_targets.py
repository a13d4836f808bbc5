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
from servers import ThreadServer, copy_models, free_port, front_options

from client import wire
from client.enrolment import encode_enrolment
from service import cli
from service.api.state import ServiceState
from service.app import create_app
from service.core.detector import Detector
from service.core.frame import Frame
from service.core.io import frame_from_pcd
from service.core.loading import load_detector
from service.core.models import load_model
from service.core.results import detection_to_dict
from service.frames import frame_from_wire
from service.recent import ENTRY_OVERHEAD, RecentFrames
from service.settings import Settings
from service.targets import (
    EnrolmentError,
    Example,
    FrameRef,
    TargetRegistry,
    decode_enrolment,
    enrol,
    load_generic_negatives,
    pennfudan_person_pixels,
    shipped_generic_negatives,
    train_target,
)
from service.zenoh_front import ZenohFront, zenoh_config

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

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
    return copy_models(tmp_path)


def _registry(detector: Detector, models_dir: Path) -> TargetRegistry:
    return TargetRegistry.create(detector, state_dir=models_dir)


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
    reloaded = load_detector(models_dir, state_dir=models_dir)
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

    monkeypatch.setattr("service.targets.registry.save_model", fail)
    with pytest.raises(OSError, match="disk full"):
        registry.enrol("white", [Example(frame, person_mask)], threshold=0.9)
    assert registry.detector is current and (models_dir / "targets" / "white.json").read_bytes() == before


def test_the_registry_is_the_one_holder_of_the_current_detector(
    detector: Detector, depth_frame: Frame, person_mask: np.ndarray, models_dir: Path
) -> None:
    """A front end and the HTTP state read ``registry.detector``: the frame after an enrolment
    or a deletion is detected with the new target set; a front end given a detector keeps it."""
    frame = replace(depth_frame, color=np.full((*depth_frame.shape, 3), 200, np.uint8), frame_id="f")
    registry = _registry(detector, models_dir)
    settings = Settings()
    front, fixed = ZenohFront(registry, settings), ZenohFront(detector, settings)  # no session
    state = ServiceState(settings=settings, targets=registry)
    registry.enrol("white", [Example(frame, person_mask)])
    assert front.detector is state.detector is registry.detector and "white" in registry.detector.targets
    result, _ = front._detect(_wire(frame), "r1")
    assert any("white" in d["targets"] for d in json.loads(result)["domains"])
    registry.delete("white")
    assert front.detector is state.detector is registry.detector and not registry.detector.targets
    result, _ = front._detect(_wire(frame), "r1")
    assert not any(d["targets"] for d in json.loads(result)["domains"])
    assert fixed.detector is detector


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
    settings = Settings(
        zenoh_enabled=False, models_dir=models_dir, state_dir=models_dir, workers=2, max_inflight=8
    )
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
    settings = Settings(zenoh_enabled=False, models_dir=models_dir, state_dir=models_dir)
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


@pytest.mark.shared_data
def test_zenoh_enrolment_while_frames_flow(
    detector: Detector, paint: Any, person_mask: np.ndarray, models_dir: Path
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    registry = _registry(detector, models_dir)
    options = front_options(endpoint)
    frame, later = paint(TARGET), paint(TARGET_LATER, 1)
    results: queue.Queue[dict[str, Any]] = queue.Queue()
    with ZenohFront(registry, options) as front:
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
            published = [0]  # frames put so far; frame f<i> is the i-th

            def publish_forever() -> None:
                while not stop.is_set():
                    publisher.put(_wire(replace(later, frame_id=f"f{published[0]}")))
                    published[0] += 1
                    time.sleep(0.02)

            pump = threading.Thread(target=publish_forever)
            pump.start()
            try:
                first = results.get(timeout=WAIT)
                (reply,) = list(
                    enrol_q.get(payload=encode_enrolment([(_wire(frame), person_mask, None, "positive")]))
                )
                boundary = published[0]  # frames from f<boundary> on were put after the reply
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
                seen = [first]
                while int(seen[-1]["frame_id"][1:]) < boundary + 2:  # frames put after the reply
                    seen.append(results.get(timeout=WAIT))
            finally:
                stop.set()
                pump.join()
        assert front.detector is registry.detector
    assert answer["target"]["name"] == "navy" and answer["target"]["n_positives"] == 1
    for response, code in ((refused, "bad_example"), (bad_name, "bad_name"), (no_colour, "bad_example")):
        assert response.err is not None
        assert json.loads(response.err.payload.to_bytes())["error"]["code"] == code
    assert all("error" not in r for r in seen)
    names = {int(r["frame_id"][1:]): frozenset(r["domains"][0]["targets"]) for r in seen}
    assert set(names.values()) <= {frozenset(), frozenset({"navy"})}
    assert names[int(first["frame_id"][1:])] == frozenset()
    # Every frame put after the enrolment's reply is detected with the new target.
    after = [name for i, name in names.items() if i >= boundary]
    assert after and all(name == frozenset({"navy"}) for name in after)
    assert (models_dir / "targets" / "navy.json").is_file()


# --------------------------------------------------------------------------------------------
# enrolment by reference: domains of recently detected frames
# --------------------------------------------------------------------------------------------


def test_recent_frames_are_bounded_by_count_and_bytes(detector: Detector, depth_frame: Frame) -> None:
    frame = replace(depth_frame, color=np.full((*depth_frame.shape, 3), 90, np.uint8))
    analysis = detector.detect_kept(frame)
    recent = RecentFrames(max_frames=3)
    for i in range(5):
        recent.keep("r1", replace(frame, frame_id=f"a{i}"), analysis)
    recent.keep("r2", replace(frame, frame_id="a0"), analysis)
    assert recent.keep("r1", replace(frame, frame_id=""), analysis) is None  # nothing could refer to it
    assert [recent.get("r1", f"a{i}") is not None for i in range(5)] == [False, False, True, True, True]
    assert recent.get("r2", "a0") is not None and recent.stats()["evicted"] == 2
    size = recent.get("r1", "a4").nbytes  # type: ignore[union-attr]
    assert size > ENTRY_OVERHEAD  # no target loaded: the human domain's colour box is kept
    # the byte bound evicts the oldest frame of any robot
    small = RecentFrames(max_frames=32, max_bytes=int(2.5 * size))
    for robot, i in [("r1", 0), ("r2", 0), ("r1", 1)]:
        small.keep(robot, replace(frame, frame_id=f"b{i}"), analysis)
    stats = small.stats()
    assert stats["frames"] == 2 and stats["bytes"] <= small.max_bytes
    assert small.get("r1", "b0") is None and small.get("r2", "b0") is not None
    # a frame without colour is kept as such, tiny
    recent.keep("r3", replace(frame, color=None, frame_id="grey"), analysis)
    kept = recent.get("r3", "grey")
    assert kept is not None and not kept.has_colour and kept.nbytes < 2 * ENTRY_OVERHEAD


@pytest.mark.shared_data
def test_enrol_by_reference_matches_enrol_by_upload(
    detector: Detector, paint: Any, person_mask: np.ndarray, models_dir: Path
) -> None:
    registry = TargetRegistry.create(detector, state_dir=models_dir, recent=RecentFrames(8))
    assert registry.recent is not None
    frames = [paint(TARGET, seed) for seed in range(3)]
    for f in frames:
        registry.recent.keep("r1", f, registry.detector.detect_kept(f))
    refs = [FrameRef("r1", f.frame_id, 0) for f in frames]
    by_ref = registry.enrol_references("navy", refs)
    uploaded = enrol(detector, "navy", [Example(f, person_mask) for f in frames], generic=registry.generic)
    np.testing.assert_allclose(by_ref.model.centres, uploaded.model.centres, rtol=1e-9)
    record = by_ref.model.provenance["examples"][0]
    assert record["selected_by"] == "reference" and record["robot"] == "r1" and record["domain_id"] == 0
    # with a target loaded, detection's own features are kept (32 floats, no colour box)
    f = paint(TARGET_LATER, 1)
    kept = registry.recent.keep("r1", f, registry.detector.detect_kept(f))
    assert kept is not None and kept.domains[0].part_features is not None and kept.domains[0].crop is None
    assert kept.nbytes < 2 * ENTRY_OVERHEAD


def test_http_enrol_by_reference_of_a_domain_not_judged_human(paint: Any, models_dir: Path) -> None:
    """A model that calls nobody human (threshold 1): the kept domain is refused by name."""
    path = models_dir / "shape-default.json"
    doc = json.loads(path.read_text())
    doc["threshold"] = 1.0
    path.write_text(json.dumps(doc))
    settings = Settings(zenoh_enabled=False, models_dir=models_dir, state_dir=models_dir)
    frame = paint(TARGET)
    with ThreadServer(create_app(settings)) as server, httpx.Client(base_url=server.url, timeout=30) as http:
        r = http.post(
            "/v1/detect",
            files=_files([frame], [None]),
            data={"intrinsics": _intrinsics(frame), "frame_id": "f"},
        )
        assert r.status_code == 200 and not r.json()["domains"][0]["is_human"], r.text
        r = http.post("/v1/targets/navy", json=_refs(("http", "f", 0)))
    assert r.status_code == 422 and r.json()["error"]["code"] == "bad_example", r.text
    assert "not judged human" in r.json()["error"]["message"]


def _refs(*examples: tuple[str, str, int], negatives: Any = None, **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {"examples": [{"robot": r, "frame_id": f, "domain_id": d} for r, f, d in examples]}
    if negatives is not None:
        body["negatives"] = [{"robot": r, "frame_id": f, "domain_id": d} for r, f, d in negatives]
    return {**body, **extra}


@pytest.mark.shared_data
def test_http_enrol_by_reference_then_the_next_frame_carries_the_target(paint: Any, models_dir: Path) -> None:
    settings = Settings(
        zenoh_enabled=False, models_dir=models_dir, state_dir=models_dir, enrol_cache_frames=3
    )
    frame = paint(TARGET)
    fields = {"intrinsics": _intrinsics(frame)}
    with ThreadServer(create_app(settings)) as server, httpx.Client(base_url=server.url, timeout=30) as http:

        def detect(f: Frame, frame_id: str | None) -> dict[str, Any]:
            data = fields if frame_id is None else {**fields, "frame_id": frame_id}
            files = _files([f], [None]) if f.color is not None else [("depth", ("d.png", _png(f.depth)))]
            r = http.post("/v1/detect", files=files, data=data)
            assert r.status_code == 200, r.text
            return dict(r.json())

        def enrol_json(name: str, body: Any) -> httpx.Response:
            return http.post(f"/v1/targets/{name}", json=body)

        for i in range(4):  # one more than the bound: http/t0 is evicted
            result = detect(paint(TARGET, i), f"t{i}")
            assert [d["is_human"] for d in result["domains"]][:1] == [True]
        detect(paint(COMPANION, 9), "c0")  # evicts t1
        detect(replace(paint(TARGET), color=None), "grey")  # evicts t2
        detect(paint(TARGET, 5), None)  # no frame id: not kept
        assert detect(paint(TARGET_LATER, 1), None)["domains"][0]["targets"] == {}
        # kept now: t3, c0, grey
        r = enrol_json("navy", _refs(("http", "t3", 0), negatives=[("http", "c0", 0)], threshold=0.6))
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["target"]["negatives"] == {"given": 1, "same_frame_humans": 0, "generic": 0}
        assert body["target"]["threshold"] == 0.6 and body["timings"]["total_ms"] < 50
        later = detect(paint(TARGET_LATER, 1), None)["domains"][0]
        assert later["target_name"] == "navy" and later["targets"]["navy"]["is_target"], later
        r = enrol_json("navy", _refs(("http", "t3", 0)))  # default negatives: generic (one person)
        assert r.status_code == 200 and r.json()["replaced"] is True, r.text
        assert r.json()["target"]["negatives"] == {"given": 0, "same_frame_humans": 0, "generic": 152}
        assert not detect(paint(COMPANION_LATER, 2), None)["domains"][0]["is_target"]

        cases = [
            (enrol_json("navy", _refs(("http", "t0", 0))), 422, "unknown_frame", "last 3 detected frames"),
            (enrol_json("navy", _refs(("r9", "t3", 0))), 422, "unknown_frame", "evicted, or never"),
            (enrol_json("navy", _refs(("http", "grey", 0))), 422, "bad_example", "without a colour image"),
            (enrol_json("navy", _refs(("http", "t3", 1))), 422, "bad_example", "domain 1 does not exist"),
            (enrol_json("navy", _refs(("http", "t3", 7))), 422, "bad_example", "domain 7 does not exist"),
            (enrol_json("navy", {"examples": []}), 400, "bad_request", "at least one"),
            (
                enrol_json("navy", {"examples": [{"robot": "http", "frame_id": "t3"}]}),
                400,
                "bad_request",
                "keys",
            ),
            (enrol_json("navy", {**_refs(("http", "t3", 0)), "mask": 1}), 400, "bad_request", "unknown key"),
            (enrol_json("navy", _refs(("http", "t3", 0), threshold=2)), 400, "bad_request", "threshold"),
            (
                enrol_json("navy", _refs(("http", "t3", 0), negatives=[("http", "t3", 0)])),
                400,
                "bad_request",
                "both a positive and a negative",
            ),
            (enrol_json("Bad%20Name", _refs(("http", "t3", 0))), 400, "bad_name", "a-z"),
            (
                http.post("/v1/targets/navy", content=b"{nope", headers={"content-type": "application/json"}),
                400,
                "bad_request",
                "not JSON",
            ),
            (
                http.post("/v1/targets/navy", content=b"x", headers={"content-type": "text/plain"}),
                415,
                "unsupported_media_type",
                "application/json",
            ),
        ]
        for response, status, code, words in cases:
            assert response.status_code == status, response.text
            error = response.json()["error"]
            assert error["code"] == code and words in error["message"], error
        # the failed enrolments left the profile in place
        listed = http.get("/v1/targets").json()["targets"]
        assert [t["name"] for t in listed] == ["navy"]
        assert listed[0]["provenance"]["examples"][0] == {
            "role": "positive",
            "robot": "http",
            "frame_id": "t3",
            "selected_by": "reference",
            "domain_id": 0,
            "domain_pixels": listed[0]["provenance"]["examples"][0]["domain_pixels"],
            "human": listed[0]["provenance"]["examples"][0]["human"],
            "is_human": True,
        }
        spec = http.get("/openapi.json").json()
        content = spec["paths"]["/v1/targets/{name}"]["post"]["requestBody"]["content"]
        assert set(content) == {"multipart/form-data", "application/json"}


@pytest.mark.shared_data
def test_zenoh_enrol_by_reference_from_a_robots_frames(
    detector: Detector, paint: Any, models_dir: Path
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    registry = TargetRegistry.create(detector, state_dir=models_dir, recent=RecentFrames(4))
    options = front_options(endpoint)
    results: queue.Queue[dict[str, Any]] = queue.Queue()
    with ZenohFront(registry, options):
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
            while not (enrol_q.matching_status.matching and publisher.matching_status.matching):
                assert time.monotonic() < deadline
                time.sleep(0.01)

            def publish(frame: Frame) -> dict[str, Any]:
                publisher.put(_wire(frame))
                return results.get(timeout=WAIT)

            for i in range(6):  # one at a time: each is detected (and kept) before the next
                assert publish(replace(paint(TARGET, i), frame_id=f"k{i}"))["frame_id"] == f"k{i}"
            (reply,) = list(enrol_q.get(payload=json.dumps(_refs(("r1", "k5", 0), ("r1", "k4", 0))).encode()))
            assert reply.ok is not None, reply.err and reply.err.payload.to_bytes()
            answer = json.loads(reply.ok.payload.to_bytes())
            after = publish(replace(paint(TARGET_LATER, 1), frame_id="next"))["domains"][0]
            (evicted,) = list(enrol_q.get(payload=json.dumps(_refs(("r1", "k0", 0))).encode()))
            (missing,) = list(enrol_q.get(payload=json.dumps(_refs(("r1", "k5", 1))).encode()))
            (garbled,) = list(enrol_q.get(payload=b"{not json"))
    assert answer["target"]["n_positives"] == 2 and answer["timings"]["total_ms"] < 50
    assert after["target_name"] == "navy" and after["is_target"], after
    for response, code, words in (
        (evicted, "unknown_frame", "last 4 detected frames"),
        (missing, "bad_example", "domain 1 does not exist"),
        (garbled, "bad_request", "not JSON"),
    ):
        assert response.err is not None
        error = json.loads(response.err.payload.to_bytes())["error"]
        assert error["code"] == code and words in error["message"], error
    assert registry.detector.targets["navy"].provenance["examples"][0]["frame_id"] == "k5"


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
    common = ["--intrinsics", _intrinsics(frame), "--models", str(models_dir), "--state-dir", str(models_dir)]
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


def test_a_colour_mask_is_its_drawing_not_its_alpha_channel() -> None:
    from service.targets import decode_mask

    drawing = np.zeros((6, 8), dtype=np.uint8)
    drawing[1:4, 2:5] = 255
    opaque = np.dstack([drawing, drawing, drawing, np.full_like(drawing, 255)])  # BGRA, opaque
    ok, png = cv2.imencode(".png", opaque)
    assert ok
    np.testing.assert_array_equal(decode_mask(png.tobytes()), drawing > 0)
    ok, grey = cv2.imencode(".png", drawing)
    np.testing.assert_array_equal(decode_mask(grey.tobytes()), drawing > 0)
