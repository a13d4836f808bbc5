"""Detection in worker processes: a pool that runs :mod:`service.pipeline` in other interpreters.

Why processes
-------------
``Detector.detect`` is numpy/OpenCV work that holds the GIL most of the time (about 8-20 ms a
640x480 frame): two detection threads give no more frames per second than one.  With
``detect_processes = N > 0`` the service starts N worker processes (the ``spawn`` start
method: a fresh interpreter, never a fork of a process that has a Zenoh session open) in the
lifespan, *before* the Zenoh session is opened; each loads its own :class:`Detector` with the
shape model of the mode from the model directory and takes its targets from the parent (see
Targets).  The detection threads of HTTP and
Zenoh stay as they are; each takes an idle worker, sends it the task and waits for the answer
(waiting on a pipe releases the GIL), so at most one task is in flight per process and the
existing bounds (threads, ``max_inflight``, latest-frame-wins slots, the query backlog) still
hold.

The protocol (no pickle)
------------------------
Over a ``multiprocessing`` pipe, as raw byte messages: a task is a small JSON header
(``keep``, ``overlay``, ``max_bytes``, and ``targets`` when the worker is behind) then the
frame's wire bytes (``client.wire``); the reply
is a JSON header (status, timings, decode time, frame id, and for the recent-frames cache each
gated domain's human membership, decision, pixel count and -- for human domains of a frame
with colour -- its 13-bin fuzzy colour histogram, or its 32 body-part features when the target
method is ``parts``) then the encoded result and the optional
PNG.  The worker computes the histograms of human domains that detection did not compute (no
targets loaded), as :func:`service.recent.cached_frame` would at enrolment: measured 2.8 ms
for the 46.7k-pixel person of ``tests/fixtures/person.pcd`` against a 10.7 ms ``detect_kept``
(median of 50; 1.9 ms in ``bench/bench_targets.py``), and only for frames with a frame id and
colour while no target is loaded (with targets, detection's own histograms are reused).  In
exchange nothing but 13 floats per person crosses the pipe (not a ~0.3 MB colour box) and the
cache keeps no crops.

Targets
-------
:meth:`DetectionProcesses.targets_changed` is a :class:`~service.targets.TargetRegistry`
listener (the lifespan also calls it once at start): it takes the new detector's target set,
in its order, as model JSON (exact centres, no provenance) and bumps the target-set version.
The parent knows which version each worker holds; a task for a worker that is behind carries
the whole set (a few hundred bytes a target) and the worker swaps its detector's targets before
detecting.  So the next frame after an enrolment carries the new target, a worker never reads
the profile files (an unreadable file in ``targets/`` cannot stop it), and both paths give the
same targets in the same order.  A restarted worker starts behind and is brought up to date
by its first task.

Failures
--------
A worker that dies (or does not answer within ``task_timeout_s``) is killed and replaced in
the background; its task raises :class:`WorkerFailed` (HTTP 500 ``internal``, Zenoh
``internal`` error payload / ``reply_err``), never a hang.  An unexpected exception inside the
worker comes back as :class:`WorkerFailed` too, and the worker carries on.  :meth:`close`
asks the workers to stop, then terminates and kills them, all within ``timeout``.  Workers
ignore SIGINT (a Ctrl-C reaches the whole process group; the parent shuts them down), and
exit on their own when the parent's end of the pipe closes.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import queue
import signal
import threading
import time
from collections.abc import Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from client import wire
from service.core.frame import FloorPlane, Frame, FrameError
from service.frames import FrameTooLarge, frame_from_wire
from service.memory import freeze_startup_objects, keep_freed_heap
from service.pipeline import FEATURE_DTYPE, Outcome, detect_frame, warm_colour_table
from service.recent import CachedDomain, CachedFrame

__all__ = [
    "DetectionProcesses",
    "WorkerFailed",
    "cached_entry",
]

log = logging.getLogger(__name__)


class WorkerFailed(RuntimeError):
    """A worker process died, timed out or raised: the task gets an ``internal`` error."""


def _model_json(model: Any) -> dict[str, Any]:
    """A target model for the pipe: its file's JSON with exact centres and no provenance."""
    data = dict(model.to_json())
    data["centres"] = model.centres.tolist()  # floats' repr round-trips exactly (the file rounds)
    data["provenance"] = {}
    return data


