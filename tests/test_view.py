"""The live board and the live view's routes, in process (the browser tests are in
``test_view_browser.py``): latest wins and nothing grows, whoever watches; the page's drawing is
the overlay's; ``/docs`` needs no CDN; a clicked frame stays available for enrolment."""

from __future__ import annotations

import asyncio
import base64
import json
import re
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from servers import copy_models
from starlette.websockets import WebSocketDisconnect
from view_frames import human_contour, painted, painted_frame

from client import wire
from service.api import view
from service.app import create_app
from service.core.detector import Detector
from service.core.loading import load_detector
from service.core.overlay import COLOURS, domain_kind, domain_label, draw_overlay, overlay_style
from service.core.results import detection_to_json
from service.live import LiveBoard, TooManyViewers
from service.metrics import ServiceMetrics
from service.settings import Settings

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

LOCAL = {"host": "localhost"}  # what a browser on this machine sends (the TestClient sends "testserver")

REPO = Path(__file__).resolve().parents[1]
STATIC = REPO / "service" / "static"
WAIT = 20.0
OCTET = {"content-type": "application/octet-stream"}


@pytest.fixture(scope="module")
def detector() -> Detector:
    return load_detector(REPO / "models")


@pytest.fixture(scope="module")
def result(detector: Detector) -> bytes:
    return detection_to_json(detector.detect(painted_frame("r")))


def _wait(predicate: Any, timeout: float = WAIT) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        time.sleep(0.005)


def _result_for(result: bytes, frame_id: str) -> bytes:
    data = json.loads(result)
    data["frame_id"] = frame_id
    return json.dumps(data).encode()


