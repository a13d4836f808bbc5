"""The front end: the session, the frame subscriber and workers, the detect queryable."""

from __future__ import annotations

import atexit
import logging
import queue
import threading
import time
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import zenoh

from client.zenoh_sender import zenoh_config  # one config builder for robots and service
from service.auth import check_token, token_of
from service.core.detector import Detector
from service.errors import ErrorCode, ServiceFault, fault_of
from service.floor_tracker import FloorTracker
from service.pipeline import run_detection
from service.settings import Settings
from service.targets import FixedDetector, TargetRegistry

from .options import WILDCARD_CHARS, ZenohOptions, loopback_only
from .replies import JSON, drop, error_payload, reply_err
from .slots import LatestFrameSlots, Offer
from .target_queries import TargetQueries, target_of

__all__ = ["RESERVED_ROBOTS", "FrontStats", "ZenohFront"]

# robot names the service uses itself (HTTP detections are kept and counted as robot "http")
RESERVED_ROBOTS = frozenset({"http"})

log = logging.getLogger("service.zenoh_front")


class _Metrics(Protocol):
    def frame_received(self, robot: str) -> None: ...
    def frame_dropped(self, robot: str) -> None: ...
    def error(self, robot: str, reason: str) -> None: ...
    def result_published(self, robot: str, timings: Mapping[str, float]) -> None: ...


@dataclass(frozen=True)
class _Received:
    payload: bytes
    received: float  # time.perf_counter() when the callback saw it


@dataclass
class FrontStats:
    """Counters kept by the front end itself (the Prometheus metrics are the public view)."""

    frames_received: int = 0
    frames_dropped: int = 0
    results_published: int = 0
    queries_answered: int = 0
    errors: dict[str, int] = field(default_factory=dict)


_OPEN_FRONTS: weakref.WeakSet[ZenohFront] = weakref.WeakSet()


def _close_open_fronts() -> None:
    """Safety net for the zenoh 1.x exit hang: close any front end still open at exit.

    zenoh-python runs each Python callback on a non-daemon thread of its own
    (``handlers.Callback(indirect=True)``, the default), and those threads only end when the
    subscriber or queryable is undeclared: the interpreter then waits for them forever *before*
    ``atexit`` handlers run.  ``threading._register_atexit`` (what ``concurrent.futures`` uses)
    runs before that wait; ``atexit`` is the fallback should the private hook ever go away.
    """
    for front in list(_OPEN_FRONTS):
        front.close(timeout=2.0)


getattr(threading, "_register_atexit", atexit.register)(_close_open_fronts)


