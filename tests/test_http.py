"""The HTTP API against a real uvicorn on a free loopback port, with real frames."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
import pytest
from servers import ServeProcess, ThreadServer

from client.wire import encode_frame
from service import cli
from service.api.pool import DetectionPool
from service.app import create_app
from service.core.io import estimate_intrinsics, frame_from_pcd, read_color_image, read_depth_image, read_pcd
from service.errors import ServiceFault
from service.settings import Settings

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

FIXTURES = Path(__file__).resolve().parent / "fixtures"
DEPTH = FIXTURES / "office1_depth_mm.png"
RGB = FIXTURES / "office1_rgb.png"
INTRINSICS = "525,525,320,240"
MAX_BODY = 4 * 1024 * 1024
MAX_PIXELS = 1_000_000


def _settings(**overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "zenoh_enabled": False,
        "max_body_bytes": MAX_BODY,
        "max_frame_pixels": MAX_PIXELS,
        "body_timeout_s": 3.0,
        "workers": 2,
        "max_inflight": 4,
    }
    values.update(overrides)
    return Settings(**values)


@pytest.fixture(scope="module")
def server() -> Iterator[ThreadServer]:
    with ThreadServer(create_app(_settings())) as running:
        yield running


@pytest.fixture(scope="module")
def client(server: ThreadServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=30.0) as c:
        yield c


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def _cli_json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    capsys.readouterr()
    assert cli.main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _office_files(**extra: str) -> tuple[dict[str, Any], dict[str, str]]:
    files = {
        "depth": ("d.png", DEPTH.read_bytes(), "image/png"),
        "color": ("c.png", RGB.read_bytes(), "image/png"),
    }
    return files, {"intrinsics": INTRINSICS, **extra}


def _error(response: httpx.Response, status: int, code: str, words: str) -> None:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/json"
    body = response.json()
    assert body["error"]["code"] == code
    assert words.lower() in body["error"]["message"].lower(), body["error"]["message"]


def _domains(result: dict[str, Any]) -> list[dict[str, Any]]:
    return result["domains"]


# --------------------------------------------------------------------------------------------
# health, readiness, models, metrics
# --------------------------------------------------------------------------------------------


def test_healthz(client: httpx.Client) -> None:
    response = client.get("/healthz")
    assert response.status_code == 200 and response.json() == {"status": "ok"}


def test_readyz(client: httpx.Client) -> None:
    response = client.get("/readyz")
    assert response.status_code == 200
    assert response.json()["status"] == "ready" and response.json()["zenoh"] == "disabled"


def test_models(client: httpx.Client) -> None:
    body = client.get("/v1/models").json()
    assert body["mode"] == "default"
    shape = body["models"][0]
    assert shape["role"] == "shape" and shape["format"] == "fcm-people/shape-model"
    assert shape["feature"]["kind"] == "p-type-fourier" and shape["feature"]["n_features"] == 80
    assert 0 <= shape["threshold"] <= 1 and shape["fuzziness"] > 1
    assert shape["classes"][0] == "human" and isinstance(shape["provenance"], dict)


def test_metrics_count_http_frames(client: httpx.Client) -> None:
    files, data = _office_files()
    assert client.post("/v1/detect", files=files, data=data).status_code == 200
    assert client.post("/v1/detect", content=b"junk", headers={"content-type": "application/octet-stream"})
    response = client.get("/metrics")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/plain")
    text = response.text
    assert 'fcm_people_frames_received_total{robot="http"}' in text
    assert 'fcm_people_results_published_total{robot="http"}' in text
    assert 'fcm_people_errors_total{reason="bad_frame",robot="http"}' in text
    assert 'fcm_people_stage_seconds_bucket{le="0.1",robot="http",stage="total"}' in text
    assert 'stage="labelling"' in text and 'stage="decode"' in text


# --------------------------------------------------------------------------------------------
# detection on real frames, compared with the CLI
# --------------------------------------------------------------------------------------------


def test_detect_multipart_matches_cli(
    client: httpx.Client, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    files, data = _office_files(frame_id="office1_depth_mm.png")
    response = client.post("/v1/detect", files=files, data=data)
    assert response.status_code == 200, response.text
    result = response.json()
    expected = _cli_json(
        ["detect", "--depth", str(DEPTH), "--color", str(RGB), "--intrinsics", INTRINSICS], capsys
    )
    assert result["frame_id"] == expected["frame_id"] == "office1_depth_mm.png"
    assert _domains(result) == _domains(expected)  # office1 has nobody: no domain passes the checks
    assert result["timings"]["total_ms"] > 0 and set(result["timings"]) == set(expected["timings"])
    # a frame with a person: person.pcd's depth as a 16-bit PNG
    person = frame_from_pcd(FIXTURES / "person.pcd")
    depth_png = tmp_path / "person_depth.png"
    assert cv2.imwrite(str(depth_png), person.depth)
    k = person.intrinsics
    intrinsics = f"{k.fx},{k.fy},{k.cx},{k.cy}"
    response = client.post(
        "/v1/detect",
        files={"depth": ("d.png", depth_png.read_bytes(), "image/png")},
        data={"intrinsics": intrinsics, "frame_id": "person_depth.png"},
    )
    assert response.status_code == 200, response.text
    expected = _cli_json(["detect", "--depth", str(depth_png), "--intrinsics", intrinsics], capsys)
    assert _domains(response.json()) == _domains(expected) and len(expected["domains"]) == 1


def test_detect_wire_frame_matches_cli(client: httpx.Client, capsys: pytest.CaptureFixture[str]) -> None:
    body = encode_frame(
        read_depth_image(DEPTH),
        color=read_color_image(RGB),
        intrinsics=(525, 525, 320, 240),
        sensor_pose=(0.74, 0.0, 0.0),
        frame_id="office1",
    )
    response = client.post("/v1/detect", content=body, headers={"content-type": "application/octet-stream"})
    assert response.status_code == 200, response.text
    argv = ["detect", "--depth", str(DEPTH), "--color", str(RGB), "--intrinsics", INTRINSICS]
    expected = _cli_json([*argv, "--sensor-height", "0.74"], capsys)
    assert response.json()["frame_id"] == "office1"
    assert _domains(response.json()) == _domains(expected)


def test_detect_pcd_depth_png_matches_cli(
    client: httpx.Client, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pcd = FIXTURES / "person.pcd"
    cloud = read_pcd(pcd)
    fx, fy, cx, cy = estimate_intrinsics(cloud.points).as_tuple()
    depth_png = tmp_path / "person_depth.png"
    assert cv2.imwrite(str(depth_png), cloud.depth)
    files = {"depth": ("person_depth.png", depth_png.read_bytes(), "image/png")}
    data = {"intrinsics": f"{fx!r},{fy!r},{cx!r},{cy!r}", "frame_id": "person.pcd"}
    response = client.post("/v1/detect", files=files, data=data)
    assert response.status_code == 200, response.text
    expected = _cli_json(["detect", str(pcd)], capsys)
    assert response.json()["frame_id"] == expected["frame_id"]
    assert _domains(response.json()) == _domains(expected)
    assert any(d["is_human"] for d in _domains(expected)), "person.pcd shows one person"


def test_overlay_png(client: httpx.Client) -> None:
    files, data = _office_files()
    response = client.post("/v1/detect", params={"overlay": "png"}, files=files, data=data)
    assert response.status_code == 200
    assert response.headers["content-type"] == "image/png"
    image = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image.shape == (480, 640, 3)


def test_floor_forms_are_accepted(client: httpx.Client) -> None:
    for extra in ({"floor_plane": "0,-1,0,0.74"}, {"sensor_height": "0.74", "pitch": "5", "roll": "-2"}):
        files, data = _office_files(**extra)
        assert client.post("/v1/detect", files=files, data=data).status_code == 200


# --------------------------------------------------------------------------------------------
# bad input: always 4xx with a reason
# --------------------------------------------------------------------------------------------

_DEPTH_BYTES = DEPTH.read_bytes()


@pytest.mark.parametrize(
    ("files", "data", "status", "code", "words"),
    [
        ({}, {"intrinsics": INTRINSICS}, 400, "bad_frame", "depth: required"),
        (
            {"color": ("c.png", RGB.read_bytes())},
            {"intrinsics": INTRINSICS},
            400,
            "bad_frame",
            "depth: required",
        ),
        (
            {"depth": ("d.png", _png(np.zeros((8, 8), np.uint8)))},
            {"intrinsics": INTRINSICS},
            400,
            "bad_frame",
            "expected 16-bit single-channel png or tiff, millimetres, found a 1-channel 8-bit",
        ),
        (
            {"depth": ("d.png", RGB.read_bytes())},
            {"intrinsics": INTRINSICS},
            400,
            "bad_frame",
            "a colour image?",
        ),
        (
            {"depth": ("d.png", b"garbage bytes")},
            {"intrinsics": INTRINSICS},
            400,
            "bad_frame",
            "cannot decode",
        ),
        ({"depth": ("d.png", b"")}, {"intrinsics": INTRINSICS}, 400, "bad_frame", "empty"),
        ({"depth": ("d.png", _DEPTH_BYTES)}, {}, 400, "bad_frame", "intrinsics: required"),
        (
            {"depth": ("d.png", _DEPTH_BYTES)},
            {"intrinsics": "525,525,320"},
            400,
            "bad_frame",
            "expected 4 or 9 numbers",
        ),
        ({"depth": ("d.png", _DEPTH_BYTES)}, {"intrinsics": "a,b,c,d"}, 400, "bad_frame", "intrinsics"),
        ({"depth": ("d.png", _DEPTH_BYTES)}, {"intrinsics": "0,525,320,240"}, 400, "bad_frame", "positive"),
        ({"depth": ("d.png", _DEPTH_BYTES)}, {"intrinsics": "nan,525,320,240"}, 400, "bad_frame", "finite"),
        (
            {"depth": ("d.png", _DEPTH_BYTES)},
            {"intrinsics": INTRINSICS, "floor_plane": "0,-1,0,0.74", "sensor_height": "0.74"},
            400,
            "bad_frame",
            "either as floor_plane or as sensor_height",
        ),
        (
            {"depth": ("d.png", _DEPTH_BYTES)},
            {"intrinsics": INTRINSICS, "floor_plane": "0,0,0,1"},
            400,
            "bad_frame",
            "normal",
        ),
        (
            {"depth": ("d.png", _DEPTH_BYTES)},
            {"intrinsics": INTRINSICS, "sensor_height": "-1"},
            400,
            "bad_frame",
            "sensor height must be positive",
        ),
        (
            {"depth": ("d.png", _DEPTH_BYTES)},
            {"intrinsics": INTRINSICS, "pitch": "5"},
            400,
            "bad_frame",
            "need sensor_height",
        ),
        (
            {"depth": ("d.png", _DEPTH_BYTES), "color": ("c.png", _png(np.zeros((4, 4, 3), np.uint8)))},
            {"intrinsics": INTRINSICS},
            400,
            "bad_frame",
            "registered to depth with the same size",
        ),
        (
            {"depth": ("d.png", _DEPTH_BYTES)},
            {"intrinsics": INTRINSICS, "floor": "1"},
            400,
            "bad_frame",
            "unknown form field",
        ),
        (
            {"depth": ("d.png", _png(np.zeros((1000, 1001), np.uint16)))},
            {"intrinsics": INTRINSICS},
            413,
            "payload_too_large",
            "more than the limit of 1000000",
        ),
        (
            {"depth": ("d.png", _png(np.zeros((4, 4), np.uint16)))},
            {"intrinsics": INTRINSICS},
            400,
            "bad_frame",
            "no reading",
        ),
    ],
)
def test_bad_multipart(
    client: httpx.Client, files: dict, data: dict, status: int, code: str, words: str
) -> None:
    if not files:  # httpx only sends multipart when there is a file; send a dummy one that is not depth
        files = {"color": ("c.png", b"x")}
        response = client.post("/v1/detect", files=files, data=data)
        _error(response, status, code, words)
        return
    _error(client.post("/v1/detect", files=files, data=data), status, code, words)


def test_depth_as_text_field(client: httpx.Client) -> None:
    body = (
        b'--b\r\nContent-Disposition: form-data; name="depth"\r\n\r\nnot a file\r\n'
        b'--b\r\nContent-Disposition: form-data; name="intrinsics"\r\n\r\n525,525,320,240\r\n--b--\r\n'
    )
    response = client.post(
        "/v1/detect", content=body, headers={"content-type": "multipart/form-data; boundary=b"}
    )
    _error(response, 400, "bad_frame", "depth: expected a file upload")


def test_malformed_multipart(client: httpx.Client) -> None:
    response = client.post("/v1/detect", content=b"xx", headers={"content-type": "multipart/form-data"})
    _error(response, 400, "bad_request", "multipart")


def _wire(**overrides: Any) -> bytes:
    fields: dict[str, Any] = {"intrinsics": (525, 525, 320, 240), "frame_id": "w"}
    fields.update(overrides)
    return encode_frame(fields.pop("depth", read_depth_image(DEPTH)), **fields)


def _post_raw(
    client: httpx.Client, body: Any, content_type: str = "application/octet-stream"
) -> httpx.Response:
    return client.post("/v1/detect", content=body, headers={"content-type": content_type})


def test_wire_truncated(client: httpx.Client) -> None:
    _error(_post_raw(client, _wire()[:-10]), 400, "bad_frame", "truncated")
    _error(_post_raw(client, _wire()[:50]), 400, "bad_frame", "truncated header")


def test_wire_garbage(client: httpx.Client) -> None:
    _error(_post_raw(client, b"\x89PNG garbage" * 10), 400, "bad_frame", "bad magic")
    _error(_post_raw(client, b""), 400, "bad_frame", "truncated")


def test_wire_frame_too_large(client: httpx.Client) -> None:
    header = bytearray(_wire(depth=np.zeros((2, 2), np.uint16)))
    header[8:16] = (2000).to_bytes(4, "little") * 2
    _error(_post_raw(client, bytes(header)), 413, "payload_too_large", "4000000 pixels")


def test_wire_bad_floor_geometry(client: httpx.Client) -> None:
    _error(_post_raw(client, _wire(floor_plane=(0, -1, 0, 0))), 400, "bad_frame", "passes through the camera")


def test_body_too_large_by_content_length(client: httpx.Client) -> None:
    _error(_post_raw(client, bytes(MAX_BODY + 1)), 413, "payload_too_large", f"limit of {MAX_BODY} bytes")


def test_body_too_large_while_streaming(client: httpx.Client) -> None:
    def chunks() -> Iterator[bytes]:  # no Content-Length: chunked transfer encoding
        for _ in range(MAX_BODY // 65536 + 2):
            yield bytes(65536)

    _error(_post_raw(client, chunks()), 413, "payload_too_large", f"limit of {MAX_BODY} bytes")


@pytest.mark.parametrize("content_type", ["application/json", "text/plain", "image/png", ""])
def test_wrong_content_type(client: httpx.Client, content_type: str) -> None:
    headers = {"content-type": content_type} if content_type else {}
    response = client.post("/v1/detect", content=b"{}", headers=headers)
    _error(response, 415, "unsupported_media_type", "expected multipart/form-data")


def test_bad_overlay_parameter(client: httpx.Client) -> None:
    response = client.post(
        "/v1/detect",
        params={"overlay": "jpeg"},
        content=_wire(),
        headers={"content-type": "application/octet-stream"},
    )
    _error(response, 422, "validation_error", "overlay")


def test_unknown_path_and_method(client: httpx.Client) -> None:
    _error(client.get("/v2/nothing"), 404, "not_found", "not found")
    _error(client.get("/v1/detect"), 405, "method_not_allowed", "method not allowed")


def test_pool_bounds_places() -> None:
    async def scenario() -> None:
        pool = DetectionPool(1, 2)
        async with pool.place(), pool.place():
            with pytest.raises(ServiceFault):
                async with pool.place():
                    pass
        assert pool.inflight == 0
        assert await pool.run(lambda: 41 + 1) == 42
        pool.shutdown()

    asyncio.run(scenario())


def test_models_not_loadable_fail_start(tmp_path: Path) -> None:
    (tmp_path / "shape-default.json").write_text("{}")
    with pytest.raises(RuntimeError, match="did not start"):
        with ThreadServer(create_app(_settings(models_dir=tmp_path))):
            pass


# --------------------------------------------------------------------------------------------
# the real command
# --------------------------------------------------------------------------------------------


def test_serve_command_http_only() -> None:
    with ServeProcess(["--no-zenoh", "--log-format", "json", "--workers", "1"]) as served:
        files, data = _office_files()
        response = httpx.post(f"{served.url}/v1/detect", files=files, data=data, timeout=30)
        assert response.status_code == 200
        assert httpx.get(f"{served.url}/readyz").json()["zenoh"] == "disabled"
    assert served.returncode == 0, served.output
    lines = [json.loads(line) for line in served.output.splitlines() if line.startswith("{")]
    assert any(entry["msg"].startswith("models loaded") for entry in lines)


def test_serve_command_refuses_unsafe_settings() -> None:
    import subprocess
    import sys

    for args, words in (
        (["--port", "70000"], "port"),
        (["--key-prefix", "fcm/*"], "wildcards"),
        (["--models", "/nonexistent"], "not a directory"),
        (["--workers", "4", "--max-inflight", "2"], "at least workers"),
        (["--config", "/nonexistent.json5"], "zenoh_config"),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "service.cli", "serve", "--no-zenoh", *args],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 2, done.stderr
        assert "invalid settings" in done.stderr and words in done.stderr, done.stderr


def test_flags_override_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FCM_PEOPLE_PORT", "9001")
    monkeypatch.setenv("FCM_PEOPLE_ZENOH_LISTEN", "tcp/0.0.0.0:7447")
    monkeypatch.setenv("FCM_PEOPLE_ZENOH_ENABLED", "false")
    settings = Settings()
    assert (
        settings.port == 9001 and settings.zenoh_listen == ["tcp/0.0.0.0:7447"] and not settings.zenoh_enabled
    )
    assert Settings(port=9002).port == 9002
    assert ("mode", '"peer"') in settings.zenoh_json5_overrides()


def test_json_log_lines() -> None:
    import logging

    from service.logs import JsonFormatter

    record = logging.LogRecord("service.http", logging.INFO, "", 0, "refused %s", ("x",), None)
    record.code = "bad_frame"
    assert json.loads(JsonFormatter().format(record)) == {
        "ts": pytest.approx(record.created, abs=0.01),
        "level": "INFO",
        "logger": "service.http",
        "msg": "refused x",
        "code": "bad_frame",
    }


def test_serve_command_with_zenoh_is_ready_and_stops() -> None:
    pytest.importorskip("service.zenoh_front", reason="the Zenoh front end is not written yet")
    from servers import free_port

    with ServeProcess(["--listen", f"tcp/127.0.0.1:{free_port()}", "--workers", "1"]) as served:
        assert httpx.get(f"{served.url}/readyz").json()["zenoh"] == "up"
        started = time.monotonic()
    assert served.returncode == 0, served.output
    assert time.monotonic() - started < 10, "shutdown with a Zenoh session must not hang"
