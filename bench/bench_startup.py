"""Start-up to ready: from launching ``fcm-people serve`` to ``GET /readyz`` answering 200.

Launches the real command (``python -m service.cli serve``, as the ``fcm-people`` script runs
it) ``--launches`` times on a free loopback port, polls ``/readyz`` every 5 ms and stops the
service with SIGINT once it is ready.  Prints the median, minimum and maximum over the
launches, and where the time went, from the service's own JSON log lines (their ``ts``
against the launch time):

- ``imports + settings``: launch until the lifespan starts loading (the ``loading models``
  line): the interpreter, the service's imports, the settings, uvicorn's start;
- ``models``: the lifespan's ``models loaded in`` figure (shape model, targets, colour table,
  detection processes with ``--processes``);
- ``zenoh``: the models loaded until ``Zenoh front end started`` (the session opened, its
  subscriber and queryables declared);
- the rest until the first 200 (the start-up objects frozen, uvicorn binding its socket, the
  poll's own granularity).

Prints figures only; never asserts.  The target is ready within 3 s, median.

    python bench/bench_startup.py [--launches 7] [--no-zenoh] [--processes N] [--with-target]

``--with-target`` serves a copy of the shipped models with one target profile (trained here
from the shipped generic negatives' histograms, no frame needed): a detector with targets
builds the colour table before it is ready (``Detector``), one without builds it in the
background (``service.pipeline.warm_colour_table``).

Zenoh runs in peer mode, as ``fcm-people serve`` does by default, with scouting off (a
configuration file written to a temporary folder): on a shared machine multicast scouting
would find other sessions.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 3.0


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _log_times(log: str, launched: float) -> dict[str, float]:
    """Seconds after launch of the lifespan's log lines, and the models' own figure."""
    found: dict[str, float] = {}
    for line in log.splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        msg, ts = str(entry.get("msg", "")), float(entry.get("ts", 0.0))
        if msg.startswith("loading models"):
            found.setdefault("loading", ts - launched)
        elif msg.startswith("models loaded in"):
            found.setdefault("loaded", ts - launched)
            found.setdefault("models_s", float(msg.split()[3]) / 1000.0)
        elif msg.startswith("Zenoh front end started"):
            found.setdefault("zenoh", ts - launched)
    return found


def models_with_target(folder: Path) -> Path:
    """A copy of the shipped models plus ``targets/bench.json``: a target trained on the first
    shipped generic histogram against the others (a profile like any enrolled one)."""
    import shutil

    sys.path.insert(0, str(REPO))
    from service.core.models import save_model
    from service.targets import load_generic_negatives, shipped_generic_negatives, train_target

    models = folder / "models"
    shutil.copytree(REPO / "models", models)
    path = shipped_generic_negatives(models)
    assert path is not None, "models/generic_negatives.json is missing"
    histograms = load_generic_negatives(path).histograms
    model = train_target(histograms[:1], histograms[1:], name="bench")
    (models / "targets").mkdir(exist_ok=True)
    save_model(model, models / "targets" / "bench.json")
    return models


def launch(args: list[str], env: dict[str, str], timeout: float = 60.0) -> dict[str, float]:
    """One launch: seconds to ready, and the log's phases."""
    port = _free_port()
    cmd = [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--log-format", "json", "--log-level", "info", *args]
    url = f"http://127.0.0.1:{port}/readyz"
    with tempfile.TemporaryFile() as log, httpx.Client(timeout=1.0) as client:
        launched = time.time()
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
        ready = None
        try:
            while time.perf_counter() - start < timeout:
                if proc.poll() is not None:
                    break
                try:
                    if client.get(url).status_code == 200:
                        ready = time.perf_counter() - start
                        break
                except httpx.TransportError:
                    pass
                time.sleep(0.005)
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.seek(0)
        text = log.read().decode(errors="replace")
    if ready is None:
        raise RuntimeError(f"the service was not ready within {timeout} s (exit {proc.returncode}):\n{text}")
    return {"ready": ready, **_log_times(text, launched)}


def _stats(values: list[float]) -> str:
    if not values:
        return "n/a"
    return f"median {statistics.median(values):5.2f} s  min {min(values):5.2f} s  max {max(values):5.2f} s"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--launches", type=int, default=7)
    parser.add_argument("--no-zenoh", action="store_true", help="HTTP only (fcm-people serve --no-zenoh)")
    parser.add_argument("--processes", type=int, default=0, help="detection processes (--processes N)")
    parser.add_argument(
        "--with-target", action="store_true", help="serve models with one target profile (see above)"
    )
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as folder:
        serve_args = ["--processes", str(args.processes)]
        if args.with_target:
            serve_args += ["--models", str(models_with_target(Path(folder)))]
        if args.no_zenoh:
            serve_args.append("--no-zenoh")
        else:
            config = Path(folder) / "zenoh.json5"
            config.write_text(
                json.dumps({"scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}})
            )
            serve_args += ["--mode", "peer", "--listen", "tcp/127.0.0.1:0", "--config", str(config)]
        env = {**os.environ}
        runs = []
        shown = serve_args[:2] + (["--no-zenoh"] if args.no_zenoh else [])
        shown += ["--models COPY-WITH-ONE-TARGET"] if args.with_target else []
        print(
            f"fcm-people serve {' '.join(shown)}: {args.launches} launches, "
            "launch -> GET /readyz 200 (polled every 5 ms)"
        )
        for i in range(args.launches):
            runs.append(launch(serve_args, env))
            print(f"  launch {i + 1}: ready after {runs[-1]['ready']:.2f} s")

    def phase(name: str) -> list[float]:
        return [r[name] for r in runs if name in r]

    imports = phase("loading")
    models = phase("models_s")
    zenoh = [r["zenoh"] - r["loaded"] for r in runs if "zenoh" in r and "loaded" in r]
    rest = [r["ready"] - r.get("zenoh", r.get("loaded", 0.0)) for r in runs]
    print(f"\n  {'start-up to ready':<30} {_stats(phase('ready'))}   target <= {TARGET_S:g} s (median)")
    print(f"  {'  imports + settings':<30} {_stats(imports)}")
    print(f"  {'  models (lifespan figure)':<30} {_stats(models)}")
    if zenoh:
        print(f"  {'  Zenoh session + keys':<30} {_stats(zenoh)}")
    print(f"  {'  the rest (freeze, bind, poll)':<30} {_stats(rest)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
