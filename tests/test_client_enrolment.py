"""Enrolling target persons from the client library, against a real service over HTTP and Zenoh.

One service for the module: a real uvicorn in a thread with its Zenoh front end, a peer
listening on a free loopback port (scouting off), on a copy of ``models/`` in a temporary
directory.  The clients are the library's own: :class:`HttpClient` and a :class:`ZenohSender`
peer connected to that port.

Frames: the real depth of ``tests/fixtures/person.pcd`` (read by the client's ``PcdSource``:
domain 0 is the person, head and shoulders, domain 1 a non-human domain) with a colour image
whose person domain is painted with seeded noise around a navy or a red, the rest flat dark
grey; no frame here has people *and* registered colour.  With ``../shared/data`` one test
paints real PennFudan clothing instead, as ``tests/test_targets.py`` does.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import fixture_frames
import httpx
import numpy as np
import pytest
from servers import ThreadServer, copy_models, free_port, peer_settings

from client.capture import CapturedFrame
from client.enrolment import encode_enrolment, enrol_examples, reference_body
from client.errors import DetectTimeout, RequestRejected, ServiceBusy
from client.http import HttpClient
from client.results import EnrolmentResult, TargetInfo
from client.zenoh_sender import ZenohSender

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

REPO = Path(__file__).resolve().parents[1]
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0
NAVY, RED = (30, 40, 110), (190, 40, 35)
NO_NEGATIVES_GIVEN = {"given": 0, "same_frame_humans": 0, "generic": 152}

Paint = Callable[..., CapturedFrame]


# --------------------------------------------------------------------------------------------
# the service and its clients
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def models_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return copy_models(tmp_path_factory.mktemp("enrolment"))


@pytest.fixture(scope="module")
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(scope="module")
def server(
    models_dir: Path, endpoint: str, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ThreadServer]:
    from service.app import create_app

    settings = peer_settings(models_dir, endpoint, tmp_path_factory.mktemp("zenoh"))
    with ThreadServer(create_app(settings)) as served:
        yield served


@pytest.fixture(scope="module")
def http(server: ThreadServer) -> Iterator[HttpClient]:
    with HttpClient(server.url, timeout=WAIT) as client:
        yield client


@pytest.fixture(scope="module")
def sender(server: ThreadServer, endpoint: str) -> Iterator[ZenohSender]:
    with ZenohSender("r1", mode="peer", connect=[endpoint], overrides=NO_SCOUTING) as opened:
        assert opened.wait_for_service(WAIT)
        deadline = time.monotonic() + WAIT
        while True:  # until the targets queryable answers (its declaration may come a little later)
            try:
                opened.delete_target("nobody", timeout=1.0)
            except RequestRejected as exc:
                assert exc.code == "not_found"
                break
            except DetectTimeout:
                assert time.monotonic() < deadline, "the targets queryable never answered"
                time.sleep(0.05)
        yield opened


@pytest.fixture()
def clients(http: HttpClient, sender: ZenohSender) -> Iterator[tuple[HttpClient, ZenohSender]]:
    """Both clients; every target enrolled during the test is deleted after it."""
    yield http, sender
    for target in http.targets():
        http.delete_target(target.name)


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def person() -> CapturedFrame:
    return fixture_frames.person_frame()


@pytest.fixture(scope="module")
def person_mask() -> np.ndarray:
    """The person domain's exact pixels (domain 0, the one human of the frame)."""
    return fixture_frames.person_mask()


@pytest.fixture(scope="module")
def rough_mask(person_mask: np.ndarray) -> np.ndarray:
    """The person's bounding box with a seeded half of its pixels: a rough, irregular mask whose
    pixel counts show whether it arrived exactly."""
    ys, xs = np.nonzero(person_mask)
    mask = np.zeros(person_mask.shape, np.uint8)
    box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
    mask[box] = np.random.default_rng(7).random(mask[box].shape) < 0.5
    return mask


@pytest.fixture(scope="module")
def paint(person: CapturedFrame, person_mask: np.ndarray) -> Paint:
    def painted(clothes: Any, seed: int = 0, frame_id: str = "") -> CapturedFrame:
        """``person`` with its domain painted: around an RGB colour, or drawn from (n, 3) pixels."""
        rng = np.random.default_rng(seed)
        colour = np.full((*person.shape, 3), 60, np.uint8)
        n = int(person_mask.sum())
        if isinstance(clothes, np.ndarray):
            pixels = clothes[rng.integers(0, len(clothes), n)]
        else:
            pixels = np.clip(rng.normal(clothes, 12.0, (n, 3)), 0, 255).astype(np.uint8)
        colour[person_mask] = pixels
        return CapturedFrame(
            depth=person.depth, intrinsics=person.intrinsics, color=colour, frame_id=frame_id
        )

    return painted


