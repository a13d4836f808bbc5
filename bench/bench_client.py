"""Client-side cost per 640x480 RGB-D frame: prints figures, never asserts.

    /work/venv/bin/python bench/bench_client.py [--runs 300]

What is timed, per frame (median and 90th percentile over ``--runs``), excluding the service:

- ``encode``: :meth:`CapturedFrame.to_wire` (header + depth + colour, about 1.5 MB);
- ``zenoh``: encode + ``ZenohSender.send`` until the publication returns, with a real
  subscriber peer on loopback (a bare Zenoh session that discards frames) so that zenoh really
  transmits; congestion control BLOCK, as in production;
- ``http``: ``HttpClient.detect`` (encode included) from its call until httpcore reports the
  request body sent (its ``http11.send_request_body.complete`` trace event, put on the request
  by a tracing ``httpx.HTTPTransport``): the last ``send()`` of the body has returned, so the
  whole 1.5 MB is in the kernel.  That is the client-side cost: the server's reading and
  answering are excluded.  The server is a minimal HTTP/1.1 sink in its own process (it reads
  the body and answers ``{"frame_id": ..., "domains": []}`` at once): in a thread of this
  process it would compete for the GIL and inflate the client's figures.  The whole round trip
  of that empty answer is printed too;
- two floors for comparison, over a plain socket to the same sink: one ``send()`` of the
  encoded 1.5 MB alone (the kernel copy and loopback TCP, what any client pays), and a path
  without httpx (HTTP header + the arrays by ``sendmsg``, no user-space copy).

Target: <= 1 ms per frame for encode + send.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import zenoh

from client.alloc import keep_large_buffers
from client.capture import CameraIntrinsics, CapturedFrame
from client.http import HttpClient
from client.wire import _frame_parts
from client.zenoh_sender import ZenohSender, zenoh_config

REPO = Path(__file__).resolve().parents[1]
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}


def _frame() -> CapturedFrame:
    rng = np.random.default_rng(0)
    return CapturedFrame(
        depth=rng.integers(500, 4000, size=(480, 640), dtype=np.uint16),
        intrinsics=CameraIntrinsics(525.0, 525.0, 319.5, 239.5),
        color=rng.integers(0, 255, size=(480, 640, 3), dtype=np.uint8),
        timestamp=time.time(),
        frame_id="bench",
    )


def _report(name: str, samples_s: list[float]) -> None:
    ms = sorted(s * 1000.0 for s in samples_s)
    p90 = ms[int(0.9 * (len(ms) - 1))]
    print(f"{name:<34} median {statistics.median(ms):7.3f} ms   p90 {p90:7.3f} ms   min {ms[0]:7.3f} ms")


def _time(fn: Callable[[], object], runs: int, warmup: int = 20) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    wbufsize = 1 << 16  # headers and body in one segment (no Nagle / delayed-ACK stall)

    def do_POST(self) -> None:
        self.rfile.read(int(self.headers["content-length"]))
        body = json.dumps({"frame_id": "bench", "domains": [], "timings": {}}).encode()
        self.send_response(200)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:
        pass


def serve_sink() -> None:
    """``--sink``: the loopback HTTP server, in its own process; prints its port."""
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    print(server.server_address[1], flush=True)
    sys.stdin.read()  # until the bench closes the pipe or dies: never outlive it
    server.shutdown()


class _TracedTransport(httpx.HTTPTransport):
    """httpx's default transport, plus httpcore's trace hook: when the request body was sent."""

    def __init__(self) -> None:
        super().__init__()
        self.sent_at: list[float] = []

    def _trace(self, event: str, info: dict[str, object]) -> None:
        if event == "http11.send_request_body.complete":
            self.sent_at.append(time.perf_counter())

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        request.extensions["trace"] = self._trace
        return super().handle_request(request)


def _read_answer(reader: Any) -> None:
    length = 0
    while (line := reader.readline()) not in (b"\r\n", b""):
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            length = int(value)
    reader.read(length)


def bench_http(frame: CapturedFrame, runs: int) -> None:
    sink = subprocess.Popen(
        [sys.executable, __file__, "--sink"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    try:
        assert sink.stdout is not None
        port = int(sink.stdout.readline())
        _bench_http(frame, runs, "127.0.0.1", port)
    finally:
        assert sink.stdin is not None
        sink.stdin.close()
        sink.wait(10)


def _bench_http(frame: CapturedFrame, runs: int, host: str, port: int) -> None:
    url = f"http://{host}:{port}"
    transport = _TracedTransport()
    until_sent, round_trip = [], []
    with HttpClient(url, transport=transport) as client:
        for i in range(runs + 20):
            transport.sent_at.clear()
            start = time.perf_counter()
            client.detect(frame)
            end = time.perf_counter()
            if i >= 20:
                until_sent.append(transport.sent_at[0] - start)
                round_trip.append(end - start)
    _report("http: encode + request body sent", until_sent)
    _report("http: + empty answer (round trip)", round_trip)

    # the floor under any HTTP client: the kernel taking the 1.5 MB body on loopback (one
    # send() of bytes already encoded), and a plain socket path without httpx (the header, then
    # the arrays by sendmsg straight from numpy: no user-space copy at all)
    payload = frame.to_wire()
    head = (
        f"POST /v1/detect HTTP/1.1\r\nhost: {host}:{port}\r\n"
        "content-type: application/octet-stream\r\ncontent-length: {}\r\n\r\n"
    )
    with socket.create_connection((host, port)) as sock, sock.makefile("rb") as reader:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(10.0)

        def send_encoded() -> None:
            sock.sendall(payload)

        def sendmsg_arrays() -> None:
            parts = [memoryview(p).cast("B") for p in _wire_parts(frame)]
            size = sum(p.nbytes for p in parts)
            parts.insert(0, memoryview(head.format(size).encode("ascii")))
            while parts:
                sent = sock.sendmsg(parts)
                while parts and sent >= parts[0].nbytes:
                    sent -= parts.pop(0).nbytes
                if parts:
                    parts[0] = parts[0][sent:]

        for name, fn in (
            ("socket: send() of the encoded body", send_encoded),
            ("socket: header + arrays by sendmsg", sendmsg_arrays),
        ):
            samples = []
            for i in range(runs + 20):
                if fn is send_encoded:
                    sock.sendall(head.format(len(payload)).encode("ascii"))
                start = time.perf_counter()
                fn()
                if i >= 20:
                    samples.append(time.perf_counter() - start)
                _read_answer(reader)
            _report(name, samples)


def _wire_parts(frame: CapturedFrame) -> list[Any]:
    """The wire frame as [header, depth, colour] buffers (the sendmsg reference line only)."""
    return _frame_parts(
        frame.depth,
        intrinsics=frame.intrinsics,
        color=frame.color,
        frame_id=frame.frame_id,
        timestamp=frame.timestamp,
    )


def bench_zenoh(frame: CapturedFrame, runs: int) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    received = [0]
    conf = zenoh_config(mode="peer", listen=[endpoint], overrides=NO_SCOUTING)
    with zenoh.open(conf) as sink:
        sub = sink.declare_subscriber(
            "fcm/bench/frame", lambda sample: received.__setitem__(0, received[0] + 1)
        )
        with ZenohSender("bench", connect=[endpoint], overrides=NO_SCOUTING, max_pending=8) as sender:
            assert sender.wait_for_service(10.0), "the sink peer was not matched"
            _report("zenoh: encode + publish returned", _time(lambda: sender.send(frame), runs))
        time.sleep(0.2)
        sub.undeclare()
    print(f"  (the sink received {received[0]} of {runs + 20} frames)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--sink", action="store_true", help=argparse.SUPPRESS)  # the HTTP server
    args = parser.parse_args()
    if args.sink:
        serve_sink()
        return
    frame = _frame()
    print(f"640x480 depth + colour, wire frame of {len(frame.to_wire()) / 1e6:.2f} MB; {args.runs} runs")
    depth_only = CapturedFrame(depth=frame.depth, intrinsics=frame.intrinsics, frame_id="d")
    print("\nglibc malloc defaults (every 1.5 MB buffer is a fresh mmap: page faults)")
    _report("encode (to_wire)", _time(frame.to_wire, args.runs))
    _report("encode, depth only", _time(depth_only.to_wire, args.runs))
    bench_zenoh(frame, args.runs)
    print(f"\nafter client.alloc.keep_large_buffers() (what fcm-people send does): {keep_large_buffers()}")
    _report("encode (to_wire)", _time(frame.to_wire, args.runs))
    _report("encode, depth only", _time(depth_only.to_wire, args.runs))
    bench_zenoh(frame, args.runs)
    bench_http(frame, args.runs)
    print("\ntarget: <= 1 ms per frame for encode + send (client side)")


if __name__ == "__main__":
    main()
