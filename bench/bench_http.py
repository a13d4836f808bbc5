"""HTTP latency of ``POST /v1/detect`` on the office1 fixture (640x480, depth + colour).

Starts ``fcm-people serve --no-zenoh`` in a subprocess on a free loopback port (so that client
and server do not share a GIL), then sends the same frame ``--runs`` times, one request at a
time over one keep-alive connection, as a raw wire frame (``application/octet-stream``) and as
multipart PNG files.
Prints client-side p50 / p90 / min, and the server's own detection time for comparison.
Prints figures only; it never asserts (the target is HTTP raw <= 12 ms p50).

    python bench/bench_http.py [--runs 50] [--processes N]

With ``--processes N`` the service detects in N worker processes (``fcm-people serve
--processes N``); the RSS of the whole process tree (service + workers) is printed at the end.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from servers import ServeProcess  # noqa: E402

sys.path.insert(0, str(REPO / "bench"))
from bench_zenoh import tree_rss_mb  # noqa: E402

from client.wire import encode_frame  # noqa: E402
from service.core.io import read_color_image, read_depth_image  # noqa: E402

FIXTURES = REPO / "tests" / "fixtures"
DEPTH, RGB = FIXTURES / "office1_depth_mm.png", FIXTURES / "office1_rgb.png"


def _measure(send, runs: int) -> tuple[list[float], list[float]]:
    for _ in range(3):
        send()
    wall, server = [], []
    for _ in range(runs):
        start = time.perf_counter()
        response = send()
        wall.append((time.perf_counter() - start) * 1000.0)
        if response.status_code != 200:
            print(f"  unexpected {response.status_code}: {response.text[:200]}")
            continue
        server.append(response.json()["timings"]["total_ms"])
    return wall, server


def _row(name: str, size: int, wall: list[float], server: list[float]) -> None:
    q = statistics.quantiles(wall, n=10)
    print(
        f"  {name:<26} {size / 1e6:5.2f} MB  p50 {statistics.median(wall):6.2f} ms  p90 {q[-1]:6.2f} ms  "
        f"min {min(wall):6.2f} ms   (detector total_ms p50 {statistics.median(server):6.2f})"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument(
        "--processes", type=int, default=0, help="detection worker processes (0: detect in the threads)"
    )
    args = parser.parse_args(argv)

    depth, color = read_depth_image(DEPTH), read_color_image(RGB)
    wire = encode_frame(depth, color=color, intrinsics=(525, 525, 320, 240), frame_id="office1")
    wire_depth = encode_frame(depth, intrinsics=(525, 525, 320, 240), frame_id="office1")
    depth_png, rgb_png = DEPTH.read_bytes(), RGB.read_bytes()
    form = {"intrinsics": "525,525,320,240", "frame_id": "office1"}
    octet = {"content-type": "application/octet-stream"}

    with (
        ServeProcess(["--no-zenoh", "--log-level", "warning", "--processes", str(args.processes)]) as server,
        httpx.Client(base_url=server.url, timeout=30) as client,
    ):
        print(f"POST /v1/detect on office1 640x480, {args.runs} sequential requests, loopback, keep-alive")
        cases = [
            (
                "raw wire, depth + colour",
                len(wire),
                lambda: client.post("/v1/detect", content=wire, headers=octet),
            ),
            (
                "raw wire, depth only",
                len(wire_depth),
                lambda: client.post("/v1/detect", content=wire_depth, headers=octet),
            ),
            (
                "multipart PNG depth+colour",
                len(depth_png) + len(rgb_png),
                lambda: client.post("/v1/detect", files={"depth": depth_png, "color": rgb_png}, data=form),
            ),
            (
                "multipart PNG depth only",
                len(depth_png),
                lambda: client.post("/v1/detect", files={"depth": depth_png}, data=form),
            ),
        ]
        for name, size, send in cases:
            wall, detector_ms = _measure(send, args.runs)
            _row(name, size, wall, detector_ms)
        health = [0.0] * args.runs
        for i in range(args.runs):
            start = time.perf_counter()
            client.get("/healthz")
            health[i] = (time.perf_counter() - start) * 1000.0
        print(
            f"  {'GET /healthz':<26} {'':8}  p50 {statistics.median(health):6.2f} ms  (HTTP overhead floor)"
        )
        assert server._proc is not None
        rss, hwm, count, pss = tree_rss_mb(server._proc.pid)
        print(
            f"  process tree ({count} processes): RSS {rss:.0f} MB, PSS {pss:.0f} MB, "
            f"summed peak (VmHWM) {hwm:.0f} MB"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