def _counts(mask: np.ndarray, person_mask: np.ndarray) -> dict[str, int]:
    return {
        "mask_pixels": int(np.count_nonzero(mask)),
        "overlap_pixels": int(np.count_nonzero((mask != 0) & person_mask)),
    }


# --------------------------------------------------------------------------------------------
# HTTP
# --------------------------------------------------------------------------------------------


def test_http_enrol_with_a_mask_then_listed_and_found_in_the_next_frame(
    clients: tuple[HttpClient, ZenohSender], paint: Paint, rough_mask: np.ndarray, person_mask: np.ndarray
) -> None:
    http, _ = clients
    result = http.enrol("navy", [(paint(NAVY, 0, "navy-0"), rough_mask)])
    assert isinstance(result, EnrolmentResult) and result.name == "navy" and not result.replaced
    target = result.target
    assert isinstance(target, TargetInfo) and not target.fixed and target.threshold == 0.65
    assert target.n_positives == 1 and target.negatives == NO_NEGATIVES_GIVEN
    (record,) = target.provenance["examples"]
    assert record["selected_by"] == "mask" and record["frame_id"] == "navy-0" and record["domain_id"] == 0
    # the mask arrived exactly (a lossless PNG): the service counted the same pixels
    assert {k: record[k] for k in ("mask_pixels", "overlap_pixels")} == _counts(rough_mask, person_mask)
    assert result.warnings == () and result.timings["total_ms"] > 0 and result.latency_ms is not None
    assert [t.name for t in http.targets()] == ["navy"]

    later = http.detect(paint(NAVY, 1, "navy-1")).domains[0]
    assert later.target_name == "navy" and later.is_target and later.targets["navy"][1]
    other = http.detect(paint(RED, 2, "red-2")).domains[0]
    assert other.is_human and set(other.targets) == {"navy"} and not other.targets["navy"][1]

    again = http.enrol("navy", [(paint(NAVY, 3), rough_mask != 0)], threshold=0.7)
    assert again.replaced and again.target.threshold == 0.7
    assert again.target.provenance["examples"][0]["frame_id"].startswith("http-")  # no id: the client's


def test_http_enrol_with_domain_ids_and_negatives(
    clients: tuple[HttpClient, ZenohSender], paint: Paint
) -> None:
    http, _ = clients
    result = http.enrol(
        "navy",
        [(paint(NAVY, 0, "n0"), 0), (paint(NAVY, 1, "n1"), np.int64(0))],
        negatives=[(paint(RED, 0, "r0"), 0)],
    )
    assert result.target.n_positives == 2
    assert result.target.negatives == {"given": 1, "same_frame_humans": 0, "generic": 0}
    records = result.target.provenance["examples"]
    assert [(r["role"], r["frame_id"], r["selected_by"]) for r in records] == [
        ("positive", "n0", "domain_id"),
        ("positive", "n1", "domain_id"),
        ("negative", "r0", "domain_id"),
    ]
    assert http.detect(paint(NAVY, 5, "n5")).domains[0].is_target
    assert not http.detect(paint(RED, 5, "r5")).domains[0].is_target


def test_http_enrol_by_reference_after_a_detection(
    clients: tuple[HttpClient, ZenohSender], paint: Paint
) -> None:
    http, _ = clients
    seen = http.detect(paint(NAVY, 0, "ref-navy"))
    (human,) = seen.humans
    result = http.enrol_by_reference("navy", [("http", seen.frame_id, human.id)])
    (record,) = result.target.provenance["examples"]
    assert (record["selected_by"], record["robot"], record["frame_id"]) == ("reference", "http", "ref-navy")
    assert http.detect(paint(NAVY, 1, "ref-later")).domains[0].is_target
    for refs, code, words in [
        ([("http", "never-detected", 0)], "unknown_frame", "not among the recently detected"),
        ([("http", "ref-navy", 1)], "bad_example", "domain 1 does not exist"),
        ([("http", "ref-navy", 9)], "bad_example", "domain 9 does not exist"),
    ]:
        with pytest.raises(RequestRejected) as info:
            http.enrol_by_reference("navy", refs)
        assert (info.value.status, info.value.code) == (422, code) and words in info.value.message
    # the refused enrolments left the profile in place
    assert [t.provenance["examples"][0]["frame_id"] for t in http.targets()] == ["ref-navy"]


