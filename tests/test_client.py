"""The client library: capture plumbing, sessions, senders against the real service, the CLI.

Real frames (tests/fixtures: the office1 PNG pair, intrinsics 525,525,320,240, and person.pcd)
are replayed through a real uvicorn (``ThreadServer``) and a real Zenoh front end (two peers on
loopback, scouting off, a free port), and the results must equal ``fcm-people detect --json``
on the same files, timings aside.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from servers import ThreadServer, front_options

from client import wire
from client.capture import (
    CameraIntrinsics,
    CapturedFrame,
    ImagePairSource,
    Pacer,
    PcdSource,
    SessionRecorder,
    SessionSource,
    open_replay,
    open_source,
    record,
)
from client.capture.png import decode_png, encode_png
from client.errors import (
    CaptureError,
    ConnectionFailed,
    DetectError,
    RequestRejected,
    ServiceBusy,
)
from client.http import HttpClient
from client.results import DetectionResult, parse_result
from client.zenoh_sender import ZenohSender

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

FIXTURES = Path(__file__).resolve().parent / "fixtures"
REPO = Path(__file__).resolve().parents[1]
DEPTH = FIXTURES / "office1_depth_mm.png"
RGB = FIXTURES / "office1_rgb.png"
PCD = FIXTURES / "person.pcd"
INTRINSICS = CameraIntrinsics(525.0, 525.0, 320.0, 240.0)
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0


def without_timings(result: Any) -> dict[str, Any]:
    return {k: v for k, v in dict(result).items() if k != "timings"}


def cli_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict[str, Any]:
    """``fcm-people detect --json ...`` run in-process (the CLI's own code path)."""
    from service import cli

    capsys.readouterr()
    assert cli.main(["detect", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def office_frame() -> CapturedFrame:
    with ImagePairSource(DEPTH, intrinsics=INTRINSICS) as source:
        (frame,) = list(source)
    return frame


@pytest.fixture(scope="module")
def expected_office(office_frame: CapturedFrame) -> dict[str, Any]:
    # in-process, once per module (capsys is function-scoped)
    import contextlib
    import io

    from service import cli

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert (
            cli.main(
                [
                    "detect",
                    "--depth",
                    str(DEPTH),
                    "--color",
                    str(RGB),
                    "--intrinsics",
                    "525,525,320,240",
                    "--json",
                ]
            )
            == 0
        )
    return json.loads(out.getvalue())


@pytest.fixture(scope="module")
def expected_person() -> dict[str, Any]:
    import contextlib
    import io

    from service import cli

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(["detect", str(PCD), "--json"]) == 0
    return json.loads(out.getvalue())


# --------------------------------------------------------------------------------------------
# import isolation and missing drivers
# --------------------------------------------------------------------------------------------

_BLOCKED_CHILD = r"""
import sys
BLOCKED = {"fastapi", "scipy", "cv2", "pydantic", "pydantic_settings", "starlette", "uvicorn", "pypcd4",
           "service", "pyrealsense2", "pyk4a", "k4a_module", "pylibfreenect2", "freenect", "openni"}

class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked in this test")
        return None

sys.meta_path.insert(0, Block())
import pathlib, tempfile
import numpy as np
import client, client.wire, client.errors, client.results, client.capture, client.cli
import client.http, client.zenoh_sender, client.enrolment
import client.capture.realsense, client.capture.k4a, client.capture.kinect2
import client.capture.kinect1, client.capture.openni, client.capture.files, client.capture.session
from client.capture import open_source, record, CaptureError
from client.cli import add_client_parsers

loaded = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
assert not loaded, loaded

for spec in ["realsense", "k4a", "kinect2", "kinect1", "openni"]:
    try:
        open_source(spec).open()
    except CaptureError as exc:
        print(spec, "|", exc)
    else:
        raise AssertionError(spec)

# replay and record work without OpenCV: the fixture PNG pair, then a session
src = open_source("replay:" + sys.argv[1], intrinsics=(525, 525, 320, 240))
with src:
    frames = list(src)
assert len(frames) == 1 and frames[0].color is not None
out = pathlib.Path(tempfile.mkdtemp()) / "s"
record(frames, out)
with open_source("replay:" + str(out), realtime=False) as back:
    again = list(back)
assert np.array_equal(again[0].depth, frames[0].depth) and np.array_equal(again[0].color, frames[0].color)
try:
    open_source("replay:" + sys.argv[2]).open()
except CaptureError as exc:
    print("pcd |", exc)
print("OK")
"""


def test_the_client_imports_and_replays_without_optional_packages() -> None:
    child = subprocess.run(
        [sys.executable, "-c", _BLOCKED_CHILD, str(DEPTH), str(PCD)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert child.returncode == 0, child.stderr
    lines = dict(line.split(" | ", 1) for line in child.stdout.splitlines() if " | " in line)
    assert "pip install pyrealsense2" in lines["realsense"]
    assert 'pip install "fcm-people[k4a]"' in lines["k4a"]
    assert "libfreenect2" in lines["kinect2"]
    assert "libfreenect-dev" in lines["kinect1"]
    assert "apt-get install libopenni2-dev" in lines["openni"]
    assert "pip install pypcd4" in lines["pcd"]
    assert child.stdout.rstrip().endswith("OK")
    assert "Traceback" not in child.stderr


def _installed(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def _loads(module: str) -> bool:
    """Whether ``module`` imports (pyrealsense2 needs Debian's libusb-1.0-0, which .ci/run installs)."""
    import importlib

    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


@pytest.mark.skipif(
    not _loads("pyrealsense2"),
    reason="pyrealsense2 is not installed or cannot load (apt-get install libusb-1.0-0)",
)
def test_realsense_without_a_device_gives_one_clear_message() -> None:
    with pytest.raises(CaptureError, match="no RealSense camera found") as info:
        open_source("realsense").open()
    assert info.value.hint and "USB 3" in str(info.value)


@pytest.mark.skipif(not _installed("pyk4a"), reason="pyk4a-bundle is not installed")
def test_k4a_without_a_device_gives_one_clear_message(capfd: pytest.CaptureFixture[str]) -> None:
    # With NumPy >= 2 the bundle (built against NumPy 1.x) cannot load: that is the message;
    # with numpy<2 it loads and finds no device.
    with pytest.raises(CaptureError, match=r"no Azure Kinect|compiled against NumPy 1\.x") as info:
        open_source("k4a").open()
    assert info.value.hint
    assert "Traceback" not in capfd.readouterr().err  # NumPy's own traceback print is held back


def test_a_driver_missing_its_system_library_names_the_debian_package(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A real module that fails to load the way pyrealsense2 does on a machine without libusb.
    (tmp_path / "fake_usb_driver.py").write_text(
        'raise ImportError("libusb-1.0.so.0: cannot open shared object file: No such file or directory")\n'
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    from client.capture.base import import_driver

    with pytest.raises(CaptureError, match="cannot be loaded") as info:
        import_driver("fake_usb_driver", backend="realsense", hint="pip install pyrealsense2")
    assert info.value.hint is not None
    assert "apt-get install libusb-1.0-0" in info.value.hint and "pip install pyrealsense2" in info.value.hint


def test_the_cli_reports_a_missing_device_in_one_line() -> None:
    child = subprocess.run(
        [sys.executable, "-m", "client.cli", "record", "--source", "kinect2", "--out", "/nonexistent/x"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert child.returncode == 1
    assert child.stderr.startswith("fcm-people record: error: kinect2:") and "Traceback" not in child.stderr
    assert len(child.stderr.strip().splitlines()) == 1


def test_unknown_sources_and_missing_paths() -> None:
    with pytest.raises(CaptureError, match="unknown source"):
        open_source("webcam")
    with pytest.raises(CaptureError, match="does not exist"):
        open_source("replay:/no/such/dir")
    with pytest.raises(CaptureError, match="intrinsics"):
        open_source(f"replay:{DEPTH}")


# --------------------------------------------------------------------------------------------
# PNG, sessions, pacing
# --------------------------------------------------------------------------------------------


def test_png_codec_matches_opencv() -> None:
    cv2 = pytest.importorskip("cv2")
    depth = cv2.imread(str(DEPTH), cv2.IMREAD_UNCHANGED)
    rgb = cv2.imread(str(RGB))[:, :, ::-1]
    for image in (depth, np.ascontiguousarray(rgb)):
        ours = encode_png(image)
        theirs = cv2.imdecode(np.frombuffer(ours, np.uint8), cv2.IMREAD_UNCHANGED)
        if theirs.ndim == 3:
            theirs = theirs[:, :, ::-1]
        assert np.array_equal(theirs, image)
        assert np.array_equal(decode_png(ours), image)
    # every filter type (OpenCV's writer picks them adaptively on noisy data)
    rng = np.random.default_rng(0)
    noisy = (np.cumsum(rng.integers(-3, 4, size=(40, 50)), axis=1) + 30000).astype(np.uint16)
    for strategy in (0, 1):
        ok, data = cv2.imencode(".png", noisy, [cv2.IMWRITE_PNG_STRATEGY, strategy])
        assert ok and np.array_equal(decode_png(data.tobytes()), noisy)


def _frames(n: int = 3, color: bool = True) -> list[CapturedFrame]:
    rng = np.random.default_rng(1)
    return [
        CapturedFrame(
            depth=rng.integers(0, 65535, size=(48, 64), dtype=np.uint16),
            intrinsics=CameraIntrinsics(580.123456789, 579.5, 31.75, 23.25),
            color=rng.integers(0, 255, size=(48, 64, 3), dtype=np.uint8) if color and i != 1 else None,
            timestamp=None if i == 2 else 1712345678.123456 + i / 30,
            frame_id=f"rs-{i}·ü",
        )
        for i in range(n)
    ]


def test_record_then_replay_gives_back_exactly_the_frames(tmp_path: Path) -> None:
    frames = _frames()
    assert record(frames, tmp_path / "s", source="test", metadata={"robot": "r1"}) == 3
    info = json.loads((tmp_path / "s" / "session.json").read_text())
    assert info["frames"] == 3 and info["metadata"] == {"robot": "r1"} and info["source"] == "test"
    with open_replay(tmp_path / "s", realtime=False) as source:
        back = list(source)
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        assert np.array_equal(a.depth, b.depth) and a.depth.dtype == b.depth.dtype
        assert (a.color is None and b.color is None) or np.array_equal(a.color, b.color)
        assert a.intrinsics == b.intrinsics and a.timestamp == b.timestamp and a.frame_id == b.frame_id
        assert a.to_wire() == b.to_wire()


def test_a_recording_cut_short_replays_up_to_its_last_complete_frame(tmp_path: Path) -> None:
    frames = _frames(3)
    recorder = SessionRecorder(tmp_path / "s").open()
    for frame in frames:
        recorder.write(frame)
    recorder._frames.close()  # killed: session.json never got the count
    with (tmp_path / "s" / "frames.jsonl").open("a") as f:
        f.write('{"index": 3, "frame_id": "half')
    with SessionSource(tmp_path / "s", realtime=False) as source:
        assert [f.frame_id for f in source] == [f.frame_id for f in frames]
    with pytest.raises(CaptureError, match="not an empty directory"):
        SessionRecorder(tmp_path / "s").open()


def test_loop_and_frame_limit(tmp_path: Path) -> None:
    record(_frames(2), tmp_path / "s")
    with SessionSource(tmp_path / "s", realtime=False, loop=True, frames=5) as source:
        ids = [f.frame_id for f in source]
    assert ids == ["rs-0·ü", "rs-1·ü", "rs-0·ü@1", "rs-1·ü@1", "rs-0·ü@2"]


def test_pacer_follows_timestamps_or_fps() -> None:
    now = [0.0]
    slept: list[float] = []

    def sleep(s: float) -> None:
        slept.append(round(s, 6))
        now[0] += s

    pacer = Pacer(clock=lambda: now[0])
    pacer._sleep = sleep
    for ts in (10.0, 10.1, 10.3):
        pacer.wait(ts)
    assert slept == [0.1, 0.2]
    slept.clear()
    pacer = Pacer(fps=20, clock=lambda: now[0])
    pacer._sleep = sleep
    for _ in range(3):
        pacer.wait(None)
    assert slept == [0.05, 0.05]


# --------------------------------------------------------------------------------------------
# results and bounds
# --------------------------------------------------------------------------------------------


def test_results_parse_and_errors_are_typed(expected_office: dict[str, Any]) -> None:
    result = parse_result(expected_office)
    assert result.ok and len(result) == len(expected_office["domains"])
    assert all(d.contour.shape[1] == 2 for d in result.domains)
    err = parse_result(wire.error_payload("bad_frame", "depth: nope", "f1"))
    assert not err.ok and isinstance(err.error, RequestRejected) and err.error.frame_id == "f1"
    assert isinstance(parse_result(wire.error_payload("busy", "full")).error, ServiceBusy)
    with pytest.raises(RequestRejected, match="depth: nope"):
        err.raise_for_error()
    with pytest.raises(DetectError):
        parse_result({"frame_id": "x"})


def test_pending_frames_are_bounded_and_expire() -> None:
    from client._pending import PendingFrames, SenderStats

    stats = SenderStats()
    pending = PendingFrames(stats, limit=3, ttl_s=60)
    for i in range(10):
        pending.add(f"f{i}")
    assert len(pending) == 3 and stats.expired == 7
    r = pending.resolve("f9", lambda latency: DetectionResult(frame_id="f9", latency_ms=latency))
    assert r.latency_ms is not None and len(pending) == 2
    pending.resolve("zzz", lambda latency: DetectionResult(frame_id="zzz"))
    assert stats.unmatched == 1
    short = PendingFrames(stats, limit=3, ttl_s=1e-6)
    short.add("a")
    assert len(short) == 0


def test_a_result_that_came_before_the_wait_is_found() -> None:
    """A fast reply (an error) can arrive between ``send`` and ``wait_result``: the waiter
    still gets it, and the resolved frames kept for that are bounded like the pending ones."""
    from client._pending import PendingFrames, SenderStats

    pending = PendingFrames(SenderStats(), limit=3, ttl_s=60)
    pending.add("early")
    pending.resolve("early", lambda latency: DetectionResult(frame_id="early", latency_ms=latency))
    entry = pending.waiter("early")
    assert entry is not None and entry.event.is_set() and entry.result is not None
    assert entry.result.frame_id == "early" and len(pending) == 0
    for i in range(5):
        pending.add(f"f{i}")
        pending.resolve(f"f{i}", lambda latency: DetectionResult(frame_id="x", latency_ms=latency))
    assert pending.waiter("early") is None  # pushed out by three later results
    assert pending.waiter("f4") is not None and pending.waiter("f1") is None
    assert pending.waiter("never sent") is None


# --------------------------------------------------------------------------------------------
# HTTP
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def http_server() -> Iterator[ThreadServer]:
    from service.app import create_app
    from service.settings import Settings

    with ThreadServer(create_app(Settings(zenoh_enabled=False, workers=2))) as server:
        yield server


def test_http_replay_matches_the_cli(
    http_server: ThreadServer, expected_office: dict[str, Any], expected_person: dict[str, Any]
) -> None:
    with HttpClient(http_server.url) as client:
        assert client.ready()
        with open_replay(DEPTH, intrinsics=INTRINSICS) as source:
            (result,) = list(client.stream(source))
        assert result.ok and result.latency_ms is not None and result.latency_ms > 0
        assert without_timings(result.raw) == without_timings(expected_office)
        with PcdSource(PCD) as source:
            (frame,) = list(source)
        person = client.detect(frame)
        assert without_timings(person.raw) == without_timings(expected_person)
        assert len(person.humans) >= 1


def test_http_errors_are_typed(http_server: ThreadServer) -> None:
    with HttpClient(http_server.url, retries=0) as client:
        with pytest.raises(RequestRejected) as info:
            client.detect(b"not a frame", frame_id="junk")
        assert info.value.status == 400 and info.value.code == "bad_frame" and "magic" in info.value.message
        blank = np.zeros((8, 8), np.uint16)
        got: list[DetectionResult] = []
        client.on_result = got.append
        client.send(CapturedFrame(depth=blank, intrinsics=INTRINSICS, frame_id="blank"))
        assert got and got[0].frame_id == "blank" and isinstance(got[0].error, RequestRejected)


def test_http_retries_503_honouring_retry_after_then_succeeds(expected_office: dict[str, Any]) -> None:
    calls: list[float] = []

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(0.0)
        assert request.headers["content-type"] == "application/octet-stream"
        wire.decode_frame(request.content)
        if len(calls) < 3:
            body = wire.error_payload("busy", "all detection places are taken")
            return httpx.Response(503, json=body, headers={"Retry-After": "0.01"})
        return httpx.Response(200, json=expected_office)

    frame = CapturedFrame(depth=np.ones((4, 4), np.uint16), intrinsics=INTRINSICS)
    with HttpClient("http://svc", transport=httpx.MockTransport(handler), retries=3) as client:
        result = client.detect(frame)
    assert len(calls) == 3 and client.stats.retries == 2 and result.ok
    calls.clear()
    with HttpClient("http://svc", transport=httpx.MockTransport(handler), retries=1) as client:
        with pytest.raises(ServiceBusy) as info:
            client.detect(frame)
    assert info.value.retry_after == 0.01 and info.value.status == 503


@pytest.mark.parametrize("base", ["http://svc", "http://svc/", "http://svc/fcm", "http://svc/fcm/"])
def test_http_posts_to_v1_detect_under_the_base_url(base: str) -> None:
    paths: list[str] = []

    def handler(request: httpx.Request) -> httpx.Response:
        paths.append(request.url.path)
        assert request.headers["content-type"] == "application/octet-stream"
        assert request.headers["x-robot"] == "r1"  # the client's own headers are still sent
        return httpx.Response(200, json={"frame_id": "f", "domains": []})

    frame = CapturedFrame(depth=np.ones((4, 4), np.uint16), intrinsics=INTRINSICS)
    transport = httpx.MockTransport(handler)
    with HttpClient(base, transport=transport, headers={"x-robot": "r1"}) as client:
        client.detect(frame)
        client.detect(frame)
    prefix = base.rstrip("/").removeprefix("http://svc")
    assert paths == [f"{prefix}/v1/detect"] * 2


def _reference_encoding(depth: np.ndarray, color: np.ndarray | None, **fields: Any) -> bytes:
    """The encoder's former body (a ``tobytes()`` per array, then a join): the bytes to match."""
    blank = None if color is None else np.zeros(color.shape, np.uint8)
    data = wire.encode_frame(np.zeros(depth.shape, np.uint16), color=blank, **fields)
    header_length = int.from_bytes(data[6:8], "little")
    parts = [data[:header_length], np.ascontiguousarray(depth, dtype="<u2").tobytes()]
    if color is not None:
        parts.append(np.ascontiguousarray(color).tobytes())
    return b"".join(parts)


def test_encode_frame_bytes_are_unchanged_for_any_array_layout() -> None:
    rng = np.random.default_rng(1)
    depth = rng.integers(0, 65535, size=(48, 64), dtype=np.uint16)
    color = rng.integers(0, 255, size=(48, 64, 3), dtype=np.uint8)
    wide_d = rng.integers(0, 65535, size=(48, 128), dtype=np.uint16)
    wide_c = rng.integers(0, 255, size=(48, 128, 3), dtype=np.uint8)
    frozen = depth.copy()
    frozen.flags.writeable = False
    layouts = [
        (depth, color),
        (depth, None),
        (wide_d[:, ::2], wide_c[:, ::2]),  # strided views
        (wide_d[:, 1::2], np.asfortranarray(color)),  # Fortran order
        (np.asfortranarray(depth), color[..., ::-1]),  # BGR -> RGB view, negative stride
        (frozen, None),  # read-only
    ]
    fields = dict(
        intrinsics=(525.0, 525.0, 31.5, 23.5), frame_id="é-1", timestamp=12.5, sensor_pose=(1, 2, 3)
    )
    for d, c in layouts:
        data = wire.encode_frame(d, color=c, **fields)  # type: ignore[arg-type]
        assert isinstance(data, bytes)
        assert data == _reference_encoding(d, c, **fields)
        back = wire.decode_frame(data)
        assert np.array_equal(back.depth, d) and (c is None or np.array_equal(back.color, c))
    parts = wire._frame_parts(depth, color=color, **fields)  # type: ignore[arg-type]
    assert b"".join(parts) == wire.encode_frame(depth, color=color, **fields)  # type: ignore[arg-type]
    assert parts[1] is depth and parts[2] is color  # contiguous arrays: not copied


def test_http_connection_refused_is_retried_then_raised() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    frame = CapturedFrame(depth=np.ones((4, 4), np.uint16), intrinsics=INTRINSICS)
    with HttpClient(f"http://127.0.0.1:{port}", retries=2, backoff=0.001) as client:
        with pytest.raises(ConnectionFailed, match="after 3 attempts"):
            client.detect(frame)
        assert client.stats.retries == 2 and not client.ready()


# --------------------------------------------------------------------------------------------
# Zenoh
# --------------------------------------------------------------------------------------------


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture(scope="module")
def zenoh_service() -> Iterator[str]:
    from service.core.loading import load_detector
    from service.zenoh_front import ZenohFront

    endpoint = _free_endpoint()
    # every frame fitted on its own, as the CLI the results are compared with (robots here send
    # the same frame again and again: a tracked floor would be the prior of the next fit)
    options = front_options(endpoint, floor_tracking=False)
    with ZenohFront(load_detector(), options):
        yield endpoint


def _sender(endpoint: str, robot: str, **kwargs: Any) -> ZenohSender:
    return ZenohSender(robot, mode="peer", connect=[endpoint], overrides=NO_SCOUTING, **kwargs)


def test_zenoh_replay_matches_the_cli(
    zenoh_service: str, expected_office: dict[str, Any], expected_person: dict[str, Any]
) -> None:
    streamed: list[DetectionResult] = []
    with _sender(zenoh_service, "c1", on_result=streamed.append) as sender:
        assert sender.wait_for_service(WAIT)
        with open_replay(DEPTH, intrinsics=INTRINSICS) as source:
            (frame,) = list(source)
        fid = sender.send(frame)
        result = sender.wait_result(fid, WAIT)
        assert without_timings(result.raw) == without_timings(expected_office)
        assert result.latency_ms is not None and streamed and streamed[0] is result
        assert next(sender.results(timeout=WAIT)) is result
        with PcdSource(PCD) as source:
            (person,) = list(source)
        reply = sender.detect(person, timeout=WAIT)  # request/reply through the queryable
        assert without_timings(reply.raw) == without_timings(expected_person)
        again = sender.send_and_wait(person, timeout=WAIT)
        assert without_timings(again.raw) == without_timings(expected_person)
        assert sender.stats.results == 3 and len(sender.pending) == 0


def test_zenoh_errors_are_typed(zenoh_service: str) -> None:
    with _sender(zenoh_service, "c2") as sender:
        assert sender.wait_for_service(WAIT)
        blank = CapturedFrame(depth=np.zeros((8, 8), np.uint16), intrinsics=INTRINSICS, frame_id="blank")
        fid = sender.send(blank)
        result = sender.wait_result(fid, WAIT)
        assert isinstance(result.error, RequestRejected) and result.error.code == "bad_frame"
        # the reply of a bad frame comes at once: waiting only after it came still finds it
        late = sender.send(blank, frame_id="blank-late")
        deadline = time.monotonic() + WAIT
        while sender.stats.errors < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sender.wait_result(late, 0.0).error is not None
        with pytest.raises(RequestRejected, match="bad_frame"):
            sender.detect(blank, timeout=WAIT)
        assert sender.stats.errors == 3


def test_zenoh_without_a_service_times_out_and_expires() -> None:
    from client.errors import DetectTimeout

    endpoint = _free_endpoint()
    with ZenohSender("lonely", listen=[endpoint], overrides=NO_SCOUTING, pending_ttl_s=0.05) as sender:
        assert not sender.wait_for_service(0.05)
        frame = CapturedFrame(depth=np.ones((4, 4), np.uint16), intrinsics=INTRINSICS)
        with pytest.raises(DetectTimeout):
            sender.detect(frame, timeout=0.2)
        fid = sender.send(frame)
        with pytest.raises(DetectTimeout):
            sender.wait_result(fid, 0.1)
        sender.send(frame)
        import time

        time.sleep(0.1)
        assert len(sender.pending) == 0 and sender.stats.expired >= 1


# --------------------------------------------------------------------------------------------
# the CLI end to end
# --------------------------------------------------------------------------------------------


def test_cli_record_then_send_over_http_and_zenoh(
    tmp_path: Path,
    http_server: ThreadServer,
    zenoh_service: str,
    expected_office: dict[str, Any],
    capsys: pytest.CaptureFixture[str],
) -> None:
    from client.cli import main

    session = tmp_path / "office"
    assert (
        main(
            [
                "record",
                "--source",
                f"replay:{FIXTURES}",
                "--intrinsics",
                "525,525,320,240",
                "--out",
                str(session),
            ]
        )
        == 0
    )
    assert "recorded 1 frames" in capsys.readouterr().err
    for to in (["--to", http_server.url], ["--to", "zenoh", "-e", zenoh_service, "--mode", "peer"]):
        args = ["send", "--source", f"replay:{session}", *to, "--robot", "cli", "--json", "--no-realtime"]
        assert main([*args, "--loop", "--frames", "3"]) == 0
        out = capsys.readouterr()
        lines = [json.loads(line) for line in out.out.splitlines()]
        ids = [line["frame_id"] for line in lines]
        if to[1] == "zenoh":  # latest frame wins: frames sent back to back may be dropped
            assert ids and ids[-1] == "office1_depth_mm.png@2", out.err
        else:
            assert ids == ["office1_depth_mm.png", "office1_depth_mm.png@1", "office1_depth_mm.png@2"]
        for line in lines:
            line.pop("latency_ms")
            assert without_timings(line) == without_timings(expected_office) | {"frame_id": line["frame_id"]}
        assert "humans 1" in out.err or "humans 0" in out.err
        assert "latency" in out.err


# --------------------------------------------------------------------------------------------
# real frames from ../shared/data
# --------------------------------------------------------------------------------------------


@pytest.mark.shared_data
def test_shared_pcd_frames_over_http_and_zenoh_match_the_cli(
    data_root: Path, http_server: ThreadServer, zenoh_service: str, capsys: pytest.CaptureFixture[str]
) -> None:
    files = (
        sorted((data_root / "pcl_kinect_scenes").glob("*.pcd"))
        + sorted((data_root / "pcl_data_repo_samples").rglob("*.pcd"))[:4]
    )
    assert files
    with HttpClient(http_server.url) as http, _sender(zenoh_service, "shared") as z:
        assert z.wait_for_service(WAIT)
        for path in files:
            try:
                expected = cli_json(capsys, str(path))
            except SystemExit:
                continue
            except Exception as exc:  # the CLI refuses some files (unorganized clouds)
                pytest.fail(f"{path}: {exc}")
            with PcdSource(path) as source:
                (frame,) = list(source)
            assert without_timings(http.detect(frame).raw) == without_timings(expected), path
            assert without_timings(z.detect(frame, timeout=WAIT).raw) == without_timings(expected), path