# --------------------------------------------------------------------------------------------
# the worker process
# --------------------------------------------------------------------------------------------


def _load(models_dir: str | None, mode: str) -> Any:
    """The shape model of ``mode`` and no target (the targets come from the parent, exactly)."""
    from service.core.detector import Detector
    from service.core.loading import config_for_mode, default_models_dir, shape_model_path
    from service.core.models import SHAPE_FORMAT, load_model

    folder = Path(models_dir) if models_dir else default_models_dir()
    shape = load_model(shape_model_path(folder, mode), expected_format=SHAPE_FORMAT)  # type: ignore[arg-type]
    detector = Detector(shape, config=config_for_mode(mode))  # type: ignore[arg-type]
    warm_colour_table(detector)  # while the parent starts; a frame that needs it waits for it
    return detector


def cached_entry(robot: str, cached: Mapping[str, Any]) -> CachedFrame:
    """The recent-frames entry of a worker's ``cached`` reply (:meth:`_WorkerState._cached`)."""
    domains = tuple(
        CachedDomain(
            float(d["human"]),
            bool(d["is_human"]),
            int(d["pixel_count"]),
            None if d["histogram"] is None else np.asarray(d["histogram"], dtype=FEATURE_DTYPE),
            part_features=None if d.get("parts") is None else np.asarray(d["parts"], dtype=FEATURE_DTYPE),
        )
        for d in cached["domains"]
    )
    return CachedFrame(robot, str(cached["frame_id"]), bool(cached["has_colour"]), domains)


class _WorkerState:
    """What a worker process holds: its detector (its target set is the parent's, as sent)."""

    def __init__(self, models_dir: str | None, mode: str) -> None:
        self.detector = _load(models_dir, mode)

    def set_targets(self, target_set: list[Any]) -> None:
        """Take the parent's target set ``[[name, model JSON], ...]`` (in the parent's order)."""
        from service.core.models import ClassifierModel

        models = {
            str(name): ClassifierModel.from_json(data, source=f"target {name!r}") for name, data in target_set
        }
        self.detector = self.detector.with_targets(models)

    def run(self, header: Mapping[str, Any], data: bytes, max_pixels: int) -> tuple[dict[str, Any], bytes]:
        if header.get("targets") is not None:
            self.set_targets(header["targets"])
        start = time.perf_counter()
        frame = frame_from_wire(data, max_bytes=int(header["max_bytes"]), max_pixels=max_pixels)
        decode_ms = (time.perf_counter() - start) * 1000.0
        detector = self.detector
        prior = None if header.get("floor_prior") is None else FloorPlane(*header["floor_prior"])
        outcome, analysis = detect_frame(
            detector,
            frame,
            keep=bool(header["keep"]),
            overlay=bool(header["overlay"]),
            decode_ms=decode_ms,
            floor_prior=prior,
        )
        cached = None if analysis is None else self._cached(detector, frame, analysis)
        reply = {
            "status": "ok",
            "timings": outcome.timings,
            "decode_ms": outcome.decode_ms,
            "frame_id": outcome.frame_id,
            "n_domains": outcome.n_domains,
            "cached": cached,
            "png_len": 0 if outcome.png is None else len(outcome.png),
            "floor": outcome.floor,
        }
        return reply, outcome.result + (outcome.png or b"")

    @staticmethod
    def _cached(detector: Any, frame: Frame, analysis: Any) -> dict[str, Any]:
        """What :func:`service.recent.cached_frame` keeps, with every human domain's features for
        the detector's target method computed as enrolment would compute them
        (:func:`service.targets.references.cached_features`): the histogram (paper) or the
        body-part features (parts, 32 floats), instead of a colour box through the pipe."""
        from service.recent import cached_frame
        from service.targets.references import cached_features

        entry = cached_frame("", frame, analysis)
        method = detector.config.target_method
        domains = []
        for domain in entry.domains:
            features = None
            if domain.is_human and entry.has_colour:
                computed = cached_features(detector, domain, method)
                features = [float(v) for v in np.asarray(computed, dtype=FEATURE_DTYPE)]
            domains.append(
                {
                    "human": domain.human,
                    "is_human": domain.is_human,
                    "pixel_count": domain.pixel_count,
                    "histogram": features if method == "paper" else None,
                    "parts": features if method == "parts" else None,
                }
            )
        return {"frame_id": frame.frame_id, "has_colour": entry.has_colour, "domains": domains}