def test_http_delete_target(clients: tuple[HttpClient, ZenohSender], paint: Paint) -> None:
    http, _ = clients
    http.enrol("navy", [(paint(NAVY), 0)])
    http.enrol("red", [(paint(RED), 0)])
    assert http.delete_target("navy") is None
    assert [t.name for t in http.targets()] == ["red"]
    assert set(http.detect(paint(NAVY, 1, "after-delete")).domains[0].targets) == {"red"}
    with pytest.raises(RequestRejected) as info:
        http.delete_target("navy")
    assert (info.value.status, info.value.code) == (404, "not_found")


def test_http_bad_examples_raise_the_services_errors_without_retrying(
    clients: tuple[HttpClient, ZenohSender], paint: Paint, person_mask: np.ndarray
) -> None:
    http, _ = clients
    frame = paint(NAVY, 0, "bad")
    grey = CapturedFrame(depth=frame.depth, intrinsics=frame.intrinsics, frame_id="grey")
    retries = http.stats.retries
    cases: list[tuple[Callable[[], Any], int, str, str]] = [
        (
            lambda: http.enrol("navy", [(frame, np.zeros_like(person_mask))]),
            422,
            "bad_example",
            "mask is empty",
        ),
        (lambda: http.enrol("navy", [(frame, 7)]), 422, "bad_example", "domain 7 does not exist"),
        (lambda: http.enrol("navy", [(frame, person_mask[:-1])]), 422, "bad_example", "registered"),
        # the multipart form pairs the i-th depth, colour and mask: a frame without colour leaves
        # the colours one short, which the service refuses as a malformed form
        (lambda: http.enrol("navy", [(grey, person_mask)]), 400, "bad_request", "0 color"),
        (lambda: http.enrol("Navy", [(frame, person_mask)]), 400, "bad_name", "a-z, 0-9"),
        (lambda: http.enrol("navy", [(frame, person_mask)], threshold=2), 400, "bad_request", "threshold"),
    ]
    for call, status, code, words in cases:
        with pytest.raises(RequestRejected) as info:
            call()
        assert (info.value.status, info.value.code) == (status, code), info.value
        assert words in info.value.message, info.value
    assert http.stats.retries == retries and http.targets() == []
    # arguments the client cannot send are refused before any request
    for args, words in [
        (("navy", []), "at least one example"),
        (("navy", [(frame, 0), (frame, person_mask)]), "either masks or domain ids"),
        (("navy", [(frame, person_mask[None])]), "shape (H, W)"),
        (("navy", [(frame, True)]), "shape (H, W)"),
        (("navy", [frame]), "expected (frame, mask)"),
        (("a/b", [(frame, 0)]), "without '/'"),
    ]:
        with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
            http.enrol(*args)


_ENROLLED = {
    "target": {
        "name": "navy",
        "threshold": 0.65,
        "fuzziness": 2.0,
        "fixed": False,
        "n_positives": 1,
        "negatives": {"given": 0, "same_frame_humans": 0, "generic": 152},
        "date": "2025-01-01T00:00:00Z",
        "provenance": {},
    },
    "replaced": False,
    "warnings": [],
    "timings": {"examples_ms": 1.0, "training_ms": 0.1, "total_ms": 1.2},
}


def test_http_enrolment_retries_503_but_never_4xx(paint: Paint, person_mask: np.ndarray) -> None:
    answers: list[httpx.Response] = []
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return answers.pop(0)

    busy = {"error": {"code": "busy", "message": "busy"}, "frame_id": None}
    bad = {"error": {"code": "bad_example", "message": "mask is empty"}, "frame_id": None}
    with HttpClient("http://svc/fcm", transport=httpx.MockTransport(handler), retries=3) as client:
        answers[:] = [httpx.Response(503, json=busy, headers={"Retry-After": "0.01"})] * 2
        answers.append(httpx.Response(200, json=_ENROLLED))
        assert client.enrol("navy", [(paint(NAVY), person_mask)]).target.n_positives == 1
        assert len(seen) == 3 and client.stats.retries == 2
        assert seen[0].url.path == "/fcm/v1/targets/navy"
        assert seen[0].headers["content-type"].startswith("multipart/form-data")
        seen.clear()
        answers[:] = [httpx.Response(422, json=bad), httpx.Response(200, json=_ENROLLED)]
        with pytest.raises(RequestRejected, match="bad_example"):
            client.enrol_by_reference("navy", [("http", "f", 0)])
        assert len(seen) == 1 and json.loads(seen[0].content) == reference_body([("http", "f", 0)])
        seen.clear()
        answers[:] = [httpx.Response(503, json=busy)] * 4
        client.backoff = 0.001
        with pytest.raises(ServiceBusy):
            client.targets()
        assert len(seen) == 4


