"""Seeded fuzzing of a real service (uvicorn + a Zenoh peer on loopback): no 5xx, no ``internal``.

Every mutated wire frame, form and query (``tests/fuzzing.py``) must be answered with a 4xx /
a Zenoh error reply carrying an :class:`~client.errors.ErrorCode` and a message, or a result;
the keep-alive connection stays usable after each refusal, and a valid frame is detected after
the lot.  The bounded run takes a few seconds; ``-m slow`` (or ``--run-slow``) runs the long one,
which also checks that the resident memory comes back to its level.
"""

from __future__ import annotations

import json
import os
import queue
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import zenoh
from fuzzing import base_frames, form_cases, wire_cases
from servers import ServeProcess, ThreadServer, copy_models, free_port, peer_settings, zenoh_config_file

from client.errors import ErrorCode
from client.zenoh_sender import zenoh_config
from service.app import create_app

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

SEED = 15
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0
CODES = {code.value for code in ErrorCode} - {"internal"}


@pytest.fixture(scope="module")
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture(scope="module")
def server(endpoint: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ThreadServer]:
    folder = tmp_path_factory.mktemp("fuzz")
    settings = peer_settings(
        copy_models(folder), endpoint, folder, max_body_bytes=4 * 1024 * 1024, max_frame_pixels=1 << 20
    )
    with ThreadServer(create_app(settings)) as served:
        yield served


@pytest.fixture(scope="module")
def session(server: ThreadServer, endpoint: str) -> Iterator[zenoh.Session]:
    with zenoh.open(zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING)) as opened:
        yield opened


def _check_error(payload: dict[str, Any], what: str) -> str:
    error = payload.get("error")
    assert isinstance(error, dict), f"{what}: not an error payload: {payload}"
    assert error.get("code") in CODES, f"{what}: code {error.get('code')!r}: {error.get('message')}"
    assert str(error.get("message", "")).strip(), f"{what}: no message"
    return str(error["code"])


def fuzz_http(url: str, seed: int, wires: int, forms: int) -> Counter[str]:
    """POST ``wires`` mutated wire frames and ``forms`` mutated forms over one keep-alive client;
    the codes (or ``"ok"``) counted."""
    rng = np.random.default_rng(seed)
    seen: Counter[str] = Counter()
    headers = {"content-type": "application/octet-stream"}
    with httpx.Client(base_url=url, timeout=WAIT) as client:
        for label, data in wire_cases(rng, wires, base_frames()):
            response = client.post("/v1/detect", content=data, headers=headers)
            seen[_outcome(response, f"wire {label}")] += 1
        for label, files, fields in form_cases(rng, forms):
            response = client.post("/v1/detect", files=files, data=fields)
            seen[_outcome(response, f"form {label}")] += 1
    return seen


def _outcome(response: httpx.Response, what: str) -> str:
    assert response.status_code < 500, f"{what}: {response.status_code} {response.text[:300]}"
    if response.status_code == 200:
        return "ok"
    code = _check_error(response.json(), what)
    assert ErrorCode(code).http_status == response.status_code, what
    return code


