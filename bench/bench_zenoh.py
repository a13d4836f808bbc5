"""Zenoh end to end: frame -> result latency and throughput on loopback, with real 640x480 frames.

Runs the service's Zenoh front end in a child process (its own interpreter, as in production)
and a robot peer here.  Prints figures beside the targets; never asserts.

    python bench/bench_zenoh.py                 # 60 s at 30 fps, then the throughput run
    python bench/bench_zenoh.py --seconds 10 --robots 4 --workers 2
    python bench/bench_zenoh.py --processes 2    # detection in 2 worker processes
    python bench/bench_zenoh.py --scenes         # office1 and the real scenes of ../shared/data in turn

Phases
------
1. latency: one robot publishes the office1 frame (640x480 depth + colour, ~1.5 MB; with
   ``--scenes``, office1 and the real scenes of ``../shared/data`` in turn) at
   ``--fps`` for ``--seconds``; frame -> result latency p50/p99 over the results that came
   back (frames replaced by a newer one before processing are counted as dropped).  The same
   run with a null detector (returns no domains at once) gives the front end's own share.
2. throughput: ``--robots`` robots, each publishing its next frame as soon as its previous
   result arrives (closed loop), for ``--throughput-seconds``: results per second, and the
   CPU time the service (all its processes, from ``/proc``) and the robots spent per result.
3. memory: VmRSS and VmHWM (peak) of the service process, and of its whole process tree
   (the service plus its detection processes with ``--processes N``).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import zenoh  # noqa: E402

from client import wire  # noqa: E402
from service.core.frame import Frame, Intrinsics  # noqa: E402
from service.core.io import frame_from_files  # noqa: E402
from service.zenoh_front import zenoh_config  # noqa: E402

FIXTURES = REPO / "tests" / "fixtures"
NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
TARGETS = {"p50_ms": 8.0, "p99_ms": 20.0, "fps": 120.0, "rss_mb": 250.0}


def office_frame() -> Frame:
    return frame_from_files(
        FIXTURES / "office1_depth_mm.png",
        FIXTURES / "office1_rgb.png",
        intrinsics=Intrinsics(525.0, 525.0, 320.0, 240.0),
    )


def data_scenes() -> list[Frame]:
    """The 640x480 real scenes of ``../shared/data`` (MOSD, UvA, Open3D, PCL; some with colour),
    for ``--scenes``: read here, never copied."""
    from service.datasets import data_root, depth_scenes

    frames = [scene.load() for scene in depth_scenes(data_root())]
    return [f for f in frames if f.shape == (480, 640)]


def encode(frame: Frame, frame_id: str) -> bytes:
    return wire.encode_frame(frame.depth, intrinsics=frame.intrinsics, color=frame.color, frame_id=frame_id)


# --------------------------------------------------------------------------------------------
# the service side (child process)
# --------------------------------------------------------------------------------------------


class NullDetector:
    """Answers every frame at once with no domains: the front end's own cost."""

    def detect(self, frame: Frame, *, floor_prior: Any = None) -> Any:
        from service.core.results import Detection

        return Detection(domains=(), timings={"total_ms": 0.0}, frame_id=frame.frame_id, shape=frame.shape)


def serve(endpoint: str, workers: int, null: bool, processes: int = 0, heap_pad: bool = True) -> None:
    from service.core.loading import load_detector
    from service.memory import freeze_startup_objects, keep_freed_heap
    from service.processes import DetectionProcesses
    from service.settings import Settings
    from service.zenoh_front import ZenohFront, ZenohOptions

    if heap_pad:
        keep_freed_heap()  # as ``fcm-people serve`` does (its worker processes do it themselves)
    detector: Any = NullDetector() if null else load_detector()
    settings = Settings(zenoh_mode="peer", zenoh_listen=[endpoint], workers=workers)
    options = replace(ZenohOptions.from_settings(settings, config_overrides=NO_SCOUTING), query_workers=1)
    pool = None if null or processes < 1 else DetectionProcesses(processes).start()  # before the session
    if pool is not None:
        pool.targets_changed(detector)  # the workers detect with exactly this detector's targets
    try:
        with ZenohFront(detector, options, processes=pool) as front:
            freeze_startup_objects()  # as the service's lifespan does
            print("ready", flush=True)
            sys.stdin.read()  # until the parent closes our stdin
            stats = front.stats
            print(f"stats received={stats.frames_received} dropped={stats.frames_dropped}", file=sys.stderr)
    finally:
        if pool is not None:
            pool.close()