class ZenohFront:
    """Subscriber, workers, publisher and queryable around one :class:`Detector`.

    Parameters
    ----------
    source : TargetRegistry or Detector
        Where the detector comes from.  A :class:`~service.targets.TargetRegistry` (the
        service's) is read once per frame (``registry.detector``: the frame after an enrolment
        is detected with the new target set), keeps the recent frames for enrolment by
        reference and enables the targets queryable.  A :class:`Detector` is used as it is
        (a front end without targets, in tests and benches).  Either is shared by every
        worker (a detector is thread-safe and holds no per-frame state).
    settings : service.settings.Settings or ZenohOptions
        Zenoh mode, endpoints, config file, key prefix and limits.
    metrics : ServiceMetrics, optional
        ``frame_received``, ``frame_dropped``, ``error`` and ``result_published`` are called.
    processes : service.processes.DetectionProcesses, optional
        Detect in these worker processes (started before the session is opened) instead of
        in the worker threads; the threads then only wait for them.
    live : service.live.LiveBoard, optional
        Handed every published result with its frame, for the live view (never waits).

    Use ``start()`` then ``close()`` (or ``with ZenohFront(...) as front:``).
    """

    def __init__(
        self,
        source: TargetRegistry | Detector,
        settings: Settings | ZenohOptions,
        metrics: _Metrics | None = None,
        *,
        processes: Any = None,
        floors: FloorTracker | None = None,
        live: Any = None,
    ) -> None:
        targets: TargetRegistry | None = None
        self._source: TargetRegistry | FixedDetector
        if isinstance(source, TargetRegistry):
            self._source = targets = source
        else:
            self._source = FixedDetector(source)
        self.live = live
        self.processes = processes  # service.processes.DetectionProcesses, or None: detect here
        self.options = ZenohOptions.from_settings(settings)
        # each robot's floor, fitted frame by frame, smoothed: the prior of its next frame's fit
        if floors is None and self.options.floor_tracking:
            floors = FloorTracker(self.options.max_robots)
        self.floors = floors
        self.metrics = metrics
        self.targets = targets
        prefix = self.options.prefix
        self.frames_key = f"{prefix}/*/frame"
        self.detect_key = f"{prefix}/*/detect"
        self.targets_key = f"{prefix}/targets/**"  # the listing, and <name>/<action>
        self._targets_queryable: Any = None
        self._targets = (
            None
            if targets is None
            else TargetQueries(
                targets, self.options, self._count_error, lambda: self._count("queries_answered")
            )
        )
        self.stats = FrontStats()
        self._stats_lock = threading.Lock()
        self._slots = LatestFrameSlots(self.options.max_robots)
        self._queries: queue.Queue[zenoh.Query | None] = queue.Queue(self.options.max_pending_queries)
        self._threads: list[threading.Thread] = []
        self._session: zenoh.Session | None = None
        self._subscriber: Any = None
        self._queryable: Any = None
        self._lock = threading.Lock()
        self._started = False
        self._closing = threading.Event()

    @property
    def detector(self) -> Detector:
        """The detector the next frame is detected with."""
        return self._source.detector

    # -- keys --------------------------------------------------------------------------------

    def results_key(self, robot: str) -> str:
        return f"{self.options.prefix}/{robot}/detections"

    def _robot_of(self, key_expr: Any, suffix: str) -> str | None:
        """The robot chunk of ``<prefix>/<robot>/<suffix>``, or None if it is not one plain chunk."""
        key = str(key_expr)
        head, tail = f"{self.options.prefix}/", f"/{suffix}"
        if not (key.startswith(head) and key.endswith(tail)):
            return None
        robot = key[len(head) : len(key) - len(tail)]
        if not robot or "/" in robot or WILDCARD_CHARS & set(robot) or robot in RESERVED_ROBOTS:
            return None
        return robot

    # -- life cycle --------------------------------------------------------------------------

    @property
    def session(self) -> zenoh.Session | None:
        """The open session (None before ``start`` and after ``close``), shared with the ROS 2 front end."""
        return self._session

    @property
    def is_up(self) -> bool:
        """The session is open, the subscriber and queryable are declared, the workers run."""
        session = self._session
        return (
            session is not None
            and not self._closing.is_set()
            and not session.is_closed()
            and all(t.is_alive() for t in self._threads)
        )

    def start(self) -> ZenohFront:
        """Open the session, start the workers, declare the subscriber and the queryable."""
        with self._lock:
            if self._started:
                raise RuntimeError("ZenohFront.start() called twice")
            self._started = True
            opts = self.options
            conf = zenoh_config(
                mode=opts.mode,
                connect=opts.connect,
                listen=opts.listen,
                config_file=opts.config_file,
                overrides=opts.config_overrides,
            )
            loopback = loopback_only(conf)
            if self._targets is not None:
                self._targets.loopback = loopback
            if not loopback and opts.api_token is None and self._targets is not None:
                log.warning(
                    "Zenoh is reachable beyond this machine (it listens or connects off loopback, "
                    "connects to a router, or multicast scouting is on) and no API token is set: "
                    "enrolling and deleting targets over Zenoh is refused; set FCM_PEOPLE_API_TOKEN "
                    "(or --api-token-file) to allow it"
                )
            session = zenoh.open(conf)
            self._session = session
            _OPEN_FRONTS.add(self)
            try:
                for i in range(opts.workers):
                    self._spawn(self._frame_worker, f"zenoh-frames-{i}")
                for i in range(opts.query_workers):
                    self._spawn(self._query_worker, f"zenoh-queries-{i}")
                self._subscriber = session.declare_subscriber(self.frames_key, self._on_sample)
                self._queryable = session.declare_queryable(self.detect_key, self._on_query)
                if self.targets is not None:
                    self._targets_queryable = session.declare_queryable(self.targets_key, self._on_query)
            except BaseException:
                self._shutdown(timeout=5.0)
                raise
        log.info(
            "zenoh front end up: mode=%s subscriber=%s queryable=%s workers=%d zid=%s",
            opts.mode,
            self.frames_key,
            self.detect_key,
            opts.workers,
            session.zid(),
            extra={"zenoh_mode": opts.mode, "zid": str(session.zid())},
        )
        return self

    def close(self, timeout: float = 5.0) -> None:
        """Undeclare, stop the workers and close the session; idempotent, bounded by ``timeout``."""
        with self._lock:
            if self._closing.is_set():
                return
            self._shutdown(timeout)

    def __enter__(self) -> ZenohFront:
        if not self._started:
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _spawn(self, target: Any, name: str) -> None:
        # Daemon threads: a worker stuck in the detector must not keep the process alive.
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def _shutdown(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        self._closing.set()
        for entity in (self._subscriber, self._queryable, self._targets_queryable):
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:  # the session may already be gone
                    log.debug("undeclare failed", exc_info=True)
        self._subscriber = self._queryable = self._targets_queryable = None
        discarded = self._slots.close()
        self._fail_pending_queries()
        for _ in range(self.options.query_workers):
            try:
                self._queries.put_nowait(None)
            except queue.Full:
                break  # the workers also watch the closing flag
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        self._fail_pending_queries()  # any that raced in while the queryable was undeclared
        stuck = [t.name for t in self._threads if t.is_alive()]
        if stuck:
            log.warning("zenoh workers still busy at close: %s", ", ".join(stuck))
        _OPEN_FRONTS.discard(self)
        session, self._session = self._session, None
        if session is not None:
            try:
                session.close()
            except Exception:
                log.warning("closing the zenoh session failed", exc_info=True)
        log.info("zenoh front end closed (%d pending frames discarded)", discarded)

    # -- counters ----------------------------------------------------------------------------

    def _count(self, name: str) -> None:
        with self._stats_lock:
            setattr(self.stats, name, getattr(self.stats, name) + 1)

    def _count_error(self, robot: str, reason: str) -> None:
        with self._stats_lock:
            self.stats.errors[reason] = self.stats.errors.get(reason, 0) + 1
        if self.metrics is not None:
            self.metrics.error(robot, reason)

    def _check_detect_token(self, attachment: Any, robot: str) -> None:
        """With ``token_for_detect``, refuse a frame or detect query without the API token."""
        opts = self.options
        if opts.token_for_detect:
            check_token(
                opts.api_token,
                token_of(None if attachment is None else attachment.to_bytes()),
                action=f"detection for robot {robot!r} over Zenoh",
                loopback=True,
            )

    # -- frames ------------------------------------------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh's callback thread: copy the payload into the robot's slot, nothing more."""
        try:
            robot = self._robot_of(sample.key_expr, "frame")
            if robot is None:  # a peer published on a key our wildcard matched but we cannot answer
                self._count_error("_invalid", "bad_request")
                return
            self._count("frames_received")
            if self.metrics is not None:
                self.metrics.frame_received(robot)
            try:
                self._check_detect_token(sample.attachment, robot)
            except ServiceFault as refused:
                self._count_error(robot, refused.code)
                self._publish_error(robot, refused)
                return
            payload = sample.payload
            if len(payload) > self.options.max_frame_bytes:
                self._count_error(robot, "payload_too_large")
                self._publish_error(
                    robot,
                    ServiceFault(
                        ErrorCode.PAYLOAD_TOO_LARGE,
                        f"frame of {len(payload)} bytes exceeds the limit of "
                        f"{self.options.max_frame_bytes} bytes",
                    ),
                )
                return
            outcome = self._slots.offer(robot, _Received(payload.to_bytes(), time.perf_counter()))
            if outcome is Offer.REPLACED:
                self._count("frames_dropped")
                if self.metrics is not None:
                    self.metrics.frame_dropped(robot)
            elif outcome is Offer.REFUSED:
                self._count_error(robot, "too_many_robots")
                self._publish_error(
                    robot,
                    ServiceFault(
                        ErrorCode.TOO_MANY_ROBOTS,
                        f"the service is serving {self.options.max_robots} robots already; frame dropped",
                    ),
                )
        except Exception:
            log.exception("zenoh frame callback failed")
            self._count_error("_unknown", "internal")

    def _frame_worker(self) -> None:
        while True:
            got = self._slots.take()
            if got is None:
                return
            robot, received = got
            try:
                self._process_frame(robot, received)
            except Exception:
                log.exception("zenoh frame worker: unexpected error", extra={"robot": robot})
                self._count_error(robot, "internal")
            finally:
                self._slots.done(robot)

    def _process_frame(self, robot: str, received: _Received) -> None:
        waited_ms = (time.perf_counter() - received.received) * 1000.0
        try:
            payload = self._detect(received.payload, robot)
        except ServiceFault as rejected:
            self._count_error(robot, rejected.code)
            log.warning(
                "rejected frame from %s: %s: %s",
                robot,
                rejected.code,
                rejected.message,
                extra={"robot": robot, "reason": rejected.code, "frame_id": rejected.frame_id},
            )
            self._publish_error(robot, rejected)
            return
        result, timings = payload
        if self._put(self.results_key(robot), result):
            self._count("results_published")
            if self.metrics is not None:
                self.metrics.result_published(robot, {**timings, "zenoh_wait_ms": waited_ms})
            if self.live is not None:
                latency_ms = (time.perf_counter() - received.received) * 1000.0
                self.live.offer(robot, received.payload, result, latency_ms=latency_ms)

    def _detect(self, data: bytes, robot: str) -> tuple[bytes, dict[str, float]]:
        """Wire bytes -> encoded result and the stage timings; raises :class:`ServiceFault`.

        The timings are the detector's (as in the result) plus ``decode_ms`` for the metrics.
        A frame with a frame id is kept among the registry's recent frames under ``robot``; a
        frame without a floor is fitted near the robot's tracked floor (``self.floors``).
        Detection goes through :func:`service.pipeline.run_detection` (in this thread, or in
        a detection process when the front end was given ``processes``).
        """
        source = self._source
        try:
            outcome = run_detection(
                data,
                robot,
                detector=source.detector,  # read once: an enrolment may swap it
                recent=source.recent,
                processes=self.processes,
                max_bytes=self.options.max_frame_bytes,
                max_pixels=self.options.max_frame_pixels,
                floors=self.floors,
            )
        except Exception as exc:
            fault = fault_of(exc)
            if fault is None:
                raise
            if fault.code is ErrorCode.INTERNAL:
                log.error("zenoh detection failed: %s", exc, extra={"robot": robot})
            raise fault from None
        return outcome.result, {**outcome.timings, "decode_ms": outcome.decode_ms}

    def _put(self, key: str, payload: bytes) -> bool:
        session = self._session
        if session is None:
            return False
        try:
            session.put(key, payload, encoding=JSON, congestion_control=zenoh.CongestionControl.BLOCK)
        except zenoh.ZError:
            if not self._closing.is_set():
                raise
            return False  # the session closed under us during shutdown
        return True

    def _publish_error(self, robot: str, rejected: ServiceFault) -> None:
        self._put(self.results_key(robot), error_payload(rejected))

    # -- queries -----------------------------------------------------------------------------

    def _on_query(self, query: zenoh.Query) -> None:
        """Zenoh's callback thread: enqueue the query, or answer ``busy`` at once."""
        try:
            if self._closing.is_set():
                reply_err(query, ServiceFault(ErrorCode.NOT_READY, "the service is shutting down"))
                return
            try:
                self._queries.put_nowait(query)
            except queue.Full:
                robot = self._robot_of(query.key_expr, "detect") or "_invalid"
                self._count_error(robot, "busy")
                reply_err(
                    query,
                    ServiceFault(
                        ErrorCode.BUSY,
                        f"{self.options.max_pending_queries} queries are already waiting; try again",
                    ),
                )
        except Exception:
            log.exception("zenoh query callback failed")
            self._count_error("_unknown", "internal")

    def _query_worker(self) -> None:
        while True:
            query = self._queries.get()
            if query is None or self._closing.is_set():
                if query is not None:
                    reply_err(query, ServiceFault(ErrorCode.NOT_READY, "the service is shutting down"))
                return
            targets = self._targets
            target = None if targets is None else target_of(self.options.prefix, query.key_expr)
            if targets is not None and target is not None:
                try:
                    targets.answer(query, *target)
                except Exception:
                    log.exception("zenoh targets query: unexpected error", extra={"target": target[0]})
                    self._count_error("_targets", "internal")
                    reply_err(query, ServiceFault(ErrorCode.INTERNAL, "internal error; see the service log"))
                finally:
                    drop(query)
                continue
            robot = self._robot_of(query.key_expr, "detect")
            try:
                self._answer(query, robot)
            except Exception:
                log.exception("zenoh query worker: unexpected error", extra={"robot": robot})
                self._count_error(robot or "_invalid", "internal")
                reply_err(query, ServiceFault(ErrorCode.INTERNAL, "internal error; see the service log"))
            finally:
                drop(query)

    def _answer(self, query: zenoh.Query, robot: str | None) -> None:
        if robot is None:
            self._count_error("_invalid", "bad_request")
            reply_err(
                query,
                ServiceFault(
                    ErrorCode.BAD_REQUEST,
                    f"query one robot at a time: {self.options.prefix}/<robot>/detect, got {query.key_expr}",
                ),
            )
            return
        if self.metrics is not None:
            self.metrics.frame_received(robot)
        payload = query.payload
        try:
            self._check_detect_token(query.attachment, robot)
            if payload is None:
                raise ServiceFault(ErrorCode.BAD_REQUEST, "the query carries no payload: send a wire frame")
            if len(payload) > self.options.max_frame_bytes:
                raise ServiceFault(
                    ErrorCode.PAYLOAD_TOO_LARGE,
                    f"frame of {len(payload)} bytes exceeds the limit of "
                    f"{self.options.max_frame_bytes} bytes",
                )
            data = payload.to_bytes()
            result, timings = self._detect(data, robot)
        except ServiceFault as rejected:
            self._count_error(robot, rejected.code)
            log.warning(
                "rejected query from %s: %s: %s",
                robot,
                rejected.code,
                rejected.message,
                extra={"robot": robot, "reason": rejected.code, "frame_id": rejected.frame_id},
            )
            reply_err(query, rejected)
            return
        query.reply(f"{self.options.prefix}/{robot}/detect", result, encoding=JSON)
        self._count("queries_answered")
        if self.metrics is not None:
            self.metrics.result_published(robot, timings)
        if self.live is not None:
            self.live.offer(robot, data, result)

    def _fail_pending_queries(self) -> None:
        while True:
            try:
                query = self._queries.get_nowait()
            except queue.Empty:
                return
            if query is not None:
                reply_err(query, ServiceFault(ErrorCode.NOT_READY, "the service is shutting down"))
