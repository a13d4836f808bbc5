"""How soon results come back after a Zenoh router restarts, for each mode pairing.

A router (a Python session in router mode, as ``docker/zenoh-router/router.py``, multicast
scouting off) runs in a subprocess on a loopback port; the service's Zenoh front end (in this
process, shipped models) and a robot (``client.ZenohSender``) both connect to it.  Each restart
kills the router (SIGKILL: no goodbye on its links), waits ``--down`` seconds, starts it again,
and measures the time from the new router's listening until a robot gets a result again, by a
detect query (request/reply) and by a published frame (pub/sub).  Prints one row per pairing.

    python bench/reconnect.py [--restarts 3] [--down 2] [--zenoh-defaults]

``--zenoh-defaults`` drops the reconnection settings ``client.zenoh_sender.zenoh_config`` adds
(``RECONNECT_DEFAULTS``), to compare with zenoh's own (retry after 1, 2, then every 4 s).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from fuzzing import base_frames  # noqa: E402
from servers import free_port  # noqa: E402

import client.zenoh_sender as zs  # noqa: E402
from client.errors import ClientError  # noqa: E402
from service.core.loading import load_detector  # noqa: E402
from service.settings import Settings  # noqa: E402
from service.zenoh_front import ZenohFront, ZenohOptions  # noqa: E402

NO_MULTICAST = {"scouting/multicast/enabled": False}
ROUTER = textwrap.dedent(
    """
    import json, signal, sys, threading, zenoh
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with zenoh.open(conf) as session:
        print("up", flush=True)
        stop.wait()
    """
)


def start_router(endpoint: str) -> tuple[subprocess.Popen[str], float]:
    proc = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.strip() == "up", line
    return proc, time.monotonic()


def until_result(sender: zs.ZenohSender, frame: bytes, how: str, limit: float = 30.0) -> float:
    """Seconds until ``sender`` gets a result by ``how`` (``query`` or ``pub``), or ``limit``."""
    start = time.monotonic()
    while time.monotonic() - start < limit:
        try:
            if how == "query":
                sender.detect(frame, timeout=0.3)
            else:
                sender.send_and_wait(frame, timeout=0.3)
            return time.monotonic()
        except ClientError:
            time.sleep(0.02)
    return float("inf")


def run_pairing(service_mode: str, robot_mode: str, restarts: int, down: float) -> dict[str, list[float]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    frame = base_frames()[0]
    router, _ = start_router(endpoint)
    settings = Settings(zenoh_mode=service_mode, zenoh_connect=[endpoint])
    options = ZenohOptions.from_settings(settings, config_overrides=NO_MULTICAST)
    out: dict[str, list[float]] = {"query": [], "pub": []}
    with ZenohFront(load_detector(), options) as front:
        del front
        with zs.ZenohSender("r1", mode=robot_mode, connect=[endpoint], overrides=NO_MULTICAST) as sender:
            assert until_result(sender, frame, "query", 20.0) < float("inf"), "never connected"
            for _ in range(restarts):
                router.kill()
                router.wait()
                time.sleep(down)
                router, up = start_router(endpoint)
                for how in ("query", "pub"):
                    out[how].append(until_result(sender, frame, how) - up)
    router.terminate()
    router.wait(10)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--restarts", type=int, default=3, help="router restarts per pairing")
    parser.add_argument("--down", type=float, default=2.0)
    parser.add_argument("--zenoh-defaults", action="store_true")
    args = parser.parse_args()
    if args.zenoh_defaults:
        zs.RECONNECT_DEFAULTS.clear()
    print(f"reconnection settings: {zs.RECONNECT_DEFAULTS or 'zenoh defaults'}; router down {args.down} s")
    print(f"{'service':<8} {'robot':<8} {'query: s after return (each restart)':<40} pub/sub")
    for service_mode, robot_mode in (("client", "client"), ("peer", "client"), ("peer", "peer")):
        got = run_pairing(service_mode, robot_mode, args.restarts, args.down)

        def cell(values: list[float]) -> str:
            shown = " ".join("never" if v == float("inf") else f"{v:.2f}" for v in values)
            return f"{shown}  (max {max(values):.2f})" if all(v < float("inf") for v in values) else shown

        print(f"{service_mode:<8} {robot_mode:<8} {cell(got['query']):<40} {cell(got['pub'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