def rss_mb(pid: int) -> tuple[float, float]:
    fields = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        fields[key] = value.strip()
    return int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024


def tree_pids(pid: int) -> list[int]:
    """``pid`` and all its descendants (from /proc/<pid>/task/*/children)."""
    pids, todo = [], [pid]
    while todo:
        current = todo.pop()
        pids.append(current)
        for task in Path(f"/proc/{current}/task").glob("*"):
            try:
                todo += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                pass
    return pids


def pss_mb(pid: int) -> float:
    """Proportional set size (shared pages divided among the processes sharing them)."""
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        if line.startswith("Pss:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def tree_usage(pid: int) -> tuple[float, int]:
    """CPU seconds (user + system) and minor page faults so far of ``pid``'s process tree."""
    ticks, faults = 0, 0
    for p in tree_pids(pid):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue
        faults += int(fields[7])  # minflt (field 10 of proc(5))
        ticks += int(fields[11]) + int(fields[12])  # utime + stime (fields 14, 15)
    return ticks / os.sysconf("SC_CLK_TCK"), faults


def tree_rss_mb(pid: int) -> tuple[float, float, int, float]:
    """Summed VmRSS and VmHWM of ``pid``'s process tree, how many processes it has, and its
    summed PSS (RSS counts shared pages once per process, so its sum overstates; PSS does not)."""
    total, peak, pss, pids = 0.0, 0.0, 0.0, tree_pids(pid)
    for p in pids:
        try:
            rss, hwm = rss_mb(p)
            pss += pss_mb(p)
        except OSError:
            continue
        total, peak = total + rss, peak + hwm
    return total, peak, len(pids), pss


NO_SCOUTING_JSON5 = '{"scouting": {"multicast": {"enabled": false}, "gossip": {"enabled": false}}}'


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Service:
    """The service under test, in a process of its own.

    By default the real command, ``fcm-people serve`` (``python -m service.cli serve``) with its
    default settings but for the addresses: HTTP on a free loopback port, Zenoh in peer mode
    listening on another, scouting off (``--config``); ready once ``/readyz`` answers 200.  So
    everything the service does per frame is measured, and all it holds: the FastAPI app and
    uvicorn, the metrics, the target registry and its recent frames (enrolment by reference,
    up to ``enrol_cache_bytes``), the floor tracks.  ``workers`` and ``processes`` are passed
    only when set (0: the service's defaults).

    With ``front_only`` (the null detector, ``--front-only``, ``--no-heap-pad``) it is the bare
    Zenoh front end with a detector, in a child of this script (``--serve``): no app, no
    metrics, no recent frames.
    """

    def __init__(
        self,
        workers: int,
        null: bool = False,
        processes: int = 0,
        heap_pad: bool = True,
        front_only: bool = False,
    ) -> None:
        self.endpoint = f"tcp/127.0.0.1:{_free_port()}"
        self.http: str | None = None
        self.proc: subprocess.Popen[Any]
        self._folder = tempfile.TemporaryDirectory()
        self._log = open(Path(self._folder.name) / "service.log", "w+b")
        if null or front_only or not heap_pad:
            cmd = [sys.executable, __file__, "--serve", self.endpoint, "--workers", str(max(1, workers))]
            if null:
                cmd.append("--null")
            if not heap_pad:
                cmd.append("--no-heap-pad")
            if processes:
                cmd += ["--processes", str(processes)]
            self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            assert self.proc.stdout is not None
            line = self.proc.stdout.readline()
            if line.strip() != "ready":
                raise RuntimeError(f"service did not start: {line!r}")
            return
        config = Path(self._folder.name) / "zenoh.json5"
        config.write_text(NO_SCOUTING_JSON5)
        port = _free_port()
        cmd = [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
        cmd += ["--mode", "peer", "--listen", self.endpoint, "--config", str(config)]
        cmd += ["--log-level", "warning"]
        cmd += ["--processes", str(processes)] if processes else []
        cmd += ["--workers", str(workers)] if workers else []
        self.http = f"http://127.0.0.1:{port}"
        self.proc = subprocess.Popen(
            cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=self._log, stderr=self._log
        )
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"fcm-people serve exited with {self.proc.returncode}:\n{self._output()}")
            try:
                if httpx.get(f"{self.http}/readyz", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.05)
        self.proc.kill()
        raise RuntimeError(f"fcm-people serve was not ready within 120 s:\n{self._output()}")

    def _output(self) -> str:
        self._log.flush()
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def counters(self) -> dict[str, float]:
        """The service's frame counters from ``/metrics`` (summed over robots), when it is the
        real service."""
        if self.http is None:
            return {}
        totals: dict[str, float] = {}
        for line in httpx.get(f"{self.http}/metrics", timeout=5.0).text.splitlines():
            name, _, value = line.partition(" ")
            metric = name.split("{")[0]
            if metric.startswith("fcm_people_") and metric.endswith("_total"):
                totals[metric] = totals.get(metric, 0.0) + float(value)
        return totals

    def close(self) -> None:
        if self.http is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        else:
            counts = self.counters()
            shown = " ".join(
                f"{name}={counts.get(f'fcm_people_{name}_total', 0):.0f}"
                for name in ("frames_received", "frames_dropped", "results_published", "errors")
            )
            print(f"stats {shown}", file=sys.stderr)
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            print("service did not exit within 30 s; killing it", file=sys.stderr)
            self.proc.kill()
            self.proc.wait()
        if self.http is not None and self.proc.returncode not in (0, -signal.SIGINT):
            print(f"fcm-people serve exited with {self.proc.returncode}:\n{self._output()}", file=sys.stderr)
        self._log.close()
        self._folder.cleanup()


# --------------------------------------------------------------------------------------------
# the robot side
# --------------------------------------------------------------------------------------------


class Robot:
    """One robot: a BLOCK publisher of frames and a subscriber to its results."""

    def __init__(self, session: zenoh.Session, name: str) -> None:
        self.name = name
        self.sent: dict[str, float] = {}
        self.latencies: list[float] = []
        self.detector_ms: list[float] = []
        self.stages: list[dict[str, float]] = []  # the detector's own timings of each result
        self.domains: list[int] = []  # gated domains in each result
        self.errors = 0
        self.arrived = threading.Event()
        self.lock = threading.Lock()
        self.publisher = session.declare_publisher(
            f"fcm/{name}/frame", congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.subscriber = session.declare_subscriber(f"fcm/{name}/detections", self._on_result)
        matched = threading.Event()
        listener = self.publisher.declare_matching_listener(lambda s: s.matching and matched.set())
        if not (self.publisher.matching_status.matching or matched.wait(20)):
            raise RuntimeError("the service's subscriber was never matched")
        listener.undeclare()

    def _on_result(self, sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        result = wire.decode_result(sample.payload.to_bytes())
        with self.lock:
            sent = self.sent.pop(str(result.get("frame_id")), None)
            if wire.is_error(result) or sent is None:
                self.errors += 1
            else:
                self.latencies.append((now - sent) * 1000.0)
                self.detector_ms.append(float(result["timings"].get("total_ms", 0.0)))
                self.stages.append({k: float(v) for k, v in result["timings"].items()})
                self.domains.append(len(result.get("domains", ())))
        self.arrived.set()

    def put(self, payload: bytes, frame_id: str) -> None:
        with self.lock:
            self.sent[frame_id] = time.perf_counter()
        self.publisher.put(payload)


def latency_run(
    endpoint: str, frames: list[Frame], fps: float, seconds: float, warmup: int = 10
) -> dict[str, Any]:
    conf = zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING)
    with zenoh.open(conf) as session:
        robot = Robot(session, "lat")
        for i in range(warmup):  # shared-memory pool and first-call costs
            robot.arrived.clear()
            robot.put(encode(frames[i % len(frames)], f"warm-{i}"), f"warm-{i}")
            robot.arrived.wait(5)
        with robot.lock:
            robot.latencies.clear()
            robot.detector_ms.clear()
            robot.stages.clear()
            robot.domains.clear()
            robot.errors = 0
            robot.sent.clear()
        period = 1.0 / fps
        n = int(seconds * fps)
        start = time.perf_counter()
        for i in range(n):
            due = start + i * period
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)  # pacing the sender, not synchronising a test
            frame_id = f"f{i}"
            robot.put(encode(frames[i % len(frames)], frame_id), frame_id)
        deadline = time.perf_counter() + 5
        while time.perf_counter() < deadline:
            with robot.lock:
                if not robot.sent or len(robot.latencies) + robot.errors >= n:
                    break
            robot.arrived.wait(0.2)
            robot.arrived.clear()
        with robot.lock:
            lat = np.array(robot.latencies)
            det = np.array(robot.detector_ms)
            stages, domains = list(robot.stages), np.array(robot.domains)
            lost, errors = len(robot.sent), robot.errors
    return {
        "sent": n, "results": len(lat), "dropped": lost, "errors": errors, "lat": lat, "det": det,
        "stages": stages, "domains": domains,
    }  # fmt: skip


def stage_p50s(stages: list[dict[str, float]]) -> dict[str, float]:
    """The median of each stage the detector timed (its own names, in its order; a stage
    missing from some results counts as 0 ms there)."""
    names: dict[str, None] = {}
    for timings in stages:
        names.update(dict.fromkeys(timings))
    return {name: pct(np.array([t.get(name, 0.0) for t in stages]), 50) for name in names}


def throughput_run(endpoint: str, frames: list[Frame], robots: int, seconds: float) -> dict[str, Any]:
    conf = zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING)
    stop = threading.Event()
    counts = [0] * robots
    with zenoh.open(conf) as session:
        fleet = [Robot(session, f"tp{i}") for i in range(robots)]

        def drive(index: int) -> None:
            robot, seq = fleet[index], 0
            while not stop.is_set():
                robot.arrived.clear()
                frame_id = f"{robot.name}-{seq}"
                robot.put(encode(frames[(seq + index) % len(frames)], frame_id), frame_id)
                if robot.arrived.wait(10):
                    counts[index] += 1
                seq += 1

        threads = [threading.Thread(target=drive, args=(i,), daemon=True) for i in range(robots)]
        start = time.perf_counter()
        for t in threads:
            t.start()
        time.sleep(seconds)  # the measurement window
        stop.set()
        elapsed = time.perf_counter() - start
        for t in threads:
            t.join(15)
        lat = np.concatenate([np.array(r.latencies) for r in fleet])
    return {"results": sum(counts), "fps": sum(counts) / elapsed, "lat": lat}


def pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=60.0, help="latency run at --fps (default 60)")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--throughput-seconds", type=float, default=20.0)
    parser.add_argument("--robots", type=int, default=4, help="robots in the throughput run")
    parser.add_argument(
        "--workers",
        type=int,
        default=0,
        help="service worker threads (0: as the service does, one per process, at least one)",
    )
    parser.add_argument(
        "--processes", type=int, default=0, help="detection worker processes (0: detect in the threads)"
    )
    parser.add_argument("--serve", metavar="ENDPOINT", help=argparse.SUPPRESS)
    parser.add_argument(
        "--no-heap-pad",
        dest="heap_pad",
        action="store_false",
        help="serve with glibc's default trimming, not service.memory.keep_freed_heap (for the A/B; "
        "the service process only: detection processes keep their pad)",
    )
    parser.add_argument(
        "--scenes",
        action="store_true",
        help="cycle office1 and the 640x480 real scenes of ../shared/data (MOSD, UvA, Open3D, PCL) "
        "instead of office1 alone",
    )
    parser.add_argument(
        "--front-only",
        action="store_true",
        help="serve the bare Zenoh front end in a child of this script (no FastAPI app, metrics or "
        "recent frames), as this benchmark did before it ran fcm-people serve",
    )
    parser.add_argument("--null", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    requested_workers = args.workers  # 0: the service's own default
    args.workers = args.workers or max(1, args.processes)  # as service.settings.Settings does
    if args.serve:
        serve(args.serve, args.workers, args.null, args.processes, args.heap_pad)
        return

    frames = [office_frame()]
    size = len(encode(frames[0], "f0"))
    print(f"frame: office1 640x480 depth + colour, {size / 1e6:.2f} MB on the wire")
    if args.scenes:
        try:
            frames += data_scenes()
        except FileNotFoundError as exc:
            parser.error(f"--scenes needs ../shared/data: {exc}")
        print(f"  cycling with {len(frames) - 1} real 640x480 scenes of ../shared/data, in turn")
    real_service = args.heap_pad and not args.front_only
    print(
        f"host: {os.cpu_count()} CPUs; service: {args.workers} workers, {args.processes} detection "
        "processes, peer mode, loopback TCP + shm; "
        + ("fcm-people serve (default settings)" if real_service else "the bare Zenoh front end")
    )
    load = os.getloadavg()
    print(f"load average at the start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")

    null_seconds = min(args.seconds, 10.0)
    service = Service(args.workers, null=True, heap_pad=args.heap_pad)
    try:
        null_before = tree_usage(service.proc.pid)
        null = latency_run(service.endpoint, frames, args.fps, null_seconds)
        null_cpu_ms = (tree_usage(service.proc.pid)[0] - null_before[0]) * 1000 / max(null["results"], 1)
    finally:
        service.close()

    service = Service(
        requested_workers if real_service else args.workers,
        processes=args.processes,
        heap_pad=args.heap_pad,
        front_only=args.front_only,
    )
    try:
        rss_idle = rss_mb(service.proc.pid)
        tree_idle = tree_rss_mb(service.proc.pid)
        before = tree_usage(service.proc.pid)
        real = latency_run(service.endpoint, frames, args.fps, args.seconds)
        between, own_cpu = tree_usage(service.proc.pid), time.process_time()
        tp = throughput_run(service.endpoint, frames, args.robots, args.throughput_seconds)
        after, own_cpu = tree_usage(service.proc.pid), time.process_time() - own_cpu
        rss, hwm = rss_mb(service.proc.pid)
        tree = tree_rss_mb(service.proc.pid)
    finally:
        service.close()

    def row(name: str, value: float, target: str, unit: str = "ms") -> None:
        print(f"  {name:<44} {value:10.2f} {unit:<4} target {target}")

    print(f"\n1. latency at {args.fps:g} fps, one robot")
    print(f"   null detector ({null_seconds:g} s): {null['results']}/{null['sent']} results")
    row("front end + Zenoh p50", pct(null["lat"], 50), f"<= {TARGETS['p50_ms']:g} ms")
    row("front end + Zenoh p99", pct(null["lat"], 99), f"<= {TARGETS['p99_ms']:g} ms")
    row("front end + Zenoh CPU per result", null_cpu_ms, "-")
    print(
        f"   real detector ({args.seconds:g} s): {real['results']}/{real['sent']} results, "
        f"{real['dropped']} dropped (latest frame wins), {real['errors']} error payloads"
    )
    row("frame -> result p50", pct(real["lat"], 50), f"<= {TARGETS['p50_ms']:g} ms")
    row("frame -> result p99", pct(real["lat"], 99), f"<= {TARGETS['p99_ms']:g} ms")
    row("  of which detector p50 (result timings)", pct(real["det"], 50), "-")
    row("  latency - detector p50", pct(real["lat"] - real["det"], 50), "-")
    row("  of which detector p99", pct(real["det"], 99), "-")
    row("  latency - detector p99", pct(real["lat"] - real["det"], 99), "-")
    if len(real["domains"]):
        row("  gated domains per result (mean)", float(np.mean(real["domains"])), "-", "")
    stages = stage_p50s(real["stages"])
    if stages:
        print("   the detector's stages, p50 (ms, from the results' timings):")
        names = [n for n in stages if n != "total_ms"]
        for i in range(0, len(names), 4):
            print("     " + "  ".join(f"{n} {stages[n]:.2f}" for n in names[i : i + 4]))
    row("service CPU per result", (between[0] - before[0]) * 1000 / max(real["results"], 1), "-")
    row("service minor page faults per result", (between[1] - before[1]) / max(real["results"], 1), "-", "")
    print(f"\n2. throughput, {args.robots} robots closed loop, {args.throughput_seconds:g} s")
    row("sustained results/s", tp["fps"], f">= {TARGETS['fps']:g}/s per 2-core instance", "/s")
    row("latency p50 under load", pct(tp["lat"], 50), "-")
    # The robots run on the same 2 cores.  With detection processes, what the service itself
    # uses per result bounds what 2 cores of its own could sustain: an upper bound, reached
    # only if its work spread evenly over both, not a measurement.  (Detecting in threads,
    # the GIL keeps detection on about one core, so there is no such bound.)
    service_cpu_ms = (after[0] - between[0]) * 1000 / max(tp["results"], 1)
    row("service CPU per result (all its processes)", service_cpu_ms, "-")
    row("robots' CPU (this process) per result", own_cpu * 1000 / max(tp["results"], 1), "-")
    if args.processes >= 2:
        bound = 2000 / max(service_cpu_ms, 1e-9)
        row("2 cores / service CPU per result", bound, "upper bound, not measured", "/s")
    print("\n3. service process memory")
    row("RSS after start", rss_idle[0], "-", "MB")
    row("RSS at the end", rss, f"<= {TARGETS['rss_mb']:g} MB", "MB")
    row("peak RSS (VmHWM)", hwm, f"<= {TARGETS['rss_mb']:g} MB", "MB")
    print(f"   process tree ({tree[2]} processes: service + detection processes)")
    row("tree RSS after start", tree_idle[0], "-", "MB")
    row("tree RSS at the end", tree[0], f"<= {TARGETS['rss_mb']:g} MB", "MB")
    row("tree PSS at the end (shared pages split)", tree[3], f"<= {TARGETS['rss_mb']:g} MB", "MB")
    row("tree peak RSS (sum of VmHWM)", tree[1], f"<= {TARGETS['rss_mb']:g} MB", "MB")
    load = os.getloadavg()
    print(f"load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