class GatedBoard(LiveBoard):
    """A board whose renderer waits for ``gate`` before each frame and records what it drew."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.gate = threading.Event()
        self.rendered: list[str] = []

    def _render(self, robot: str, seq: int, pending: Any) -> Any:
        self.gate.wait(WAIT)
        snapshot = super()._render(robot, seq, pending)
        self.rendered.append(snapshot.frame_id)
        return snapshot


# --------------------------------------------------------------------------------------------
# the board
# --------------------------------------------------------------------------------------------


def test_offer_never_waits_and_keeps_one_pending_frame_per_robot(result: bytes) -> None:
    board = GatedBoard(max_robots=4)  # the renderer is stuck until the gate opens
    data = painted("x")
    results = [_result_for(result, f"f{i}") for i in range(2000)]
    try:
        start = time.perf_counter()
        for i, text in enumerate(results):
            board.offer(f"r{i % 3}", data, text)
        per_offer_ms = (time.perf_counter() - start) / len(results) * 1000
        assert per_offer_ms < 0.2, per_offer_ms  # a lock and a few assignments (~0.005 ms)
        assert board.stats()["pending"] <= 3
        board.gate.set()
        # latest wins: the frame taken before the gate opened, then each robot's newest
        newest = {"r0": "f1998", "r1": "f1999", "r2": "f1997"}
        _wait(lambda: {s.robot: s.frame_id for s in board.snapshots()} == newest)
        assert len(board.rendered) <= 6 and board.stats()["pending"] == 0
    finally:
        board.close()


def test_robots_are_capped_and_previews_are_bounded(result: bytes) -> None:
    board = LiveBoard(max_robots=2, preview_px=200)
    try:
        for robot in ("a", "b", "c"):
            board.offer(robot, painted(robot), _result_for(result, robot))
        assert board.refused == 1
        _wait(lambda: len(board.snapshots()) == 2)
        assert [row["robot"] for row in board.status()] == ["a", "b"]
        for shot in board.snapshots():
            message = json.loads(shot.message)
            jpeg = base64.b64decode(message["image"].split(",", 1)[1])
            image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            assert max(image.shape[:2]) == 200 and (message["width"], message["height"]) == (640, 480)
            assert shot.nbytes < 100_000
    finally:
        board.close()


def test_a_new_robot_takes_the_place_of_one_long_silent(result: bytes) -> None:
    board = LiveBoard(max_robots=1)
    try:
        board.offer("old", painted("x"), result)
        board.offer("new", painted("x"), result)
        assert board.refused == 1
        board._robots["old"].last_seen = time.time() - 301  # five minutes of silence
        board.offer("new", painted("x"), result)
        assert [row["robot"] for row in board.status()] == ["new"]
    finally:
        board.close()


def test_rendering_rate_is_bounded_per_robot(result: bytes) -> None:
    board = LiveBoard(fps=5)
    rendered: list[int] = []
    try:
        with board.watch(lambda: rendered.append(1)):
            start = time.monotonic()
            while time.monotonic() - start < 1.0:
                board.offer("r", painted("x"), result)
                time.sleep(0.002)
            elapsed = time.monotonic() - start
        assert 1 <= len(rendered) <= elapsed * 5 + 2, len(rendered)
    finally:
        board.close()


def test_nobody_watching_renders_once_a_second(result: bytes) -> None:
    board = GatedBoard()
    board.gate.set()
    try:
        start = time.monotonic()
        while time.monotonic() - start < 1.5:
            board.offer("r", painted("x"), result)
            time.sleep(0.002)
        assert 1 <= len(board.rendered) <= 2, board.rendered
        assert board.stats()["pending"] <= 1
    finally:
        board.close()


def test_snapshot_draws_what_the_overlay_draws(detector: Detector) -> None:
    frame = painted_frame("s1")
    detection = detector.detect(frame)
    board = LiveBoard()
    try:
        board.offer("r", painted("s1"), detection_to_json(detection), latency_ms=12.5)
        _wait(lambda: bool(board.snapshots()))
        message = json.loads(board.snapshots()[0].message)
    finally:
        board.close()
    assert message["frame_id"] == "s1" and message["latency_ms"] == 12.5 and message["has_colour"]
    for sent, domain in zip(message["domains"], detection.domains, strict=True):
        assert sent["kind"] == domain_kind(domain.is_human, domain.is_target)
        assert sent["label"] == domain_label(
            domain.id, domain.human, domain.target_name, domain.target, domain.is_target
        )
        assert sent["contour"] == domain.contour.tolist()


def test_status_reads_the_metrics_counters(result: bytes) -> None:
    metrics = ServiceMetrics()
    board = LiveBoard(metrics=metrics)
    try:
        for _ in range(3):
            metrics.frame_received("r")
        metrics.frame_dropped("r", 2)
        metrics.error("r", "bad_frame")
        metrics.error("broken", "bad_frame")  # a robot whose every frame was refused
        metrics.error("_invalid", "bad_request")  # not a robot
        board.offer("r", painted("x"), result, latency_ms=40.0)
        rows = {row["robot"]: row for row in board.status()}
    finally:
        board.close()
    assert set(rows) == {"r", "broken"}
    assert rows["r"]["received"] == 3 and rows["r"]["dropped"] == 2 and rows["r"]["errors"] == 1
    assert rows["r"]["latency_ms"] == 40.0 and rows["r"]["results"] == 1 and rows["r"]["last_seen"]
    assert rows["broken"]["errors"] == 1 and rows["broken"]["last_seen"] is None


def test_viewers_are_capped() -> None:
    board = LiveBoard(max_viewers=1)
    try:
        with board.watch(lambda: None), pytest.raises(TooManyViewers), board.watch(lambda: None):
            pass
        with board.watch(lambda: None):  # the first one has gone
            assert board.viewers == 1
    finally:
        board.close()


class SlowSocket:
    """A viewer's WebSocket whose every send waits until ``release`` is set."""

    def __init__(self, app: Any) -> None:
        self.app = app
        self.release = asyncio.Event()
        self.frames: list[str] = []
        self.disconnect = asyncio.Event()

    async def send_json(self, data: Any) -> None:
        await self.send_text(json.dumps(data))

    async def send_text(self, text: str) -> None:
        await self.release.wait()
        if '"type":"frame"' in text:
            self.frames.append(json.loads(text)["frame_id"])

    async def receive(self) -> dict[str, Any]:
        await self.disconnect.wait()
        return {"type": "websocket.disconnect"}

    async def close(self, code: int = 1000, reason: str = "") -> None:
        self.disconnect.set()