def test_http_a_resent_delete_that_finds_the_target_gone_counts_as_deleted() -> None:
    calls: list[str] = []
    gone = {"error": {"code": "not_found", "message": "no target 'navy'"}, "frame_id": None}

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(request.method)
        if len(calls) == 1:  # the service deleted it, but the answer never arrived
            raise httpx.RemoteProtocolError("Server disconnected without sending a response.")
        return httpx.Response(404, json=gone)

    with HttpClient("http://svc", transport=httpx.MockTransport(handler), retries=2, backoff=0.001) as client:
        client.delete_target("navy")
        assert calls == ["DELETE", "DELETE"]
        calls[:] = ["(first attempt done)"]  # a 404 to the first attempt is still an error
        with pytest.raises(RequestRejected, match="not_found"):
            client.delete_target("navy")


def test_http_client_refuses_a_malformed_url_with_a_value_error() -> None:
    with pytest.raises(ValueError, match="not a service URL"):
        HttpClient("http://host:notaport")


# --------------------------------------------------------------------------------------------
# Zenoh
# --------------------------------------------------------------------------------------------


def test_zenoh_enrol_with_a_mask_and_with_a_domain_id(
    clients: tuple[HttpClient, ZenohSender], paint: Paint, rough_mask: np.ndarray, person_mask: np.ndarray
) -> None:
    http, sender = clients
    result = sender.enrol("navy", [(paint(NAVY, 0, "z-navy-0"), rough_mask)], timeout=WAIT)
    assert result.name == "navy" and not result.replaced and result.target.negatives == NO_NEGATIVES_GIVEN
    (record,) = result.target.provenance["examples"]
    assert record["selected_by"] == "mask" and record["frame_id"] == "z-navy-0"
    assert {k: record[k] for k in ("mask_pixels", "overlap_pixels")} == _counts(rough_mask, person_mask)
    assert [t.name for t in http.targets()] == ["navy"]
    # the next result carries the target: request/reply, and published
    assert sender.detect(paint(NAVY, 1, "z-navy-1"), timeout=WAIT).domains[0].targets["navy"][1]
    fid = sender.send(paint(NAVY, 2, "z-navy-2"))
    published = sender.wait_result(fid, WAIT).raise_for_error().domains[0]
    assert published.target_name == "navy" and published.is_target

    # a domain id, and masks and domain ids mixed (each frame carries its own intrinsics)
    red = sender.enrol("red", [(paint(RED, 0, "z-red-0"), 0)], negatives=[(paint(NAVY, 0), person_mask)])
    assert red.target.negatives == {"given": 1, "same_frame_humans": 0, "generic": 0}
    assert [r["selected_by"] for r in red.target.provenance["examples"]] == ["domain_id", "mask"]
    assert [t.name for t in http.targets()] == ["navy", "red"]
    # the Zenoh listing is the HTTP one (TargetInfo compares by identity: compare the fields)
    assert [asdict(t) for t in sender.targets(timeout=WAIT)] == [asdict(t) for t in http.targets()]
    found = sender.detect(paint(RED, 3, "z-red-3"), timeout=WAIT).domains[0]
    assert found.target_name == "red" and found.targets["red"][1] and not found.targets["navy"][1]


def test_zenoh_enrol_by_reference_after_a_detection_then_delete(
    clients: tuple[HttpClient, ZenohSender], paint: Paint
) -> None:
    http, sender = clients
    seen = sender.detect(paint(NAVY, 0, "zr-0"), timeout=WAIT)
    result = sender.enrol_by_reference("navy", [(sender.robot, seen.frame_id, seen.humans[0].id)])
    (record,) = result.target.provenance["examples"]
    assert (record["selected_by"], record["robot"], record["frame_id"]) == ("reference", "r1", "zr-0")
    assert sender.detect(paint(NAVY, 1, "zr-1"), timeout=WAIT).domains[0].is_target
    with pytest.raises(RequestRejected) as info:
        sender.enrol_by_reference("navy", [("r1", "never-sent", 0)])
    assert (info.value.status, info.value.code) == (None, "unknown_frame")

    assert sender.delete_target("navy") is None
    assert http.targets() == []
    assert sender.detect(paint(NAVY, 2, "zr-2"), timeout=WAIT).domains[0].targets == {}
    with pytest.raises(RequestRejected) as info:
        sender.delete_target("navy")
    assert info.value.code == "not_found" and "navy" in info.value.message


