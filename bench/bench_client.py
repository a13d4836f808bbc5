"""Client-side cost per 640x480 RGB-D frame (issue 4, item 6): prints figures, never asserts.

    /work/venv/bin/python bench/bench_client.py [--runs 300]

What is timed, per frame (median and 90th percentile over ``--runs``), excluding the service:

- ``encode``: :meth:`CapturedFrame.to_wire` (header + depth + colour, about 1.5 MB);
- ``zenoh``: encode + ``ZenohSender.send`` until the publication returns, with a real
  subscriber peer on loopback (a bare Zenoh session that discards frames) so that zenoh really
  transmits; congestion control BLOCK, as in production;
- ``http``: encode + ``HttpClient`` request until httpcore reports the request body sent
  (``http11.send_request_body.complete`` trace event), against a minimal loopback server that
  reads the body and answers ``{"frame_id": ..., "domains": []}`` at once; the whole round trip
  of that empty answer is printed too.

Target (issue 4): <= 1 ms per frame for encode + send.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
import numpy as np
import zenoh

from client.alloc import keep_large_buffers
from client.capture import CameraIntrinsics, CapturedFrame
from client.http import HttpClient
from client.zenoh_sender import ZenohSender, zenoh_config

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


def bench_http(frame: CapturedFrame, runs: int) -> None:
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}"
    sent_at: list[float] = []

    def trace(event: str, info: dict[str, object]) -> None:
        if event == "http11.send_request_body.complete":
            sent_at.append(time.perf_counter())

    client = httpx.Client(base_url=url, timeout=10.0)
    headers = {"content-type": "application/octet-stream"}
    until_sent, round_trip = [], []
    for i in range(runs + 20):
        sent_at.clear()
        start = time.perf_counter()
        payload = frame.to_wire()
        client.post("/v1/detect", content=payload, headers=headers, extensions={"trace": trace})
        end = time.perf_counter()
        if i >= 20:
            until_sent.append(sent_at[0] - start)
            round_trip.append(end - start)
    client.close()
    _report("http: encode + request body sent", until_sent)
    _report("http: + empty answer (round trip)", round_trip)
    with HttpClient(url) as hc:
        _report("HttpClient.detect (round trip)", _time(lambda: hc.detect(frame), runs))
    server.shutdown()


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
    args = parser.parse_args()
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