def _worker_main(
    conn: Connection, models_dir: str | None, mode: str, max_pixels: int, logs: tuple[str, str] | None
) -> None:
    """A worker process: configure logging as the server's (``logs``: level and format), load,
    say ready, then answer tasks until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops us; a Ctrl-C reaches us too
    if logs is not None:
        from service.logs import configure_logging

        configure_logging(*logs)
    keep_freed_heap()
    try:
        state = _WorkerState(models_dir, mode)
    except BaseException as exc:
        conn.send_bytes(json.dumps({"status": "failed", "message": f"{type(exc).__name__}: {exc}"}).encode())
        return
    freeze_startup_objects()
    log.info("detection process %d ready (mode %s)", os.getpid(), mode, extra={"pid": os.getpid()})
    conn.send_bytes(json.dumps({"status": "ready", "pid": os.getpid()}).encode())
    while True:
        try:
            head = conn.recv_bytes()
            if not head:  # the stop message
                return
            data = conn.recv_bytes()
        except (EOFError, OSError):  # the parent is gone
            return
        body = b""
        try:
            reply, body = state.run(json.loads(head), data, max_pixels)
        except FrameTooLarge as exc:
            reply = {"status": "too_large", "message": str(exc), "frame_id": getattr(exc, "frame_id", None)}
        except FrameError as exc:
            reply = {"status": "bad_frame", "message": str(exc), "frame_id": getattr(exc, "frame_id", None)}
        except Exception as exc:  # reported to the caller as internal; the worker carries on
            reply = {"status": "internal", "message": f"{type(exc).__name__}: {exc}"}
            log.exception("detection process %d: task failed", os.getpid())
        try:
            conn.send_bytes(json.dumps(reply).encode())
            conn.send_bytes(body)
        except (EOFError, OSError):
            return


# --------------------------------------------------------------------------------------------
# the pool, in the service process
# --------------------------------------------------------------------------------------------


class _Worker:
    def __init__(self, index: int, process: Any, conn: Connection) -> None:
        self.index = index
        self.process = process
        self.conn = conn
        self.version = -1  # the target-set version it holds (-1: none, it starts without targets)

    @property
    def pid(self) -> int | None:
        return int(self.process.pid) if self.process.pid is not None else None


class DetectionProcesses:
    """``n`` worker processes, each with its own detector (see the module docstring).

    ``detect`` may be called from any number of threads: each call takes an idle worker
    (waiting up to ``task_timeout_s`` for one), so at most one task is in flight per process.
    """

    def __init__(
        self,
        n: int,
        models_dir: str | Path | None = None,
        mode: str = "default",
        *,
        max_frame_bytes: int = wire.DEFAULT_MAX_BYTES,
        max_frame_pixels: int = wire.DEFAULT_MAX_PIXELS,
        task_timeout_s: float = 30.0,
        start_timeout_s: float = 120.0,
        log_level: str | None = None,
        log_format: str = "text",
    ) -> None:
        if n < 1:
            raise ValueError(f"need at least one worker process, got {n}")
        self.n = n
        self._args = (
            None if models_dir is None else str(models_dir),
            mode,
            int(max_frame_pixels),
            None if log_level is None else (log_level, log_format),  # as the server logs
        )
        self.max_frame_bytes = int(max_frame_bytes)
        self.task_timeout_s = task_timeout_s
        self.start_timeout_s = start_timeout_s
        self._ctx = multiprocessing.get_context("spawn")
        self._idle: queue.LifoQueue[_Worker] = queue.LifoQueue()  # warmest first
        self._workers: dict[int, _Worker] = {}
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self.version = 0
        self._target_set: list[list[Any]] | None = None  # [[name, model JSON], ...] of ``version``
        self._starting: set[_Worker] = set()  # successors still loading (close() kills them)
        self.restarts = 0

    # -- life cycle --------------------------------------------------------------------------

    def start(self) -> DetectionProcesses:
        """Spawn every worker and wait until each has loaded its detector (in parallel)."""
        pending = [self._spawn(i) for i in range(self.n)]
        try:
            for worker in pending:
                self._await_ready(worker)
        except BaseException:
            for worker in pending:
                self._kill(worker)
            raise
        for worker in pending:
            self._workers[worker.index] = worker
            self._idle.put(worker)
        log.info(
            "%d detection processes up (pids %s)",
            self.n,
            ", ".join(str(w.pid) for w in pending),
            extra={"processes": self.n},
        )
        return self

    def __enter__(self) -> DetectionProcesses:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def pids(self) -> list[int]:
        with self._lock:
            return [w.pid for w in self._workers.values() if w.pid is not None]

    def _spawn(self, index: int) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        process = self._ctx.Process(
            target=_worker_main, args=(child, *self._args), name=f"fcm-detect-{index}", daemon=True
        )
        process.start()
        child.close()  # so that recv() sees EOF when the worker dies
        return _Worker(index, process, parent)

    def _await_ready(self, worker: _Worker) -> None:
        if not worker.conn.poll(self.start_timeout_s):
            raise RuntimeError(
                f"detection process {worker.index} did not start within {self.start_timeout_s} s"
            )
        try:
            hello = json.loads(worker.conn.recv_bytes())
        except (EOFError, OSError):
            raise RuntimeError(
                f"detection process {worker.index} exited while starting "
                f"(exit code {worker.process.exitcode})"
            ) from None
        if hello.get("status") != "ready":
            raise RuntimeError(f"detection process {worker.index} failed to start: {hello.get('message')}")

    def _kill(self, worker: _Worker) -> None:
        try:
            worker.conn.close()
        except OSError:
            pass
        if worker.process.is_alive():
            worker.process.kill()
        worker.process.join(5)

    def _replace(self, worker: _Worker, why: str) -> None:
        """Kill ``worker`` and start its successor in the background."""
        log.error("detection process %s (pid %s) %s; restarting it", worker.index, worker.pid, why)
        self._kill(worker)
        self.restarts += 1
        threading.Thread(
            target=self._restart, args=(worker.index,), name="fcm-detect-restart", daemon=True
        ).start()

    def _restart(self, index: int) -> None:
        delay = 0.5
        while not self._closing.is_set():
            worker = None
            try:
                worker = self._spawn(index)
                with self._lock:
                    if self._closing.is_set():
                        self._kill(worker)
                        return
                    self._starting.add(worker)
                self._await_ready(worker)
            except Exception:
                log.exception("restarting detection process %s failed; retrying in %.1f s", index, delay)
                if worker is not None:
                    with self._lock:
                        self._starting.discard(worker)
                    self._kill(worker)
                self._closing.wait(delay)
                delay = min(delay * 2, 30.0)
                continue
            with self._lock:
                self._starting.discard(worker)
                if self._closing.is_set():
                    self._kill(worker)
                    return
                self._workers[index] = worker
            self._idle.put(worker)
            log.info("detection process %s restarted (pid %s)", index, worker.pid)
            return

    def close(self, timeout: float = 5.0) -> None:
        """Stop every worker within ``timeout`` seconds (stop message, then terminate, then kill)."""
        if self._closing.is_set():
            return
        self._closing.set()
        deadline = time.monotonic() + timeout
        with self._lock:
            workers = list(self._workers.values())
            self._workers.clear()
            starting, self._starting = self._starting, set()
        for worker in starting:  # a successor still loading: nothing to say goodbye to
            self._kill(worker)
        idle: set[int] = set()
        while True:
            try:
                worker = self._idle.get_nowait()
            except queue.Empty:
                break
            idle.add(id(worker))
            try:
                worker.conn.send_bytes(b"")
            except OSError:
                pass
        for worker in workers:
            if id(worker) in idle:
                worker.process.join(max(0.0, min(1.0, deadline - time.monotonic() - 1.0)))
            if worker.process.is_alive():
                worker.process.terminate()
        for worker in workers:
            worker.process.join(max(0.0, deadline - time.monotonic() - 0.5))
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join(0.5)
            try:
                worker.conn.close()
            except OSError:
                pass
        log.info("detection processes stopped")

    # -- targets -----------------------------------------------------------------------------

    def targets_changed(self, detector: Any) -> None:
        """A :class:`~service.targets.TargetRegistry` listener (also called once at start): from
        now on every worker detects with exactly ``detector``'s targets, in its order."""
        target_set = [[name, _model_json(model)] for name, model in detector.targets.items()]
        with self._lock:
            self.version += 1
            self._target_set = target_set

    # -- tasks -------------------------------------------------------------------------------

    def detect(
        self,
        data: bytes,
        *,
        keep: bool = False,
        overlay: bool = False,
        max_bytes: int | None = None,
        floor_prior: FloorPlane | None = None,
    ) -> tuple[Outcome, dict[str, Any] | None]:
        """Detect the wire frame ``data`` in a worker: the outcome and, when ``keep`` and the
        frame has a frame id, what the recent-frames cache keeps of it.  ``max_bytes`` is the
        frame's byte limit (default ``max_frame_bytes``); ``floor_prior`` the plane to fit the
        floor near when the frame has none."""
        worker = self._take_idle()
        with self._lock:
            version, target_set = self.version, self._target_set
        task = {
            "keep": keep,
            "overlay": overlay,
            "max_bytes": self.max_frame_bytes if max_bytes is None else int(max_bytes),
            "targets": target_set if worker.version != version else None,
            "floor_prior": None if floor_prior is None else list(floor_prior.as_tuple()),
        }
        try:
            reply, body = self._exchange(worker, json.dumps(task).encode(), data)
        except WorkerFailed:
            raise
        except BaseException:
            self._replace(worker, "failed mid-task")
            raise
        if target_set is not None and reply["status"] != "internal":  # the targets were taken
            worker.version = version
        self._idle.put(worker)
        status = reply["status"]
        if status == "ok":
            png = None
            if reply["png_len"]:
                split = len(body) - int(reply["png_len"])
                body, png = body[:split], body[split:]
            timings = {k: float(v) for k, v in reply["timings"].items()}
            floor = reply.get("floor")
            outcome = Outcome(
                body,
                timings,
                float(reply["decode_ms"]),
                str(reply["frame_id"]),
                int(reply["n_domains"]),
                png,
                None if floor is None else (None if floor[0] is None else tuple(floor[0]), str(floor[1])),
            )
            return outcome, reply["cached"]
        if status in ("too_large", "bad_frame"):
            exc: FrameError = (FrameTooLarge if status == "too_large" else FrameError)(reply["message"])
            if reply.get("frame_id") is not None:
                exc.frame_id = reply["frame_id"]  # type: ignore[attr-defined]
            raise exc
        raise WorkerFailed(f"detection process error: {reply.get('message')}")

    def _take_idle(self) -> _Worker:
        """An idle worker, waiting up to ``task_timeout_s``; :class:`WorkerFailed` at once when
        :meth:`close` is called meanwhile."""
        deadline = time.monotonic() + self.task_timeout_s
        while not self._closing.is_set():
            try:
                worker = self._idle.get(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                if time.monotonic() >= deadline:
                    raise WorkerFailed(
                        f"no detection process became free within {self.task_timeout_s} s"
                    ) from None
                continue
            if not self._closing.is_set():
                return worker
            self._idle.put(worker)  # for close() to stop
        raise WorkerFailed("the detection processes are shutting down")

    def _exchange(self, worker: _Worker, header: bytes, data: bytes) -> tuple[dict[str, Any], bytes]:
        conn = worker.conn
        try:
            conn.send_bytes(header)
            conn.send_bytes(data)
            if not conn.poll(self.task_timeout_s):
                self._replace(worker, f"did not answer within {self.task_timeout_s} s")
                raise WorkerFailed(f"the detection process did not answer within {self.task_timeout_s} s")
            reply = json.loads(conn.recv_bytes())
            body = conn.recv_bytes()
        except (EOFError, OSError) as exc:
            if self._closing.is_set():
                raise WorkerFailed("the detection processes are shutting down") from None
            self._replace(worker, f"died (exit code {worker.process.exitcode}, {type(exc).__name__})")
            raise WorkerFailed(
                "the detection process died during the detection; it is being restarted"
            ) from None
        return reply, body