def test_zenoh_bad_examples_raise_the_services_errors(
    clients: tuple[HttpClient, ZenohSender], paint: Paint, person_mask: np.ndarray
) -> None:
    http, sender = clients
    frame = paint(NAVY, 0, "zbad")
    grey = CapturedFrame(depth=frame.depth, intrinsics=frame.intrinsics, frame_id="zgrey")
    for name, example, code, words in [
        ("navy", (frame, np.zeros_like(person_mask)), "bad_example", "mask is empty"),
        ("navy", (frame, 7), "bad_example", "domain 7 does not exist"),
        ("navy", (grey, person_mask), "bad_example", "no colour image"),
        ("navy", (frame, person_mask[:-1]), "bad_request", "the frame has 307200 pixels"),
        ("Navy", (frame, person_mask), "bad_name", "a-z, 0-9"),
    ]:
        with pytest.raises(RequestRejected) as info:
            sender.enrol(name, [example], timeout=WAIT)
        assert info.value.code == code and words in info.value.message, info.value
        assert info.value.status is None
    assert http.targets() == []


def test_zenoh_enrolment_without_a_service_times_out(paint: Paint) -> None:
    lonely = f"tcp/127.0.0.1:{free_port()}"
    with ZenohSender("lonely", listen=[lonely], overrides=NO_SCOUTING) as sender:
        start = time.monotonic()
        with pytest.raises(DetectTimeout):
            sender.enrol("navy", [(paint(NAVY), 0)], timeout=0.2)
        with pytest.raises(DetectTimeout):
            sender.delete_target("navy", timeout=0.2)
        assert time.monotonic() - start < 5.0


# --------------------------------------------------------------------------------------------
# one codec on both sides
# --------------------------------------------------------------------------------------------


def test_the_service_decodes_the_clients_enrolment_payload(paint: Paint, person_mask: np.ndarray) -> None:
    from service import targets
    from service.frames import frame_from_wire

    frame = paint(NAVY, 0, "codec")
    examples = enrol_examples([(frame, person_mask)], [(frame, 3)])
    data = encode_enrolment(
        [(e.frame.to_wire(), e.mask, e.domain_id, e.role) for e in examples], threshold=0.6
    )
    decoded, threshold = targets.decode_enrolment(
        data, lambda raw: frame_from_wire(raw, max_bytes=1 << 26, max_pixels=1 << 22)
    )
    assert threshold == 0.6 and [(e.role, e.domain_id) for e in decoded] == [
        ("positive", None),
        ("negative", 3),
    ]
    assert decoded[0].mask is not None and np.array_equal(decoded[0].mask != 0, person_mask)
    assert np.array_equal(decoded[0].frame.color, frame.color) and decoded[1].frame.frame_id == "codec"


# --------------------------------------------------------------------------------------------
# real clothing (../shared/data)
# --------------------------------------------------------------------------------------------


@pytest.mark.shared_data
def test_http_enrol_a_pennfudan_person_and_find_them_not_their_companion(
    data_root: Path, clients: tuple[HttpClient, ZenohSender], paint: Paint, rough_mask: np.ndarray
) -> None:
    from service.targets import pennfudan_person_pixels

    # PennPed00069 person 1 (navy polo) walks on in PennPed00070 (person 1) beside person 2 of
    # both (grey T-shirt): labelled by looking, see tests/test_targets.py
    persons = dict(pennfudan_person_pixels(data_root, ["PennPed00069", "PennPed00070"]))
    http, sender = clients
    http.enrol("polo", [(paint(persons["PennPed00069:1"], 0, "pf-69-1"), rough_mask)])
    later = http.detect(paint(persons["PennPed00070:1"], 1, "pf-70-1")).domains[0]
    companion = sender.detect(paint(persons["PennPed00070:2"], 2, "pf-70-2"), timeout=WAIT).domains[0]
    assert later.is_target and later.target_name == "polo", later.targets
    assert companion.is_human and not companion.is_target, companion.targets
