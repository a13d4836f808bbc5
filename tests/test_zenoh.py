"""The Zenoh front end against real Zenoh sessions on loopback.

Every test opens its own sessions on a free TCP port with scouting off (no multicast, no
gossip), so tests neither see each other nor the network.  Nothing sleeps to synchronise:
publishers wait for their matching status, results are read from queues with timeouts, and
a gated detector makes the latest-frame-wins and busy cases deterministic.
"""

from __future__ import annotations

import json
import os
import queue
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from fixture_frames import office_frame
from servers import front_options

from client import wire
from service.core.detector import Detector
from service.core.frame import FloorPlane, Frame
from service.core.io import frame_from_pcd
from service.core.loading import load_detector
from service.core.results import Detection, detection_to_dict
from service.metrics import ServiceMetrics
from service.settings import Settings
from service.zenoh_front import LatestFrameSlots, Offer, ZenohFront, ZenohOptions, zenoh_config

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

FIXTURES = Path(__file__).resolve().parent / "fixtures"
REPO = Path(__file__).resolve().parents[1]
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0  # seconds any single wait may take before the test fails


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_session(mode: str, *, connect: list[str] = (), listen: list[str] = ()) -> zenoh.Session:  # type: ignore[assignment]
    return zenoh.open(zenoh_config(mode=mode, connect=connect, listen=listen, overrides=NO_SCOUTING))


def wait_matching(entity: Any, timeout: float = WAIT) -> None:
    """Wait until a publisher or querier sees a matching subscriber or queryable."""
    matched = threading.Event()

    def on_status(status: Any) -> None:
        if status.matching:
            matched.set()

    listener = entity.declare_matching_listener(on_status)
    try:
        status = entity.matching_status
        if (status if isinstance(status, bool) else status.matching) or matched.wait(timeout):
            return
        raise AssertionError(f"no match for {entity.key_expr} within {timeout} s")
    finally:
        listener.undeclare()


def encode(frame: Frame, frame_id: str | None = None) -> bytes:
    return wire.encode_frame(
        frame.depth,
        intrinsics=frame.intrinsics,
        color=frame.color,
        floor_plane=frame.floor,
        frame_id=frame.frame_id if frame_id is None else frame_id,
        timestamp=frame.timestamp,
    )


def without_timings(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if k != "timings"}


