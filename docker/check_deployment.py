"""Check a running fcm-people deployment from outside: one real frame over HTTP and over Zenoh.

    python docker/check_deployment.py --http http://127.0.0.1:8000 --zenoh tcp/127.0.0.1:7447 \
        [--zenoh-mode peer|client] [--robot ci] [--timeout 30]

The reference is ``fcm-people detect --json`` run here, on the host, on the same files: the
person of tests/fixtures/person.pcd (its depth written to a 16-bit PNG, its intrinsics, one
person) and office1 with its colour (tests/fixtures/office1_depth_mm.png + office1_rgb.png,
525,525,320,240: nobody, so no domain passes the person checks, but the colour path runs).
The deployment must return the same domains (timings aside) over HTTP multipart, as a Zenoh
publication on ``fcm/<robot>/detections`` for a wire frame published on ``fcm/<robot>/frame``,
and as the reply of a query on ``fcm/<robot>/detect``.  Exits non-zero naming the first failure.
Needs the project importable (``pip install -e .``) for ``client.wire`` and the CLI.
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import zenoh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from client import wire  # noqa: E402
from service.core.io import frame_from_pcd, read_color_image, read_depth_image  # noqa: E402

FIXTURES = REPO / "tests" / "fixtures"


class Fixture:
    """One frame as files: a depth PNG, an optional colour image, intrinsics ``fx,fy,cx,cy``."""

    def __init__(self, name: str, depth: Path, rgb: Path | None, intrinsics: str) -> None:
        self.name, self.depth, self.rgb, self.intrinsics = name, depth, rgb, intrinsics


def fixtures(folder: Path) -> list[Fixture]:
    import cv2

    person = frame_from_pcd(FIXTURES / "person.pcd")
    depth = folder / "person_depth.png"
    if not cv2.imwrite(str(depth), person.depth):
        raise CheckFailed(f"cannot write {depth}")
    k = person.intrinsics
    return [
        Fixture("person", depth, None, f"{k.fx},{k.fy},{k.cx},{k.cy}"),
        Fixture(
            "office1", FIXTURES / "office1_depth_mm.png", FIXTURES / "office1_rgb.png", "525,525,320,240"
        ),
    ]


class CheckFailed(Exception):
    pass


def _log(message: str) -> None:
    print(f"  {message}", flush=True)


def _same(a: Any, b: Any, path: str = "") -> str | None:
    """Where ``a`` and ``b`` differ (floats to 1e-9 relative), or None."""
    if isinstance(a, float) or isinstance(b, float):
        if (
            isinstance(a, int | float)
            and isinstance(b, int | float)
            and math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
        ):
            return None
        return f"{path}: {a!r} != {b!r}"
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return f"{path}: keys {sorted(a)} != {sorted(b)}"
        for key in a:
            if (where := _same(a[key], b[key], f"{path}.{key}")) is not None:
                return where
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} items != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if (where := _same(x, y, f"{path}[{i}]")) is not None:
                return where
        return None
    return None if a == b else f"{path}: {a!r} != {b!r}"


def _check_result(what: str, result: dict[str, Any], reference: dict[str, Any], frame_id: str) -> None:
    if "error" in result:
        raise CheckFailed(f"{what}: error {result['error']}")
    if result.get("frame_id") != frame_id:
        raise CheckFailed(f"{what}: frame_id {result.get('frame_id')!r}, expected {frame_id!r}")
    if len(result.get("domains", [])) != len(reference["domains"]):
        raise CheckFailed(
            f"{what}: {len(result.get('domains', []))} domains, the host CLI {len(reference['domains'])}"
        )
    if "total_ms" not in result.get("timings", {}):
        raise CheckFailed(f"{what}: no timings.total_ms")
    where = _same(result["domains"], reference["domains"], "domains")
    if where is not None:
        raise CheckFailed(f"{what}: differs from the host's `fcm-people detect --json` at {where}")
    exact = result["domains"] == reference["domains"]
    _log(
        f"{what}: {len(result['domains'])} domains, same as the host CLI "
        f"({'identical' if exact else 'within 1e-9'}), service total {result['timings']['total_ms']:.1f} ms"
    )


def reference(fixture: Fixture) -> dict[str, Any]:
    argv = [sys.executable, "-m", "service.cli", "detect", "--depth", str(fixture.depth)]
    argv += ["--color", str(fixture.rgb)] if fixture.rgb is not None else []
    argv += ["--intrinsics", fixture.intrinsics, "--json"]
    out = subprocess.run(argv, cwd=REPO, check=True, capture_output=True, text=True, timeout=120).stdout
    result = json.loads(out)
    _log(f"host `fcm-people detect --json` on {fixture.name}: {len(result['domains'])} domains")
    return result


def check_http(base: str, fixture: Fixture, ref: dict[str, Any], timeout: float) -> None:
    with httpx.Client(base_url=base, timeout=timeout) as http:
        for path in ("/healthz", "/readyz"):
            response = http.get(path)
            if response.status_code != 200:
                raise CheckFailed(f"GET {path}: {response.status_code} {response.text[:300]}")
        _log("GET /healthz, /readyz: 200")
        models = http.get("/v1/models")
        if models.status_code != 200:
            raise CheckFailed(f"GET /v1/models: {models.status_code}")
        files = {"depth": (fixture.depth.name, fixture.depth.read_bytes(), "image/png")}
        if fixture.rgb is not None:
            files["color"] = (fixture.rgb.name, fixture.rgb.read_bytes(), "image/png")
        started = time.perf_counter()
        data = {"intrinsics": fixture.intrinsics, "frame_id": f"http-{fixture.name}"}
        response = http.post("/v1/detect", files=files, data=data)
        elapsed = (time.perf_counter() - started) * 1000
        if response.status_code != 200:
            raise CheckFailed(f"POST /v1/detect (multipart): {response.status_code} {response.text[:300]}")
        what = f"HTTP multipart, {fixture.name} ({elapsed:.0f} ms round trip)"
        _check_result(what, response.json(), ref, f"http-{fixture.name}")


def _wait_matching(entity: Any, timeout: float) -> None:
    matched = threading.Event()

    def on_status(status: Any) -> None:
        if status.matching:
            matched.set()

    listener = entity.declare_matching_listener(on_status)
    try:
        if entity.matching_status.matching or matched.wait(timeout):
            return
        raise CheckFailed(f"Zenoh: nothing in the deployment matches {entity.key_expr} within {timeout} s")
    finally:
        listener.undeclare()


def check_zenoh(
    endpoint: str, mode: str, robot: str, fixture: Fixture, ref: dict[str, Any], timeout: float
) -> None:
    depth = read_depth_image(fixture.depth)
    rgb = None if fixture.rgb is None else read_color_image(fixture.rgb)
    intrinsics = tuple(float(v) for v in fixture.intrinsics.split(","))
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if mode == "peer":
        conf.insert_json5("scouting/gossip/enabled", "false")
    results: queue.Queue[dict[str, Any]] = queue.Queue()
    with zenoh.open(conf) as session:
        _log(f"Zenoh {mode} session {session.zid()} connected to {endpoint}")
        session.declare_subscriber(
            f"fcm/{robot}/detections", lambda s: results.put(wire.decode_result(s.payload.to_bytes()))
        )
        publisher = session.declare_publisher(
            f"fcm/{robot}/frame", congestion_control=zenoh.CongestionControl.BLOCK
        )
        _wait_matching(publisher, timeout)
        frame_id = f"{robot}-pub-{fixture.name}"
        started = time.perf_counter()
        publisher.put(wire.encode_frame(depth, intrinsics=intrinsics, color=rgb, frame_id=frame_id))
        deadline = time.monotonic() + timeout
        while True:
            try:
                result = results.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise CheckFailed(
                    f"Zenoh: no result for {frame_id} on fcm/{robot}/detections within {timeout} s"
                ) from None
            if result.get("frame_id") == frame_id:
                break
        elapsed = (time.perf_counter() - started) * 1000
        _check_result(f"Zenoh publication ({elapsed:.0f} ms round trip)", result, ref, frame_id)

        querier = session.declare_querier(f"fcm/{robot}/detect", timeout=timeout)
        _wait_matching(querier, timeout)
        frame_id = f"{robot}-query-{fixture.name}"
        started = time.perf_counter()
        replies = list(
            querier.get(payload=wire.encode_frame(depth, intrinsics=intrinsics, color=rgb, frame_id=frame_id))
        )
        elapsed = (time.perf_counter() - started) * 1000
        if len(replies) != 1:
            raise CheckFailed(f"Zenoh query fcm/{robot}/detect: {len(replies)} replies, expected 1")
        ok, err = replies[0].ok, replies[0].err
        if ok is None:
            detail = err.payload.to_bytes()[:300] if err is not None else b"(no payload)"
            raise CheckFailed(f"Zenoh query: reply_err {detail!r}")
        reply = wire.decode_result(ok.payload.to_bytes())
        _check_result(f"Zenoh query ({elapsed:.0f} ms round trip)", reply, ref, frame_id)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--http", help="base URL of the service, e.g. http://127.0.0.1:8000")
    parser.add_argument("--zenoh", help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--zenoh-mode", choices=["peer", "client"], default="peer")
    parser.add_argument("--robot", default="ci", help="robot id in the key expressions")
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds any one wait may take")
    args = parser.parse_args()
    try:
        with tempfile.TemporaryDirectory() as folder:
            chosen = fixtures(Path(folder))
            refs = [reference(f) for f in chosen]
            if not any(ref["domains"] for ref in refs):
                raise CheckFailed("the host CLI found no domain on any fixture: nothing to compare")
            for fixture, ref in zip(chosen, refs, strict=True):
                if args.http:
                    check_http(args.http, fixture, ref, args.timeout)
                if args.zenoh:
                    check_zenoh(args.zenoh, args.zenoh_mode, args.robot, fixture, ref, args.timeout)
    except (CheckFailed, httpx.HTTPError, zenoh.ZError, subprocess.SubprocessError) as exc:
        print(f"check_deployment: FAIL: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
