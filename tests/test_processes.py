"""Detection in worker processes (``detect_processes`` > 0, :mod:`service.processes`).

One real service for the whole module (uvicorn in a thread, Zenoh in peer mode on loopback,
two detection processes spawned once), with a robot's Zenoh session beside it.  The results
are compared with the threaded path (:func:`service.pipeline.run_detection` without
processes, with the service's current detector): the same JSON except the timings.  The last
tests kill workers and finally stop the service.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fixture_frames import office_frame
from servers import ThreadServer, copy_models, free_port, peer_settings

from client import wire
from service.app import create_app
from service.core.frame import Frame, FrameError
from service.core.io import frame_from_pcd
from service.frames import frame_from_upload, frame_to_wire
from service.pipeline import run_detection
from service.recent import RecentFrames
from service.settings import Settings
from service.targets import pennfudan_person_pixels
from service.targets.references import cached_features

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

zenoh = pytest.importorskip("zenoh")
from client.zenoh_sender import zenoh_config  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).resolve().parent / "fixtures"
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
OCTET = {"content-type": "application/octet-stream"}
TARGET, TARGET_LATER, COMPANION_LATER = "PennPed00069:1", "PennPed00070:1", "PennPed00069:2"
WAIT = 20.0


def without_timings(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if k != "timings"}


# --------------------------------------------------------------------------------------------
# fixtures: one service with two detection processes for the module
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def models_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return copy_models(tmp_path_factory.mktemp("processes"))


@pytest.fixture(scope="module")
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(scope="module")
def server(
    models_dir: Path, endpoint: str, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ThreadServer]:
    settings = peer_settings(models_dir, endpoint, tmp_path_factory.mktemp("zenoh"), detect_processes=2)
    with ThreadServer(create_app(settings)) as served:
        yield served


@pytest.fixture(scope="module")
def state(server: ThreadServer) -> Any:
    return server.app.state.service


@pytest.fixture(scope="module")
def http(server: ThreadServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=30) as client:
        yield client


@pytest.fixture(scope="module")
def session(server: ThreadServer, endpoint: str) -> Iterator[Any]:
    with zenoh.open(zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING)) as opened:
        yield opened


@pytest.fixture(scope="module")
def office() -> Frame:
    return office_frame("office1")


@pytest.fixture(scope="module")
def person() -> Frame:
    return frame_from_pcd(FIXTURES / "person.pcd", frame_id="person")


def threaded(state: Any, data: bytes, *, overlay: bool = False) -> Any:
    """What the threaded path (``detect_processes = 0``) gives for ``data`` now."""
    settings = state.settings
    return run_detection(
        data,
        "reference",
        detector=state.detector,
        recent=None,
        processes=None,
        max_bytes=settings.max_body_bytes,
        max_pixels=settings.max_frame_pixels,
        overlay=overlay,
    )


def query(session: Any, key: str, payload: bytes) -> dict[str, Any]:
    replies = list(session.get(key, payload=payload, timeout=WAIT))
    assert len(replies) == 1
    reply = replies[0]
    sample = reply.ok if reply.ok is not None else reply.err
    return dict(json.loads(sample.payload.to_bytes()))


class Subscription:
    def __init__(self, session: Any, key: str) -> None:
        self.results: list[dict[str, Any]] = []
        self.cond = threading.Condition()
        self.subscriber = session.declare_subscriber(key, self._on)

    def _on(self, sample: Any) -> None:
        with self.cond:
            self.results.append(json.loads(sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait(self, count: int) -> list[dict[str, Any]]:
        with self.cond:
            assert self.cond.wait_for(lambda: len(self.results) >= count, WAIT), self.results
            return list(self.results)


def publish(session: Any, robot: str, payload: bytes) -> None:
    session.put(f"fcm/{robot}/frame", payload, congestion_control=zenoh.CongestionControl.BLOCK)


# --------------------------------------------------------------------------------------------
# same results as the threads
# --------------------------------------------------------------------------------------------


def test_http_results_equal_the_threaded_path(state: Any, http: httpx.Client, office: Frame) -> None:
    assert state.processes is not None and len(state.processes.pids) == 2
    for frame in (office, replace(office, color=None, frame_id="grey"), replace(office, frame_id="")):
        data = frame_to_wire(frame)
        expected = threaded(state, data)
        r = http.post("/v1/detect", content=data, headers=OCTET)
        assert r.status_code == 200, r.text
        got = r.json()
        assert without_timings(got) == without_timings(json.loads(expected.result))
        assert set(got["timings"]) == set(expected.timings)
    png = http.post("/v1/detect?overlay=png", content=frame_to_wire(office), headers=OCTET)
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content == threaded(state, frame_to_wire(office), overlay=True).png
    files = {
        "depth": (FIXTURES / "office1_depth_mm.png").read_bytes(),
        "color": (FIXTURES / "office1_rgb.png").read_bytes(),
    }
    r = http.post("/v1/detect", files=files, data={"intrinsics": "525,525,320,240", "frame_id": "office1"})
    assert r.status_code == 200, r.text
    assert without_timings(r.json()) == without_timings(
        json.loads(threaded(state, frame_to_wire(office)).result)
    )
    # a multipart upload with the floor from the sensor pose: built here, detected in a worker
    fields = {"intrinsics": "525,525,320,240", "sensor_height": "0.74", "pitch": "12", "frame_id": "pose"}
    r = http.post("/v1/detect", files=files, data=fields)
    assert r.status_code == 200, r.text
    expected = run_detection(
        functools.partial(frame_from_upload, **files, **fields, max_pixels=1 << 24),
        "reference",
        detector=state.detector,
        recent=None,
        processes=None,
        max_bytes=1 << 24,
        max_pixels=1 << 24,
    )
    assert without_timings(r.json()) == without_timings(json.loads(expected.result))
    # bad frames: the same answers as the threads give
    truncated = frame_to_wire(office)[:100]
    r = http.post("/v1/detect", content=truncated, headers=OCTET)
    with pytest.raises(FrameError) as caught:
        threaded(state, truncated)
    assert r.status_code == 400 and r.json()["error"] == {"code": "bad_frame", "message": str(caught.value)}
    empty = wire.encode_frame(np.zeros((48, 64), np.uint16), intrinsics=(50, 50, 32, 24), frame_id="empty")
    r = http.post("/v1/detect", content=empty, headers=OCTET)
    assert r.status_code == 400 and "no reading" in r.json()["error"]["message"], r.text


def test_uploads_are_limited_as_uploads_not_by_their_internal_wire_copy(
    state: Any, http: httpx.Client, office: Frame
) -> None:
    # The 1.54 MB wire copy of an upload goes to the worker whatever the body limit (here 1 MB,
    # which the 0.6 MB of PNGs respect); only the pixel limit bounds it.
    files = {
        "depth": (FIXTURES / "office1_depth_mm.png").read_bytes(),
        "color": (FIXTURES / "office1_rgb.png").read_bytes(),
    }
    build = functools.partial(frame_from_upload, **files, intrinsics="525,525,320,240", max_pixels=1 << 24)
    kwargs: dict[str, Any] = {
        "detector": state.detector,
        "recent": None,
        "max_bytes": 1 << 20,
        "max_pixels": 1 << 24,
    }
    in_worker = run_detection(build, "reference", processes=state.processes, **kwargs)
    assert without_timings(json.loads(in_worker.result)) == without_timings(
        json.loads(run_detection(build, "reference", processes=None, **kwargs).result)
    )
    # ... while a raw wire body keeps its byte limit in both paths
    with pytest.raises(FrameError, match="limit"):
        run_detection(frame_to_wire(office), "reference", processes=state.processes, **kwargs)
    # a frame id the wire format cannot carry is a bad frame, not an internal error
    long_id = {"intrinsics": "525,525,320,240", "frame_id": "x" * 1100}
    r = http.post("/v1/detect", files=files, data=long_id)
    assert r.status_code == 400 and r.json()["error"]["code"] == "bad_frame", r.text
    assert "1024 bytes" in r.json()["error"]["message"]


def test_closing_answers_the_callers_waiting_for_a_worker(office: Frame) -> None:
    from service.processes import DetectionProcesses, WorkerFailed

    pool = DetectionProcesses(1, REPO / "models", task_timeout_s=20.0).start()
    data = frame_to_wire(office)
    answered: list[float] = []

    def caller() -> None:
        try:
            pool.detect(data)
        except WorkerFailed:
            pass
        answered.append(time.monotonic())

    callers = [threading.Thread(target=caller) for _ in range(4)]
    for thread in callers:
        thread.start()
    time.sleep(0.05)  # one detecting, three waiting for the one worker
    closed = time.monotonic()
    pool.close()
    for thread in callers:
        thread.join(30)
    assert len(answered) == 4
    # they are told at once, not after the 20 s they would otherwise wait for a free worker
    assert max(answered) - closed < 10.0, [round(t - closed, 2) for t in answered]


def test_zenoh_frames_and_queries_equal_the_threaded_path(
    state: Any, session: Any, office: Frame, person: Frame
) -> None:
    results = Subscription(session, "fcm/r1/detections")
    time.sleep(0.5)  # the subscriber's declaration reaching the service (no matching status here)
    frames = [office, person, replace(person, frame_id="")]
    for frame in frames:
        publish(session, "r1", frame_to_wire(frame))
        results.wait(frames.index(frame) + 1)  # one at a time: latest-frame-wins must not drop
    for got, frame in zip(results.wait(len(frames)), frames, strict=True):
        assert without_timings(got) == without_timings(
            json.loads(threaded(state, frame_to_wire(frame)).result)
        )
    got = query(session, "fcm/r2/detect", frame_to_wire(office))
    assert without_timings(got) == without_timings(json.loads(threaded(state, frame_to_wire(office)).result))
    bad = query(session, "fcm/r2/detect", b"FCMP" + b"\0" * 10)
    assert bad["error"]["code"] == "bad_frame"
    results.subscriber.undeclare()
    # frames with an id were kept for enrolment by reference under their robot
    recent = state.targets.recent
    assert recent.get("r1", "office1") is not None and recent.get("r2", "office1") is not None


def test_the_recent_frames_get_the_histograms_enrolment_would_compute(state: Any, person: Frame) -> None:
    mine, theirs = RecentFrames(4), RecentFrames(4)
    common = {"max_bytes": 1 << 24, "max_pixels": 1 << 24}
    colour = np.random.default_rng(3).integers(0, 256, (*person.shape, 3), dtype=np.uint8)
    data = frame_to_wire(replace(person, color=colour, frame_id="office1"))
    run_detection(data, "r", detector=state.detector, recent=mine, processes=state.processes, **common)
    run_detection(data, "r", detector=state.detector, recent=theirs, processes=None, **common)
    a, b = mine.get("r", "office1"), theirs.get("r", "office1")
    assert a is not None and b is not None and a.has_colour and len(a.domains) == len(b.domains)
    assert any(d.is_human for d in a.domains)
    for x, y in zip(a.domains, b.domains, strict=True):
        assert (x.human, x.is_human, x.pixel_count) == (y.human, y.is_human, y.pixel_count)
        if x.is_human:
            assert x.crop is None  # 13 or 32 floats cross the pipe, not the colour box
            method = state.detector.config.target_method
            mine_x = cached_features(state.detector, x, method)
            np.testing.assert_allclose(mine_x, cached_features(state.detector, y, method), rtol=1e-12)
    assert a.nbytes < b.nbytes


# --------------------------------------------------------------------------------------------
# enrolment while detecting
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paint(data_root: Path) -> Any:
    depth_frame = frame_from_pcd(FIXTURES / "person.pcd", frame_id="person.pcd")
    from service.core.loading import load_detector

    analysis = load_detector(REPO / "models").analyse(depth_frame)
    (human,) = [d for d in analysis.detection.domains if d.is_human]
    x0, y0, x1, y1 = human.box
    mask = np.zeros(depth_frame.shape, bool)
    mask[y0 : y1 + 1, x0 : x1 + 1] = analysis.masks[human.id]
    stems = sorted({p.split(":")[0] for p in (TARGET, TARGET_LATER, COMPANION_LATER)})
    persons = dict(pennfudan_person_pixels(data_root, stems))

    def painted(who: str, seed: int = 0, frame_id: str | None = None) -> Frame:
        rng = np.random.default_rng(seed)
        colour = np.full((*depth_frame.shape, 3), 60, np.uint8)
        pixels = persons[who]
        colour[mask] = pixels[rng.integers(0, len(pixels), int(mask.sum()))]
        return replace(depth_frame, color=colour, frame_id=f"{who}#{seed}" if frame_id is None else frame_id)

    return painted


@pytest.mark.shared_data
def test_enrolment_while_detecting_the_next_frame_carries_the_target(
    state: Any, http: httpx.Client, session: Any, paint: Any, models_dir: Path
) -> None:
    version = state.processes.version
    # an operator's stray file among the profiles: the workers never read the profile files
    (models_dir / "targets").mkdir(exist_ok=True)
    (models_dir / "targets" / "navy-copy.json").write_text("{ not a profile")
    r = http.post("/v1/detect", content=frame_to_wire(paint(TARGET, 0, "t0")), headers=OCTET)
    assert r.status_code == 200 and r.json()["domains"][0]["is_human"], r.text
    stop, first = threading.Event(), threading.Event()
    statuses: list[int] = []

    def keep_detecting() -> None:
        with httpx.Client(base_url=str(http.base_url), timeout=30) as other:
            while not stop.is_set():
                statuses.append(
                    other.post(
                        "/v1/detect", content=frame_to_wire(paint(TARGET_LATER, 2, "")), headers=OCTET
                    ).status_code
                )
                first.set()

    background = threading.Thread(target=keep_detecting, daemon=True)
    background.start()
    assert first.wait(30), "the background detections did not start"
    try:
        body = {"examples": [{"robot": "http", "frame_id": "t0", "domain_id": 0}], "threshold": 0.6}
        r = http.post("/v1/targets/navy", json=body)
        assert r.status_code == 200, r.text
        assert state.processes.version == version + 1
        # the very next frame, over HTTP and over Zenoh, carries the target
        later = frame_to_wire(paint(TARGET_LATER, 1, "later"))
        got = http.post("/v1/detect", content=later, headers=OCTET).json()["domains"][0]
        assert got["target_name"] == "navy" and got["targets"]["navy"]["is_target"], got
        assert without_timings(query(session, "fcm/r3/detect", later)) == without_timings(
            json.loads(threaded(state, later).result)
        )
        other = http.post("/v1/detect", content=frame_to_wire(paint(COMPANION_LATER, 2, "")), headers=OCTET)
        assert set(other.json()["domains"][0]["targets"]) == {"navy"}
        r = http.delete("/v1/targets/navy")
        assert r.status_code in (200, 204), r.text
        assert http.post("/v1/detect", content=later, headers=OCTET).json()["domains"][0]["targets"] == {}
    finally:
        stop.set()
        background.join(30)
    assert statuses and set(statuses) == {200}


# --------------------------------------------------------------------------------------------
# failures and shutdown (last: they kill workers, then stop the service)
# --------------------------------------------------------------------------------------------


def wait_for_workers(state: Any, old: set[int], timeout: float = 60.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pids = state.processes.pids
        if len(pids) == state.processes.n and not old & set(pids):
            return list(pids)
        time.sleep(0.05)
    raise AssertionError(f"the workers were not replaced within {timeout} s: {state.processes.pids}")


def test_killed_workers_are_replaced_and_the_service_keeps_answering(
    state: Any, http: httpx.Client, session: Any, office: Frame
) -> None:
    data = frame_to_wire(office)
    # both workers killed while idle: the next two tasks fail fast with "internal", never hang
    old = set(state.processes.pids)
    for pid in old:
        os.kill(pid, signal.SIGKILL)
    time.sleep(0.2)
    started = time.monotonic()
    r = http.post("/v1/detect", content=data, headers=OCTET)
    assert r.status_code == 500 and r.json()["error"]["code"] == "internal", r.text
    bad = query(session, "fcm/r4/detect", data)
    assert bad["error"]["code"] == "internal", bad
    assert time.monotonic() - started < 5
    wait_for_workers(state, old)
    assert http.post("/v1/detect", content=data, headers=OCTET).status_code == 200
    # one killed mid-run while requests flow: every answer is a result or "internal"
    old = set(state.processes.pids)
    answers: list[httpx.Response] = []

    def send(count: int) -> None:
        with httpx.Client(base_url=str(http.base_url), timeout=30) as client:
            answers.extend(client.post("/v1/detect", content=data, headers=OCTET) for _ in range(count))

    senders = [threading.Thread(target=send, args=(8,)) for _ in range(2)]
    for t in senders:
        t.start()
    time.sleep(0.1)
    victim = sorted(old)[0]
    os.kill(victim, signal.SIGKILL)
    for t in senders:
        t.join(60)
    assert len(answers) == 16
    for answer in answers:
        assert answer.status_code == 200 or answer.json()["error"]["code"] == "internal", answer.text
    deadline = time.monotonic() + 60
    while victim in state.processes.pids or len(state.processes.pids) < 2:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert http.post("/v1/detect", content=data, headers=OCTET).status_code == 200
    assert query(session, "fcm/r4/detect", data)["frame_id"] == "office1"
    assert state.processes.restarts >= 3


def test_shutdown_is_prompt_and_leaves_no_worker(server: ThreadServer, state: Any, office: Frame) -> None:
    processes = state.processes
    pids = processes.pids
    data = frame_to_wire(office)
    stop = threading.Event()

    def busy() -> None:
        with httpx.Client(base_url=server.url, timeout=30) as client:
            while not stop.is_set():
                try:
                    client.post("/v1/detect", content=data, headers=OCTET)
                except httpx.HTTPError:
                    return

    load = threading.Thread(target=busy, daemon=True)
    load.start()
    time.sleep(0.3)
    started = time.monotonic()
    server.__exit__(None, None, None)
    elapsed = time.monotonic() - started
    stop.set()
    load.join(10)
    assert elapsed < 10, f"shutdown took {elapsed:.1f} s"
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert state.processes is None


def test_processes_setting_and_flag() -> None:
    from service.cli import build_parser

    args = build_parser().parse_args(["serve", "--processes", "3"])
    assert args.processes == 3
    assert Settings(detect_processes=3).detect_processes == 3
    with pytest.raises(ValueError, match="detect_processes"):
        Settings(detect_processes=-1)


def test_detection_threads_default_to_one_per_process(monkeypatch: pytest.MonkeyPatch) -> None:
    # One thread when detecting in the threads (a second adds CPU, not frames/s); one per
    # detection process otherwise, or some processes would never get a frame.
    monkeypatch.delenv("FCM_PEOPLE_WORKERS", raising=False)
    monkeypatch.delenv("FCM_PEOPLE_DETECT_PROCESSES", raising=False)
    assert Settings().workers == 1
    assert Settings(detect_processes=3).workers == 3
    assert Settings(detect_processes=3, workers=5).workers == 5
    monkeypatch.setenv("FCM_PEOPLE_DETECT_PROCESSES", "2")
    assert Settings().workers == 2
    with pytest.raises(ValueError, match="max_inflight"):
        Settings(detect_processes=9, max_inflight=8)


def test_detection_processes_log_as_the_server_does(capfd: pytest.CaptureFixture[str]) -> None:
    from service.processes import DetectionProcesses

    with DetectionProcesses(1, REPO / "models", log_level="INFO", log_format="json") as pool:
        (pid,) = pool.pids
    lines = [json.loads(line) for line in capfd.readouterr().err.splitlines() if line.startswith("{")]
    ready = [e for e in lines if e.get("logger") == "service.processes" and e.get("pid") == pid]
    assert ready and ready[0]["level"] == "INFO" and "ready" in ready[0]["msg"], lines