class Results:
    """A subscriber on ``<prefix>/<robot>/detections`` feeding a queue of decoded payloads."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.queue: queue.Queue[tuple[str, dict[str, Any]]] = queue.Queue()
        self.subscriber = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.queue.put((str(sample.key_expr), wire.decode_result(sample.payload.to_bytes())))

    def next(self, timeout: float = WAIT) -> dict[str, Any]:
        try:
            return self.queue.get(timeout=timeout)[1]
        except queue.Empty:
            raise AssertionError(f"no publication within {timeout} s") from None

    def until(self, frame_id: str, timeout: float = WAIT) -> list[dict[str, Any]]:
        """Every publication up to and including the one for ``frame_id``."""
        deadline = time.monotonic() + timeout
        seen = []
        while True:
            seen.append(self.next(max(0.01, deadline - time.monotonic())))
            if seen[-1].get("frame_id") == frame_id:
                return seen


class RecordingMetrics(ServiceMetrics):
    """The real metrics, also remembering every call so that tests can wait on them."""

    def __init__(self) -> None:
        super().__init__()
        self._cond = threading.Condition()
        self.calls: Counter[str] = Counter()
        self.errors: Counter[tuple[str, str]] = Counter()

    def _note(self, name: str) -> None:
        with self._cond:
            self.calls[name] += 1
            self._cond.notify_all()

    def frame_received(self, robot: str) -> None:
        super().frame_received(robot)
        self._note("received")

    def frame_dropped(self, robot: str, count: int = 1) -> None:
        super().frame_dropped(robot, count)
        self._note("dropped")

    def error(self, robot: str, reason: str) -> None:
        super().error(robot, reason)
        with self._cond:
            self.errors[(robot, reason)] += 1
        self._note("error")

    def result_published(self, robot: str, timings: Any) -> None:
        super().result_published(robot, timings)
        self._note("published")

    def wait_for(self, predicate: Callable[[Counter[str]], bool], timeout: float = WAIT) -> None:
        with self._cond:
            if not self._cond.wait_for(lambda: predicate(self.calls), timeout):
                raise AssertionError(f"metrics never reached the expected state: {dict(self.calls)}")


class GatedDetector:
    """The real detector, held at the gate until the test opens it (``entered`` signals arrival)."""

    def __init__(self, detector: Detector) -> None:
        self.detector = detector
        self.gate = threading.Event()
        self.entered = threading.Semaphore(0)

    def detect(self, frame: Frame, *, floor_prior: FloorPlane | None = None) -> Detection:
        self.entered.release()
        if not self.gate.wait(WAIT):
            raise AssertionError("the gate was never opened")
        return self.detector.detect(frame, floor_prior=floor_prior)

    def wait_entered(self, timeout: float = WAIT) -> None:
        assert self.entered.acquire(timeout=timeout), "no frame reached the detector"


def close_within(front: ZenohFront, timeout: float) -> float:
    """Close ``front`` in a thread; fail (rather than hang) if it takes more than ``timeout``."""
    start = time.monotonic()
    closer = threading.Thread(target=front.close, daemon=True)
    closer.start()
    closer.join(timeout)
    assert not closer.is_alive(), f"ZenohFront.close() did not return within {timeout} s"
    return time.monotonic() - start


# --------------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def detector() -> Detector:
    return load_detector()


@pytest.fixture(scope="module")
def office() -> Frame:
    return office_frame("office1")


@pytest.fixture(scope="module")
def person() -> Frame:
    return frame_from_pcd(FIXTURES / "person.pcd", frame_id="person.pcd")


@pytest.fixture()
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def peer_options(endpoint: str, **settings: Any) -> ZenohOptions:
    front: ZenohOptions = front_options(endpoint, **settings)
    return front


@pytest.fixture()
def serve(endpoint: str) -> Iterator[Callable[..., tuple[ZenohFront, RecordingMetrics]]]:
    """Start a front end (peer, listening on ``endpoint``) and close it at the end of the test."""
    fronts: list[ZenohFront] = []

    def start(det: Any, options: ZenohOptions | None = None) -> tuple[ZenohFront, RecordingMetrics]:
        metrics = RecordingMetrics()
        front = ZenohFront(det, options or peer_options(endpoint), metrics)
        fronts.append(front)
        front.start()
        assert front.is_up
        return front, metrics

    yield start
    for front in fronts:
        close_within(front, 10.0)
        assert not front.is_up


# --------------------------------------------------------------------------------------------
# unit: the slots
# --------------------------------------------------------------------------------------------


def test_slots_keep_only_the_newest_frame_per_robot() -> None:
    slots = LatestFrameSlots(max_robots=2)
    assert slots.offer("a", 1) is Offer.QUEUED
    assert slots.offer("a", 2) is Offer.REPLACED
    assert slots.offer("b", 10) is Offer.QUEUED
    assert slots.offer("c", 100) is Offer.REFUSED  # two robots hold slots already
    assert slots.take(0) == ("a", 2)
    assert slots.offer("a", 3) is Offer.QUEUED  # pending while a is in flight...
    assert slots.take(0) == ("b", 10)
    assert slots.take(0) is None  # ...but a is busy, so nothing is ready
    slots.done("b")
    assert len(slots) == 1 and slots.offer("c", 101) is Offer.QUEUED
    slots.done("a")  # a goes to the back of the line, after c
    assert slots.take(0) == ("c", 101)
    assert slots.take(0) == ("a", 3)
    slots.done("a")
    slots.done("c")
    assert len(slots) == 0 and slots.pending == 0
    slots.offer("a", 4)
    assert slots.close() == 1 and slots.take(0) is None and slots.offer("a", 5) is Offer.CLOSED


def test_options_from_settings_and_prefix_checks(tmp_path: Path) -> None:
    conf = tmp_path / "zenoh.json5"
    conf.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7447"] } }')
    settings = Settings(zenoh_config=conf, zenoh_listen="tcp/127.0.0.1:7448", key_prefix="site1/fcm")
    options = ZenohOptions.from_settings(settings)
    assert options.mode is None and options.config_file == conf and options.prefix == "site1/fcm"
    config = zenoh_config(mode=options.mode, listen=options.listen, config_file=options.config_file)
    assert json.loads(config.get_json("mode")) == "client"  # the file's mode survives
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7448"]
    assert json.loads(zenoh_config().get_json("mode")) == "peer"
    for bad in ("", "fcm/", "fcm/*", "a//b", "/fcm"):
        with pytest.raises(ValueError, match="prefix"):
            Settings(key_prefix=bad)


# --------------------------------------------------------------------------------------------
# (a) peer to peer, real frames
# --------------------------------------------------------------------------------------------


def test_peer_publisher_gets_results_equal_to_the_detector(
    serve: Any, endpoint: str, detector: Detector, office: Frame, person: Frame
) -> None:
    front, metrics = serve(detector)
    with open_session("peer", connect=[endpoint]) as robot:
        results = Results(robot, "fcm/r1/detections")
        publisher = robot.declare_publisher("fcm/r1/frame", congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matching(publisher)
        for frame in (office, person):
            publisher.put(encode(frame))
            got = results.next()
            expected = detection_to_dict(detector.detect(frame))
            assert got["frame_id"] == frame.frame_id
            assert without_timings(got) == without_timings(expected)
            assert got["timings"]["total_ms"] > 0
        assert len(got["domains"]) > 0  # a real result, not an empty one
    assert front.stats.results_published == 2 and not front.stats.errors
    metrics.wait_for(lambda c: c["published"] == 2)
    text = metrics.render().decode()
    assert 'fcm_people_results_published_total{robot="r1"} 2.0' in text


def test_robots_are_told_apart_by_their_key(
    serve: Any, endpoint: str, detector: Detector, person: Frame
) -> None:
    serve(detector)
    with open_session("peer", connect=[endpoint]) as session:
        results = Results(session, "fcm/*/detections")
        for robot in ("alpha", "beta"):
            publisher = session.declare_publisher(
                f"fcm/{robot}/frame", congestion_control=zenoh.CongestionControl.BLOCK
            )
            wait_matching(publisher)
            publisher.put(encode(person, frame_id=f"{robot}-1"))
        got = [results.queue.get(timeout=WAIT) for _ in range(2)]
        assert {(key, r["frame_id"]) for key, r in got} == {
            ("fcm/alpha/detections", "alpha-1"),
            ("fcm/beta/detections", "beta-1"),
        }


def test_config_file_and_settings_drive_the_session(
    tmp_path: Path, endpoint: str, detector: Detector, person: Frame
) -> None:
    conf = tmp_path / "service.json5"
    conf.write_text(
        textwrap.dedent(
            """\
            {
              // as an operator would write it: peer, scouting off, one listener
              mode: "peer",
              listen: { endpoints: ["ENDPOINT"] },
              scouting: { multicast: { enabled: false }, gossip: { enabled: false } },
            }
            """
        ).replace("ENDPOINT", endpoint)
    )
    settings = Settings(zenoh_config=conf, key_prefix="site1/fcm")
    with (
        ZenohFront(detector, settings, ServiceMetrics()) as front,
        open_session("peer", connect=[endpoint]) as s,
    ):
        assert front.is_up
        results = Results(s, "site1/fcm/r7/detections")
        publisher = s.declare_publisher(
            "site1/fcm/r7/frame", congestion_control=zenoh.CongestionControl.BLOCK
        )
        wait_matching(publisher)
        publisher.put(encode(person))
        assert results.next()["frame_id"] == "person.pcd"
    assert not front.is_up


# --------------------------------------------------------------------------------------------
# (b) a Python router between client sessions
# --------------------------------------------------------------------------------------------


def test_service_and_robot_as_clients_of_a_router(endpoint: str, detector: Detector, person: Frame) -> None:
    with open_session("router", listen=[endpoint]):
        with ZenohFront(detector, front_options(endpoint, mode="client"), RecordingMetrics()) as front:
            with open_session("client", connect=[endpoint]) as robot:
                results = Results(robot, "fcm/r2/detections")
                publisher = robot.declare_publisher(
                    "fcm/r2/frame", congestion_control=zenoh.CongestionControl.BLOCK
                )
                wait_matching(publisher)
                publisher.put(encode(person, frame_id="via-router"))
                got = results.next()
                assert got["frame_id"] == "via-router"
                assert without_timings(got) == without_timings(
                    detection_to_dict(detector.detect(person)) | {"frame_id": "via-router"}
                )

                querier = robot.declare_querier("fcm/r2/detect", timeout=WAIT)
                wait_matching(querier)
                replies = list(querier.get(payload=encode(person, frame_id="q-router")))
                assert len(replies) == 1 and replies[0].ok is not None
                assert wire.decode_result(replies[0].ok.payload.to_bytes())["frame_id"] == "q-router"
            close_within(front, 10.0)


# --------------------------------------------------------------------------------------------
# (c) request/reply
# --------------------------------------------------------------------------------------------


def test_queryable_answers_with_the_result(
    serve: Any, endpoint: str, detector: Detector, office: Frame
) -> None:
    front, metrics = serve(detector)
    with open_session("peer", connect=[endpoint]) as robot:
        querier = robot.declare_querier("fcm/r3/detect", timeout=WAIT)
        wait_matching(querier)
        replies = list(querier.get(payload=encode(office, frame_id="q1")))
    assert len(replies) == 1
    sample = replies[0].ok
    assert sample is not None and str(sample.key_expr) == "fcm/r3/detect"
    got = wire.decode_result(sample.payload.to_bytes())
    expected = detection_to_dict(detector.detect(office)) | {"frame_id": "q1"}
    assert without_timings(got) == without_timings(expected)
    assert front.stats.queries_answered == 1
    metrics.wait_for(lambda c: c["published"] == 1)


def test_a_wildcard_query_is_refused(serve: Any, endpoint: str, detector: Detector, person: Frame) -> None:
    serve(detector)
    with open_session("peer", connect=[endpoint]) as robot:
        querier = robot.declare_querier("fcm/*/detect", timeout=WAIT)
        wait_matching(querier)
        replies = list(querier.get(payload=encode(person)))
    assert len(replies) == 1 and replies[0].err is not None
    assert wire.decode_result(replies[0].err.payload.to_bytes())["error"]["code"] == "bad_request"


def test_queries_beyond_the_backlog_get_busy(
    serve: Any, endpoint: str, detector: Detector, person: Frame
) -> None:
    gated = GatedDetector(detector)
    options = peer_options(endpoint, workers=1, max_inflight=1)  # one query thread, a backlog of 1
    _, metrics = serve(gated, options)
    with open_session("peer", connect=[endpoint]) as robot:
        querier = robot.declare_querier("fcm/r4/detect", timeout=WAIT)
        wait_matching(querier)
        replies: queue.Queue[tuple[str, Any]] = queue.Queue()

        def ask(name: str) -> None:
            querier.get(
                lambda reply, name=name: replies.put((name, reply)), payload=encode(person, frame_id=name)
            )

        ask("running")
        gated.wait_entered()  # the only worker holds the first query
        ask("waiting")  # fills the backlog of one
        ask("refused")
        name, reply = replies.get(timeout=WAIT)
        assert name == "refused" and reply.err is not None
        error = wire.decode_result(reply.err.payload.to_bytes())
        assert error["error"]["code"] == "busy"
        gated.gate.set()
        answered = {replies.get(timeout=WAIT)[0] for _ in range(2)}
        assert answered == {"running", "waiting"}
    assert metrics.errors[("r4", "busy")] == 1


# --------------------------------------------------------------------------------------------
# (d) malformed frames
# --------------------------------------------------------------------------------------------


def test_malformed_frames_get_errors_and_the_service_keeps_working(
    serve: Any, endpoint: str, detector: Detector, person: Frame
) -> None:
    front, metrics = serve(detector)
    blank = np.zeros((48, 64), np.uint16)  # decodes, but has no depth reading at all
    cases = [
        (b"not a frame", "bad_frame", None),
        (encode(person)[:-1], "bad_frame", None),  # truncated
        (wire.encode_frame(blank, intrinsics=(50, 50, 32, 24), frame_id="blank"), "bad_frame", "blank"),
        (  # the floor plane passes through the camera: rejected by FloorPlane, not the codec
            wire.encode_frame(
                person.depth, intrinsics=person.intrinsics, floor_plane=(0, -1, 0, 0), frame_id="floor"
            ),
            "bad_frame",
            "floor",
        ),
    ]
    with open_session("peer", connect=[endpoint]) as robot:
        results = Results(robot, "fcm/r5/detections")
        publisher = robot.declare_publisher("fcm/r5/frame", congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matching(publisher)
        for payload, code, frame_id in cases:
            publisher.put(payload)
            got = results.next()
            assert wire.is_error(got), got
            assert got["error"]["code"] == code and got["frame_id"] == frame_id
            assert got["error"]["message"]
        publisher.put(encode(person, frame_id="after-errors"))
        assert results.next()["frame_id"] == "after-errors"

        querier = robot.declare_querier("fcm/r5/detect", timeout=WAIT)
        wait_matching(querier)
        for payload, code, frame_id in cases:
            (reply,) = list(querier.get(payload=payload))
            assert reply.err is not None
            error = wire.decode_result(reply.err.payload.to_bytes())
            assert error["error"]["code"] == code and error["frame_id"] == frame_id
        (reply,) = list(querier.get())  # no payload at all
        assert reply.err is not None
        assert wire.decode_result(reply.err.payload.to_bytes())["error"]["code"] == "bad_request"
        (reply,) = list(querier.get(payload=encode(person, frame_id="q-after")))
        assert reply.ok is not None
    assert front.is_up
    assert metrics.errors[("r5", "bad_frame")] == 8 and metrics.errors[("r5", "bad_request")] == 1
    assert 'fcm_people_errors_total{reason="bad_frame",robot="r5"} 8.0' in metrics.render().decode()


def test_an_unexpected_detector_error_is_counted_and_does_not_kill_the_worker(
    serve: Any, endpoint: str, detector: Detector, person: Frame
) -> None:
    class Flaky:
        calls = 0

        def detect(self, frame: Frame, *, floor_prior: FloorPlane | None = None) -> Detection:
            Flaky.calls += 1
            if Flaky.calls <= 3:  # more failures than workers
                raise RuntimeError("boom")
            return detector.detect(frame, floor_prior=floor_prior)

    front, metrics = serve(Flaky())
    with open_session("peer", connect=[endpoint]) as robot:
        results = Results(robot, "fcm/r6/detections")
        publisher = robot.declare_publisher("fcm/r6/frame", congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matching(publisher)
        for i in range(3):
            publisher.put(encode(person, frame_id=f"fail-{i}"))
            metrics.wait_for(lambda c, i=i: c["error"] == i + 1)
        publisher.put(encode(person, frame_id="ok"))
        assert results.next()["frame_id"] == "ok"
    assert metrics.errors[("r6", "internal")] == 3 and front.is_up


# --------------------------------------------------------------------------------------------
# (e) latest frame wins
# --------------------------------------------------------------------------------------------


def test_a_burst_keeps_only_the_newest_frame(
    serve: Any, endpoint: str, detector: Detector, office: Frame
) -> None:
    gated = GatedDetector(detector)
    front, metrics = serve(gated, peer_options(endpoint, workers=2, max_robots=4))
    burst = 50
    frames = [encode(office, frame_id=f"burst-{i}") for i in range(burst)]
    with open_session("peer", connect=[endpoint]) as robot:
        results = Results(robot, "fcm/r8/detections")
        publisher = robot.declare_publisher("fcm/r8/frame", congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matching(publisher)
        publisher.put(frames[0])
        gated.wait_entered()  # burst-0 is being processed and holds the detector
        for payload in frames[1:]:
            publisher.put(payload)
        metrics.wait_for(lambda c: c["received"] == burst)
        # Everything but the newest waiting frame was dropped; one robot holds one slot.
        assert front.stats.frames_dropped == burst - 2
        assert front._slots.pending == 1 and len(front._slots) == 1
        gated.gate.set()
        seen = results.until(f"burst-{burst - 1}")
        assert [r["frame_id"] for r in seen] == ["burst-0", f"burst-{burst - 1}"]
        # the robot's first frame left its floor in the robot's track: the newest frame's floor
        # was fitted near it, as here
        first = detector.detect(office)
        assert first.floor is not None and first.floor.plane is not None
        newest = detector.detect(office, floor_prior=FloorPlane(*first.floor.plane))
        assert without_timings(seen[-1]) == without_timings(
            detection_to_dict(newest) | {"frame_id": f"burst-{burst - 1}"}
        )
    metrics.wait_for(lambda c: c["published"] == 2)
    assert metrics.calls["dropped"] == burst - 2
    assert len(front._slots) == 0  # the robot's slot is released once it is idle
    assert 'fcm_people_frames_dropped_total{robot="r8"} 48.0' in metrics.render().decode()


def test_unbounded_fleets_are_refused_beyond_max_robots(
    serve: Any, endpoint: str, detector: Detector, person: Frame
) -> None:
    gated = GatedDetector(detector)
    _, metrics = serve(gated, peer_options(endpoint, workers=1, max_robots=2))
    with open_session("peer", connect=[endpoint]) as session:
        results = Results(session, "fcm/*/detections")
        publishers = {}
        for robot in ("a", "b", "c"):
            publishers[robot] = session.declare_publisher(
                f"fcm/{robot}/frame", congestion_control=zenoh.CongestionControl.BLOCK
            )
            wait_matching(publishers[robot])
        publishers["a"].put(encode(person, frame_id="a"))
        gated.wait_entered()  # a in flight
        publishers["b"].put(encode(person, frame_id="b"))  # b pending: two slots taken
        metrics.wait_for(lambda c: c["received"] == 2)
        publishers["c"].put(encode(person, frame_id="c"))
        key, refused = results.queue.get(timeout=WAIT)
        assert key == "fcm/c/detections" and refused["error"]["code"] == "too_many_robots"
        gated.gate.set()
        done = {results.queue.get(timeout=WAIT)[1]["frame_id"] for _ in range(2)}
        assert done == {"a", "b"}
    assert metrics.errors[("c", "too_many_robots")] == 1


# --------------------------------------------------------------------------------------------
# (f) shutdown never hangs
# --------------------------------------------------------------------------------------------


def test_close_is_prompt_idempotent_and_survives_a_busy_worker(
    serve: Any, endpoint: str, detector: Detector, person: Frame
) -> None:
    gated = GatedDetector(detector)
    front, _ = serve(gated)
    with open_session("peer", connect=[endpoint]) as robot:
        publisher = robot.declare_publisher("fcm/r9/frame", congestion_control=zenoh.CongestionControl.BLOCK)
        querier = robot.declare_querier("fcm/r9/detect", timeout=WAIT)
        wait_matching(publisher)
        wait_matching(querier)
        publisher.put(encode(person))
        gated.wait_entered()  # a worker is stuck in the detector
        replies: queue.Queue[Any] = queue.Queue()
        querier.get(replies.put, payload=encode(person, frame_id="pending"))
        gated.wait_entered()  # and a query worker too
        front.close(timeout=1.0)  # bounded even though both are still inside detect()
        assert not front.is_up
        close_within(front, 5.0)  # a second close is a no-op
        gated.gate.set()  # the stuck workers finish into a closed session without raising


def _run_child(code: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    try:
        return subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env, cwd=REPO
        )
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"the process did not exit within {timeout} s: {exc.stderr!r}") from None


_CHILD = """
import sys, threading, time
import zenoh
from client import wire
from service.core.io import frame_from_pcd
from service.core.loading import load_detector
from service.settings import Settings
from service.zenoh_front import ZenohFront, ZenohOptions, zenoh_config