def test_a_slow_viewer_skips_frames_and_holds_nothing(result: bytes) -> None:
    board = LiveBoard(fps=1000)
    app = type("App", (), {"title": "t", "version": "0"})()
    state = type("State", (), {"detector": None, "readiness": lambda self: None})()

    async def scenario() -> list[str]:
        socket = SlowSocket(app)
        changed = asyncio.Event()
        loop = asyncio.get_running_loop()
        with board.watch(lambda: loop.call_soon_threadsafe(changed.set)):
            task = asyncio.ensure_future(view._serve_viewer(socket, state, board, changed))  # type: ignore[arg-type]
            await asyncio.sleep(0.05)  # the viewer is stuck sending its hello
            for i in range(200):
                board.offer("r", painted("x"), _result_for(result, f"f{i}"))
                await asyncio.sleep(0)
            await asyncio.to_thread(
                _wait, lambda: board.snapshots()[0].frame_id == "f199" if board.snapshots() else False
            )
            socket.release.set()
            for _ in range(400):
                if socket.frames and socket.frames[-1] == "f199":
                    break
                await asyncio.sleep(0.01)
            socket.disconnect.set()
            await asyncio.wait_for(task, WAIT)
        return socket.frames

    try:
        frames = asyncio.run(scenario())
    finally:
        board.close()
    assert frames[-1] == "f199" and len(frames) <= 3, frames


# --------------------------------------------------------------------------------------------
# the routes
# --------------------------------------------------------------------------------------------


@pytest.fixture()
def client(tmp_path: Path) -> Any:
    settings = Settings(zenoh_enabled=False, models_dir=copy_models(tmp_path), enrol_cache_frames=2)
    with TestClient(create_app(settings), base_url="http://localhost") as http:
        yield http


def test_root_and_view_redirect_to_the_page(client: TestClient) -> None:
    for path in ("/", "/view"):
        response = client.get(path, follow_redirects=False)
        assert response.status_code == 307 and response.headers["location"] == "view/"
    page = client.get("/view/")
    assert page.status_code == 200 and "default-src 'self'" in page.headers["content-security-policy"]


def test_the_page_loads_nothing_from_elsewhere(client: TestClient) -> None:
    html = (STATIC / "view.html").read_text()
    urls = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert urls and all(not re.match(r"[a-z]+:", u) and not u.startswith("//") for u in urls), urls
    for url in urls:
        if url.startswith("static/"):
            assert client.get(f"/view/{url}").status_code == 200, url
    script = (STATIC / "view.js").read_text()
    assert "http://" not in script and "https://" not in script
    assert "@import" not in (STATIC / "view.css").read_text()


def test_docs_are_served_from_local_assets(client: TestClient) -> None:
    html = client.get("/docs").text
    assets = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert assets and all(a.startswith("/docs/static/") or a.startswith("/view/static/") for a in assets), (
        assets
    )
    for asset in assets:
        assert client.get(asset).status_code == 200, asset
    assert "validatorUrl" in html  # no badge fetched from validator.swagger.io
    assert client.get("/openapi.json").status_code == 200


def test_hello_carries_the_overlay_style_and_frames_follow_detections(client: TestClient) -> None:
    with client.websocket_connect("/view/ws", headers=LOCAL) as socket:
        hello = socket.receive_json()
        assert hello["type"] == "hello" and hello["style"] == overlay_style()
        assert hello["style"]["colours"]["human"] == "#56b4e9" and COLOURS["human"] == (86, 180, 233)
        assert socket.receive_json()["type"] == "status"
        assert client.post("/v1/detect", content=painted("w1"), headers=OCTET).status_code == 200
        message = socket.receive_json()
        while message["type"] != "frame":
            message = socket.receive_json()
        assert message["robot"] == "http" and message["frame_id"] == "w1"
        assert [d["kind"] for d in message["domains"]] == ["human"]


def test_too_many_viewers_are_told_to_come_back(tmp_path: Path) -> None:
    settings = Settings(zenoh_enabled=False, models_dir=copy_models(tmp_path), view_max_viewers=1)
    with (
        TestClient(create_app(settings), base_url="http://localhost") as http,
        http.websocket_connect("/view/ws", headers=LOCAL) as first,
    ):
        assert first.receive_json()["type"] == "hello"
        with (
            http.websocket_connect("/view/ws", headers=LOCAL) as second,
            pytest.raises(WebSocketDisconnect) as closed,
        ):
            second.receive_json()
        assert closed.value.code == 1013