def fuzz_zenoh(session: zenoh.Session, seed: int, queries: int, puts: int) -> Counter[str]:
    """``queries`` mutated frames as detect queries, then ``puts`` as publications (their error
    payloads read back on the robot's detections key); the codes (or ``"ok"``) counted."""
    rng = np.random.default_rng(seed)
    seen: Counter[str] = Counter()
    bases = base_frames()
    for label, data in wire_cases(rng, queries, bases):
        replies = list(session.get("fcm/fuzz/detect", payload=data, timeout=WAIT))
        assert len(replies) == 1, f"query {label}: {len(replies)} replies"
        reply = replies[0]
        if reply.ok is not None:
            seen["ok"] += 1
        else:
            seen[_check_error(json.loads(reply.err.payload.to_bytes()), f"query {label}")] += 1
    published: queue.Queue[dict[str, Any]] = queue.Queue()
    subscriber = session.declare_subscriber(
        "fcm/fuzzpub/detections", lambda sample: published.put(json.loads(sample.payload.to_bytes()))
    )
    try:
        publisher = session.declare_publisher(
            "fcm/fuzzpub/frame", congestion_control=zenoh.CongestionControl.BLOCK
        )
        deadline = time.monotonic() + WAIT
        while not publisher.matching_status.matching:
            assert time.monotonic() < deadline, "the service's frame subscriber never matched"
            time.sleep(0.01)
        for _, data in wire_cases(rng, puts, bases):
            publisher.put(data)
            time.sleep(0.002)  # a robot's pace, so that latest-frame-wins drops few
        publisher.put(bases[0])  # a valid frame last: its result closes the run
        while True:
            payload = published.get(timeout=WAIT)
            if "error" in payload:
                seen[_check_error(payload, "publication")] += 1
            elif payload.get("frame_id") == "fuzz-a" and published.empty():
                break
            else:
                seen["ok"] += 1
        publisher.undeclare()
    finally:
        subscriber.undeclare()
    return seen


def _front_errors(server: ThreadServer) -> dict[str, int]:
    front = server.app.state.service.zenoh
    return dict(front.stats.errors)


def test_http_fuzz_finds_no_server_error(server: ThreadServer) -> None:
    seen = fuzz_http(server.url, SEED, wires=300, forms=90)
    assert seen["ok"] > 0 and seen["bad_frame"] > 0, seen
    valid = httpx.post(
        f"{server.url}/v1/detect",
        content=base_frames()[0],
        headers={"content-type": "application/octet-stream"},
    )
    assert valid.status_code == 200 and len(valid.json()["domains"]) == 2


def test_zenoh_fuzz_finds_no_internal_error(server: ThreadServer, session: zenoh.Session) -> None:
    seen = fuzz_zenoh(session, SEED + 1, queries=200, puts=100)
    assert seen["ok"] > 0 and seen["bad_frame"] > 0, seen
    assert "internal" not in _front_errors(server)


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


@pytest.mark.slow
def test_long_fuzz_keeps_memory_level(tmp_path: Path) -> None:
    """``fcm-people serve`` (HTTP and a Zenoh peer) fuzzed in passes of ``FCM_FUZZ_CASES``
    (10,000) HTTP cases and a fifth of that over Zenoh: no 5xx, no ``internal``, and its RSS
    settles: measured after each of 4 passes (the first fills the allocator's pools; the frames
    kept for enrolment by reference are off, so that they do not count), the last pass adds
    less than 1 % and the whole run less than 5 %."""
    cases = int(os.environ.get("FCM_FUZZ_CASES", "10000"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = [
        "--listen",
        endpoint,
        "--config",
        str(zenoh_config_file(tmp_path)),
        "--max-body-bytes",
        str(4 << 20),
    ]
    env = {"FCM_PEOPLE_ENROL_CACHE_FRAMES": "0", "FCM_PEOPLE_LOG_LEVEL": "ERROR"}
    with (
        ServeProcess(args, env=env) as served,
        zenoh.open(zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING)) as session,
    ):
        assert served._proc is not None
        pid = served._proc.pid
        levels = []
        for pass_ in range(4):
            fuzz_http(served.url, 10 * pass_ + 1, wires=cases * 3 // 4, forms=cases // 4)
            fuzz_zenoh(session, 10 * pass_ + 2, queries=cases // 10, puts=cases // 10)
            levels.append(_rss_kib(pid))
        print(f"service RSS after each pass: {levels} KiB")
        # the heap settles: the last pass adds under 1 % (no climb), 5 % at most in all
        assert levels[-1] - levels[-2] <= 0.01 * levels[0], f"RSS {levels} KiB"
        assert levels[-1] <= levels[0] * 1.05, f"RSS {levels} KiB"
        metrics = httpx.get(f"{served.url}/metrics").text
        assert 'reason="internal"' not in metrics