ep = sys.argv[1] if len(sys.argv) > 1 else "{endpoint}"
off = {{"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}}
settings = Settings(zenoh_mode="peer", zenoh_listen=[ep])
front = ZenohFront(load_detector(), ZenohOptions.from_settings(settings, config_overrides=off))
front.start()
frame = frame_from_pcd("tests/fixtures/person.pcd", frame_id="child")
got = threading.Event()
robot = zenoh.open(zenoh_config(mode="peer", connect=[ep], overrides=off))
robot.declare_subscriber("fcm/c/detections", lambda s: got.set())
pub = robot.declare_publisher("fcm/c/frame", congestion_control=zenoh.CongestionControl.BLOCK)
matched = threading.Event()
listener = pub.declare_matching_listener(lambda st: st.matching and matched.set())
assert pub.matching_status.matching or matched.wait(20), "no match"
pub.put(wire.encode_frame(frame.depth, intrinsics=frame.intrinsics, color=frame.color, frame_id="child"))
assert got.wait(20), "no result"
robot.close()
t = time.monotonic()
{ending}
print("closed in", time.monotonic() - t)
"""


@pytest.mark.parametrize("ending", ["front.close()", "pass  # rely on the atexit safety net"])
def test_a_process_with_the_front_end_exits_promptly(endpoint: str, ending: str) -> None:
    child = _run_child(_CHILD.format(endpoint=endpoint, ending=ending))
    assert child.returncode == 0, child.stderr
    assert "closed in" in child.stdout


def test_each_robots_floor_is_tracked_and_is_the_prior_of_its_next_fit(
    serve: Any, endpoint: str, detector: Detector, office: Frame
) -> None:
    """office1's floor is a 4 % patch: a fit near the tracked plane lands elsewhere than a fit on
    its own, which shows the prior at work; another robot starts on its own."""
    front, _ = serve(detector)
    alone = detector.detect(office)
    assert alone.floor is not None and alone.floor.source == "fitted" and alone.floor.plane is not None
    tracked = detector.detect(office, floor_prior=FloorPlane(*alone.floor.plane))
    assert tracked.floor is not None and tracked.floor.plane != alone.floor.plane
    with open_session("peer", connect=[endpoint]) as robot:
        results: queue.Queue[dict[str, Any]] = queue.Queue()
        robot.declare_subscriber(
            "fcm/*/detections", lambda s: results.put(wire.decode_result(s.payload.to_bytes()))
        )
        publishers = {name: robot.declare_publisher(f"fcm/{name}/frame") for name in ("r1", "r2")}
        wait_matching(publishers["r1"])
        wait_matching(publishers["r2"])
        floors = []
        for name, frame_id in (("r1", "a"), ("r1", "b"), ("r2", "c")):
            publishers[name].put(
                wire.encode_frame(office.depth, intrinsics=office.intrinsics.as_tuple(), frame_id=frame_id)
            )
            result = results.get(timeout=WAIT)
            assert result["frame_id"] == frame_id
            floors.append(result["floor"])
    plane = [round(v, 6) for v in alone.floor.plane]
    assert floors[0] == {"plane": plane, "source": "fitted"}  # r1's first frame: on its own
    assert floors[1] == {
        "plane": [round(v, 6) for v in tracked.floor.plane],
        "source": "fitted",
    }  # near r1's track
    assert floors[2] == floors[0]  # r2 has no track yet
    assert front.floors is not None and len(front.floors) == 2


def test_robot_names_are_one_plain_key_chunk_and_not_the_services_own(detector: Detector) -> None:
    from servers import front_options

    front = ZenohFront(detector, front_options("tcp/127.0.0.1:1"))  # never started
    assert front._robot_of("fcm/r1/frame", "frame") == "r1"
    # "http" holds the HTTP detections (recent frames, metrics, live view): no robot takes it over
    for key in ("fcm/http/frame", "fcm/*/frame", "fcm/a/b/frame", "other/r1/frame"):
        assert front._robot_of(key, "frame") is None, key