def test_a_held_frame_can_be_enrolled_however_many_frames_follow(client: TestClient) -> None:
    assert client.post("/v1/detect", content=painted("h0"), headers=OCTET).status_code == 200
    assert client.post("/view/hold", json={"robot": "http", "frame_id": "h0"}).status_code == 204
    for i in range(5):  # the service keeps 2 frames per robot
        assert client.post("/v1/detect", content=painted(f"n{i}", seed=i), headers=OCTET).status_code == 200
    reference = {"examples": [{"robot": "http", "frame_id": "n0", "domain_id": 0}]}
    assert client.post("/v1/targets/lost", json=reference).json()["error"]["code"] == "unknown_frame"
    assert client.post("/view/hold", json={"robot": "http", "frame_id": "h0"}).status_code == 204
    reference = {"examples": [{"robot": "http", "frame_id": "h0", "domain_id": 0}]}
    response = client.post("/v1/targets/held", json=reference)
    assert response.status_code == 200, response.text
    gone = client.post("/view/hold", json={"robot": "http", "frame_id": "n0"})
    assert gone.status_code == 422 and gone.json()["error"]["code"] == "unknown_frame"


def test_overlay_png_draws_in_the_palette(client: TestClient) -> None:
    response = client.post("/v1/detect", params={"overlay": "png"}, content=painted("o1"), headers=OCTET)
    image = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    on_contour = [image[y, x] for x, y in human_contour()[::10]]
    close = [np.abs(p.astype(int) - COLOURS["human"]).max() <= 30 for p in on_contour]
    assert sum(close) >= 0.6 * len(close)


def test_overlay_labels_stay_inside_the_image(detector: Detector) -> None:
    frame = painted_frame("edge")
    detection = detector.detect(frame)
    canvas = draw_overlay(detection, frame.depth, frame.color)
    assert canvas.shape == (*frame.shape, 3) and canvas.dtype == np.uint8
    # the label box (the human colour, filled) is somewhere above the person, inside the frame
    box = np.all(canvas == COLOURS["human"], axis=2)
    assert box.sum() > 200
    ys, _ = np.nonzero(box)
    assert ys.min() >= 0 and ys.max() < frame.shape[0]


def test_wire_frames_without_colour_are_shown_as_depth(result: bytes) -> None:
    frame = painted_frame("d")
    data = wire.encode_frame(frame.depth, intrinsics=frame.intrinsics, floor_plane=frame.floor, frame_id="d")
    board = LiveBoard()
    try:
        board.offer("r", data, result)
        _wait(lambda: bool(board.snapshots()))
        assert json.loads(board.snapshots()[0].message)["has_colour"] is False
    finally:
        board.close()


def test_the_page_files_are_package_data() -> None:
    import fnmatch
    import tomllib

    globs = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"][
        "service"
    ]
    files = [p.relative_to(REPO / "service").as_posix() for p in STATIC.iterdir()]
    assert "static/view.html" in files
    assert [f for f in files if not any(fnmatch.fnmatch(f, g) for g in globs)] == []


def test_other_sites_cannot_watch_or_hold(client: TestClient) -> None:
    """A page of another site (its Origin) or a rebound name (a Host that is not loopback, on a
    service without a token) gets neither the live view nor a held frame."""
    from starlette.websockets import WebSocketDisconnect

    for headers in ({"origin": "http://evil.example"}, {"host": "evil.example:8000"}):
        with (
            pytest.raises(WebSocketDisconnect) as refused,
            client.websocket_connect("/view/ws", headers=headers),
        ):
            pass
        assert refused.value.code == 1008
        held = client.post("/view/hold", json={"robot": "http", "frame_id": "x"}, headers=headers)
        assert held.status_code == 403 and held.json()["error"]["code"] == "forbidden", held.text
    with client.websocket_connect("/view/ws", headers={**LOCAL, "origin": "http://localhost"}) as same_site:
        assert same_site.receive_json()["type"] == "hello"
