"""Slow, stalled and oversized request bodies against a real uvicorn, over raw sockets.

A body is read before its request takes a detection place (``service.api.bodies``): a client
that trickles its body holds no place and is cut off by ``min_body_rate``; an answer sent before
the body ended (413, 408, 503) closes the connection instead of reading what the client still
sends; an answer to a complete request keeps the connection usable.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from fuzzing import small_office
from servers import ThreadServer

from client.wire import encode_frame
from service.app import create_app
from service.settings import Settings

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

MAX_BODY = 2 * 1024 * 1024


def _settings(**overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "zenoh_enabled": False,
        "max_body_bytes": MAX_BODY,
        "max_frame_pixels": 1 << 20,
        "body_timeout_s": 5.0,
        "body_grace_s": 0.5,
        "min_body_rate": 10_000,
        "workers": 1,
        "max_inflight": 1,
        "max_body_reads": 4,
    }
    return Settings(**{**values, **overrides})


@pytest.fixture(scope="module")
def wire() -> bytes:
    depth, color, k = small_office()
    return encode_frame(depth, intrinsics=k, color=color, floor_plane=(0, -1, 0, 0.74))


@pytest.fixture(scope="module")
def server() -> Iterator[ThreadServer]:
    with ThreadServer(create_app(_settings())) as running:
        yield running


def _head(length: int | None, *, extra: str = "", chunked: bool = False) -> bytes:
    lines = ["POST /v1/detect HTTP/1.1", "Host: x", "Content-Type: application/octet-stream"]
    if chunked:
        lines.append("Transfer-Encoding: chunked")
    elif length is not None:
        lines.append(f"Content-Length: {length}")
    if extra:
        lines.append(extra)
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def _response(sock: socket.socket, timeout: float = 10.0) -> tuple[int, dict[str, str], bytes]:
    """One HTTP/1.1 response with a Content-Length body read from ``sock``."""
    sock.settimeout(timeout)
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        assert chunk, f"connection closed before a response: {data!r}"
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.split(": ", 1) for line in lines[1:])
    headers = {k.lower(): v for k, v in headers.items()}
    length = int(headers.get("content-length", "0"))
    while len(rest) < length:
        chunk = sock.recv(65536)
        assert chunk, "connection closed inside the response body"
        rest += chunk
    return int(lines[0].split()[1]), headers, rest[:length]


def _closed(sock: socket.socket, timeout: float = 5.0) -> bool:
    """The server closed ``sock`` (EOF or reset) within ``timeout``."""
    sock.settimeout(timeout)
    try:
        while sock.recv(65536):
            pass
    except ConnectionResetError:
        return True
    except TimeoutError:
        return False
    return True


def test_a_stalled_body_holds_no_place_and_is_cut_off(server: ThreadServer, wire: bytes) -> None:
    with socket.create_connection(("127.0.0.1", server.port)) as stalled:
        stalled.sendall(_head(len(wire)) + wire[:100])  # then nothing
        time.sleep(0.1)
        # the only detection place is free: a normal client is answered meanwhile
        response = httpx.post(
            f"{server.url}/v1/detect", content=wire, headers={"content-type": "application/octet-stream"}
        )
        assert response.status_code == 200, response.text
        start = time.monotonic()
        status, headers, body = _response(stalled)
        assert status == 408 and b"too slowly" in body, body
        assert headers["connection"] == "close"
        assert time.monotonic() - start < 2.0  # cut after body_grace_s, not body_timeout_s
        assert _closed(stalled)


def test_a_trickling_body_is_cut_off_below_the_minimum_rate(server: ThreadServer, wire: bytes) -> None:
    with socket.create_connection(("127.0.0.1", server.port)) as slow:
        slow.sendall(_head(len(wire)))
        start = time.monotonic()
        sent = 0
        try:
            while time.monotonic() - start < 3.0:  # 2,000 bytes/s, a fifth of min_body_rate
                slow.sendall(wire[sent : sent + 200])
                sent += 200
                time.sleep(0.1)
        except (BrokenPipeError, ConnectionResetError):
            pass
        status, headers, body = _response(slow)
        assert status == 408 and b"bytes/s" in body and headers["connection"] == "close"
        assert sent < 10_000


def test_too_many_bodies_arriving_get_busy() -> None:
    settings = _settings(max_body_reads=1, body_grace_s=3.0)
    with ThreadServer(create_app(settings)) as running:
        with socket.create_connection(("127.0.0.1", running.port)) as stalled:
            stalled.sendall(_head(1000) + b"x")
            time.sleep(0.2)
            with socket.create_connection(("127.0.0.1", running.port)) as other:
                other.sendall(_head(1000))
                status, headers, body = _response(other)
                assert status == 503 and b"bodies being received" in body
                assert headers["retry-after"] == "1" and headers["connection"] == "close"


@pytest.mark.parametrize("expect", [False, True])
def test_declared_too_large_is_answered_and_the_connection_closed(server: ThreadServer, expect: bool) -> None:
    with socket.create_connection(("127.0.0.1", server.port)) as sock:
        sock.sendall(_head(1 << 30, extra="Expect: 100-continue" if expect else ""))
        status, headers, body = _response(sock)
        assert status == 413 and b"payload_too_large" in body, body
        assert headers["connection"] == "close"
        assert b"100 Continue" not in body
        # what the client sends on is not read: the connection is closed
        sent = 0
        try:
            for _ in range(512):  # up to 32 MiB
                sock.sendall(bytes(65536))
                sent += 65536
        except (BrokenPipeError, ConnectionResetError):
            pass
        assert sent < 16 * 1024 * 1024, f"the server read on: {sent} bytes accepted"


def test_streamed_too_large_is_answered_and_the_connection_closed(server: ThreadServer) -> None:
    with socket.create_connection(("127.0.0.1", server.port)) as sock:
        sock.sendall(_head(None, chunked=True))
        chunk = b"%x\r\n" % 65536 + bytes(65536) + b"\r\n"
        sent = 0
        answer = None
        try:
            while sent < 64 * 1024 * 1024:
                sock.sendall(chunk)
                sent += 65536
                if sent > MAX_BODY + 65536 and answer is None:
                    answer = _response(sock)
        except (BrokenPipeError, ConnectionResetError):
            pass
        if answer is None:
            answer = _response(sock)
        status, headers, _ = answer
        assert status == 413 and headers["connection"] == "close"
        assert sent < 16 * 1024 * 1024


def test_a_refused_complete_request_keeps_the_connection(server: ThreadServer, wire: bytes) -> None:
    with socket.create_connection(("127.0.0.1", server.port)) as sock:
        broken = bytearray(wire)
        broken[52:60] = bytes(8)  # the floor plane's a ...
        broken[60:68] = bytes(8)  # ... and b zero, with c zero: no normal
        for body, expected in ((b"garbage", 400), (bytes(broken), 400), (wire, 200)):
            sock.sendall(_head(len(body)) + body)
            status, headers, _ = _response(sock)
            assert status == expected and headers.get("connection") != "close"
