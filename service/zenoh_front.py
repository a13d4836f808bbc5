"""The Zenoh front end: robots publish frames, the service publishes results.

Key expressions (``<prefix>`` is the settings' robot key prefix, ``fcm`` by default; it may
have several chunks, e.g. ``site1/fcm``; ``<robot>`` is exactly one chunk):

================================  ==========================  ===================================
key                               who                         payload
================================  ==========================  ===================================
``<prefix>/<robot>/frame``        robot puts, service subs    wire frame (``client.wire``)
``<prefix>/<robot>/detections``   service puts (BLOCK)        JSON result, or the error payload
``<prefix>/<robot>/detect``       service queryable           query: wire frame; reply: JSON
                                                              result, or ``reply_err`` + error
``<prefix>/targets/<name>/enrol``  service queryable          query: enrolment payload
                                                              (``client.enrolment.encode_enrolment``:
                                                              ``FCME`` header + wire frames +
                                                              masks), or by reference a JSON
                                                              object (first non-blank byte
                                                              ``{``), as ``POST /v1/targets``;
                                                              reply: JSON enrolment, or
                                                              ``reply_err`` + error
``<prefix>/targets/<name>/delete`` service queryable          no payload; reply ``{"deleted"}``
``<prefix>/targets``               service queryable          no payload; reply ``{"targets":
                                                              [...]}``, as ``GET /v1/targets``
================================  ==========================  ===================================

One subscriber on ``<prefix>/*/frame`` serves every robot, one queryable on
``<prefix>/*/detect`` answers request/reply and one on ``<prefix>/targets/**`` lists, enrols
and deletes targets (when the front end is given a ``TargetRegistry``).  An enrolment payload is
limited to ``max_frame_bytes`` in all, as an HTTP body is; its frames go through the same
checks as ``/v1/detect``'s.  By reference, the payload is ``{"examples": [{"robot", "frame_id",
"domain_id"}, ...], "negatives": [...], "threshold": t}`` naming domains of frames the service
detected recently: every frame with a frame id that comes in on ``<prefix>/<robot>/frame`` or
``.../detect`` is kept under ``<robot>`` (``service.recent``; robot ``http`` holds the HTTP
detections).  The registry publishes each new detector to the front end
(``set_detector``): the next frame is detected with the new target set.

Concurrency
-----------
Zenoh calls the subscriber and queryable callbacks on its own threads; they only copy the
payload out (a ``memcpy`` of about 1 MB) and hand it over, never decode or detect.

- **Frames** go to :class:`LatestFrameSlots`: one slot per robot holding only its newest
  *undecoded* frame.  A frame arriving while its robot's slot is still full overwrites it and
  the older one is counted as dropped (latest frame wins).  A fixed pool of worker threads
  takes robots in arrival order (round robin, fair between robots); a robot is processed by
  one worker at a time, so its results come out in order.  A robot's slot is freed as soon as
  it has nothing pending or in flight, and at most ``max_robots`` robots hold a slot at once:
  a frame from one more robot is refused with a counted ``too_many_robots`` error.  Memory is
  therefore bounded by ``(max_robots + workers) * max_frame_bytes``.
- **Queries** go to a bounded queue served by their own small pool; when it is full the query
  is answered at once with ``reply_err`` code ``busy``.

Errors never stop the service: a malformed frame (bad wire bytes, an invalid frame, a
detector ``FrameError``) gets the error payload ``{"error": {"code", "message"}, "frame_id"}``
published on the robot's detections key (or as ``reply_err``) and is counted with its reason;
an unexpected exception is logged with its traceback and counted as ``internal``.  Error
codes (also the metrics' ``reason``), shared with HTTP where they mean the same:
``bad_frame`` (undecodable wire bytes or an invalid frame), ``payload_too_large``,
``bad_request`` (a query without payload, or on a wildcard key), ``busy`` (query backlog
full), ``too_many_robots``, ``not_ready`` (shutting down) and ``internal``; enrolment adds
``bad_name``, ``bad_example`` (empty mask, no such domain, not a human domain, no colour),
``unknown_frame`` (a reference to a frame that is not, or no longer, among the recent ones),
``not_found`` and ``conflict``.

Notes
-----
- Results are published with congestion control BLOCK: they are small and rare (at most one
  per processed frame) and a dropped result leaves the robot waiting for nothing.  A blocked
  put is bounded by zenoh's ``wait_before_close`` (5 s by default), after which the link is
  closed, so a stuck subscriber cannot hold a worker forever.
- eclipse-zenoh 1.x hangs at interpreter exit while a callback subscriber or queryable is
  declared on an open session: :meth:`ZenohFront.close` must run (the FastAPI lifespan, or
  ``with ZenohFront(...)``).  It is idempotent and bounded by its ``timeout``.
- Open the session (``start``) in the process that serves it: never fork after opening.
"""

from __future__ import annotations

import atexit
import json
import logging
import queue
import threading
import time
import weakref
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

import zenoh

from client import wire
from client.zenoh_sender import zenoh_config  # one config builder for robots and service
from service.core.detector import Detector
from service.core.frame import FrameError
from service.floor_tracker import FloorTracker
from service.frames import FrameTooLarge, frame_from_wire
from service.processes import WorkerFailed, run_detection

__all__ = [
    "LatestFrameSlots",
    "Offer",
    "ZenohFront",
    "ZenohOptions",
    "zenoh_config",
]

log = logging.getLogger(__name__)

_JSON = zenoh.Encoding.APPLICATION_JSON
_WILDCARD_CHARS = frozenset("*$?#")


# --------------------------------------------------------------------------------------------
# options and configuration
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ZenohOptions:
    """What the front end reads from the service settings.

    ``mode``, ``connect`` and ``listen`` override the json5 ``config_file`` (when given), as
    the ``--mode/--connect/--listen/--config`` flags of zenoh's own tools do; ``None`` or an
    empty list leaves the file's (or zenoh's default) value.  ``config_overrides`` are extra
    ``insert_json5`` pairs applied last (key path -> JSON-serialisable value).
    """

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    config_overrides: Mapping[str, Any] = field(default_factory=dict)
    prefix: str = "fcm"
    workers: int = 1  # as Settings.workers: a second detection thread adds CPU, not frames/s
    query_workers: int = 1
    max_pending_queries: int = 4
    max_robots: int = 32
    max_frame_bytes: int = wire.DEFAULT_MAX_BYTES
    max_frame_pixels: int = wire.DEFAULT_MAX_PIXELS
    floor_tracking: bool = True  # as Settings.floor_tracking

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode must be peer, client or router, got {self.mode!r}")
        prefix = self.prefix
        if (
            not prefix
            or prefix.startswith("/")
            or prefix.endswith("/")
            or "//" in prefix
            or _WILDCARD_CHARS & set(prefix)
        ):
            raise ValueError(
                f"robot key prefix must be one or more key chunks without wildcards, "
                f"such as 'fcm' or 'site1/fcm', got {prefix!r}"
            )
        for name in (
            "workers",
            "query_workers",
            "max_pending_queries",
            "max_robots",
            "max_frame_bytes",
            "max_frame_pixels",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")

    @classmethod
    def from_settings(cls, settings: Any) -> ZenohOptions:
        """Read the service settings (``service.settings.Settings``), or pass options through."""
        if isinstance(settings, ZenohOptions):
            return settings
        return _options_from_settings(settings)


def _options_from_settings(settings: Any) -> ZenohOptions:
    """The Zenoh part of ``service.settings.Settings``.

    Frame and query workers both follow ``workers``; the query backlog follows
    ``max_inflight`` (the same admission bound HTTP uses); frames are limited by
    ``max_body_bytes`` and ``max_frame_pixels`` like HTTP bodies.
    """
    return ZenohOptions(
        mode=settings.zenoh_mode,
        connect=tuple(settings.zenoh_connect),
        listen=tuple(settings.zenoh_listen),
        config_file=None if settings.zenoh_config is None else Path(settings.zenoh_config),
        prefix=settings.key_prefix,
        workers=settings.workers,
        query_workers=settings.workers,
        max_pending_queries=settings.max_inflight,
        max_frame_bytes=settings.max_body_bytes,
        max_frame_pixels=settings.max_frame_pixels,
        floor_tracking=settings.floor_tracking,
    )


# --------------------------------------------------------------------------------------------
# latest-frame-wins slots
# --------------------------------------------------------------------------------------------


class Offer(Enum):
    """What :meth:`LatestFrameSlots.offer` did with a frame."""

    QUEUED = "queued"  # the robot's slot was empty
    REPLACED = "replaced"  # an older pending frame of the robot was dropped
    REFUSED = "refused"  # max_robots robots already hold a slot
    CLOSED = "closed"


class LatestFrameSlots:
    """One slot per robot holding its newest unprocessed item; robots served round robin.

    ``offer(robot, item)`` never blocks.  ``take()`` blocks until a robot that is not being
    processed has an item, marks that robot busy and returns ``(robot, item)`` (``None`` once
    closed); the caller must then call ``done(robot)``.  A robot holds a slot while it has an
    item pending or in flight, and at most ``max_robots`` robots hold one.
    """

    def __init__(self, max_robots: int) -> None:
        if max_robots < 1:
            raise ValueError(f"max_robots must be at least 1, got {max_robots}")
        self.max_robots = max_robots
        self._cond = threading.Condition()
        self._pending: dict[str, Any] = {}
        self._busy: set[str] = set()
        self._ready: deque[str] = deque()
        self._closed = False

    def offer(self, robot: str, item: Any) -> Offer:
        with self._cond:
            if self._closed:
                return Offer.CLOSED
            if robot in self._pending:
                self._pending[robot] = item
                return Offer.REPLACED
            if robot not in self._busy and len(self._pending.keys() | self._busy) >= self.max_robots:
                return Offer.REFUSED
            self._pending[robot] = item
            if robot not in self._busy:
                self._ready.append(robot)
                self._cond.notify()
            return Offer.QUEUED

    def take(self, timeout: float | None = None) -> tuple[str, Any] | None:
        """The next ``(robot, item)``; ``None`` when closed (or after ``timeout`` seconds)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._closed or self._ready, timeout):
                return None
            if self._closed:
                return None
            robot = self._ready.popleft()
            self._busy.add(robot)
            return robot, self._pending.pop(robot)

    def done(self, robot: str) -> None:
        with self._cond:
            self._busy.discard(robot)
            if robot in self._pending and not self._closed:
                self._ready.append(robot)
                self._cond.notify()

    def close(self) -> int:
        """Stop handing out items; returns how many pending items were discarded."""
        with self._cond:
            self._closed = True
            discarded = len(self._pending)
            self._pending.clear()
            self._ready.clear()
            self._cond.notify_all()
            return discarded

    def __len__(self) -> int:
        """Robots holding a slot (an item pending or in flight)."""
        with self._cond:
            return len(self._pending.keys() | self._busy)

    @property
    def pending(self) -> int:
        with self._cond:
            return len(self._pending)


# --------------------------------------------------------------------------------------------
# the front end
# --------------------------------------------------------------------------------------------


class _Metrics(Protocol):
    def frame_received(self, robot: str) -> None: ...
    def frame_dropped(self, robot: str) -> None: ...
    def error(self, robot: str, reason: str) -> None: ...
    def result_published(self, robot: str, timings: Mapping[str, float]) -> None: ...


@dataclass(frozen=True)
class _Received:
    payload: bytes
    received: float  # time.perf_counter() when the callback saw it


class _Rejected(Exception):
    """A frame or query that gets an error payload: ``code`` is the counted reason."""

    def __init__(self, code: str, message: str, frame_id: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.frame_id = frame_id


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
    detector : Detector
        Shared by every worker (it is thread-safe and holds no per-frame state).
    settings : service.settings.Settings or ZenohOptions
        Zenoh mode, endpoints, config file, key prefix and limits.
    metrics : ServiceMetrics, optional
        ``frame_received``, ``frame_dropped``, ``error`` and ``result_published`` are called.
    targets : service.targets.TargetRegistry, optional
        Enables the enrolment queryable; the front end subscribes to its detector changes.
    processes : service.processes.DetectionProcesses, optional
        Detect in these worker processes (started before the session is opened) instead of
        in the worker threads; the threads then only wait for them.

    Use ``start()`` then ``close()`` (or ``with ZenohFront(...) as front:``).
    """

    def __init__(
        self,
        detector: Detector,
        settings: Any,
        metrics: _Metrics | None = None,
        *,
        targets: Any = None,
        processes: Any = None,
        floors: FloorTracker | None = None,
    ) -> None:
        self.detector = detector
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
        if targets is not None:
            targets.add_listener(self.set_detector)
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

    def set_detector(self, detector: Detector) -> None:
        """Use ``detector`` from the next frame on (one reference swap; frames in flight finish
        with the one they started with)."""
        self.detector = detector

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
        if not robot or "/" in robot or _WILDCARD_CHARS & set(robot):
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
            payload = sample.payload
            if len(payload) > self.options.max_frame_bytes:
                self._count_error(robot, "payload_too_large")
                self._publish_error(
                    robot,
                    _Rejected(
                        "payload_too_large",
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
                    _Rejected(
                        "too_many_robots",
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
        except _Rejected as rejected:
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

    def _detect(self, data: bytes, robot: str) -> tuple[bytes, dict[str, float]]:
        """Wire bytes -> encoded result and the stage timings; raises :class:`_Rejected`.

        The timings are the detector's (as in the result) plus ``decode_ms`` for the metrics.
        A frame with a frame id is kept among the registry's recent frames under ``robot``; a
        frame without a floor is fitted near the robot's tracked floor (``self.floors``).
        Detection goes through :func:`service.processes.run_detection` (in this thread, or in
        a detection process when the front end was given ``processes``).
        """
        try:
            outcome = run_detection(
                data,
                robot,
                detector=self.detector,  # read once: an enrolment may swap it
                recent=None if self.targets is None else self.targets.recent,
                processes=self.processes,
                max_bytes=self.options.max_frame_bytes,
                max_pixels=self.options.max_frame_pixels,
                floors=self.floors,
            )
        except FrameTooLarge as exc:
            raise _Rejected("payload_too_large", str(exc), getattr(exc, "frame_id", None)) from None
        except FrameError as exc:  # HTTP answers these as bad_frame too (service.frames)
            raise _Rejected("bad_frame", str(exc), getattr(exc, "frame_id", None)) from None
        except WorkerFailed as exc:
            log.error("zenoh detection failed: %s", exc, extra={"robot": robot})
            raise _Rejected("internal", f"internal error: {exc}") from None
        return outcome.result, {**outcome.timings, "decode_ms": outcome.decode_ms}

    def _put(self, key: str, payload: bytes) -> bool:
        session = self._session
        if session is None:
            return False
        try:
            session.put(key, payload, encoding=_JSON, congestion_control=zenoh.CongestionControl.BLOCK)
        except zenoh.ZError:
            if not self._closing.is_set():
                raise
            return False  # the session closed under us during shutdown
        return True

    def _publish_error(self, robot: str, rejected: _Rejected) -> None:
        self._put(self.results_key(robot), _error_payload(rejected))

    # -- queries -----------------------------------------------------------------------------

    def _on_query(self, query: zenoh.Query) -> None:
        """Zenoh's callback thread: enqueue the query, or answer ``busy`` at once."""
        try:
            if self._closing.is_set():
                _reply_err(query, _Rejected("not_ready", "the service is shutting down"))
                return
            try:
                self._queries.put_nowait(query)
            except queue.Full:
                robot = self._robot_of(query.key_expr, "detect") or "_invalid"
                self._count_error(robot, "busy")
                _reply_err(
                    query,
                    _Rejected(
                        "busy",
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
                    _reply_err(query, _Rejected("not_ready", "the service is shutting down"))
                return
            target = self._target_of(query.key_expr)
            if target is not None:
                try:
                    self._answer_target(query, *target)
                except Exception:
                    log.exception("zenoh targets query: unexpected error", extra={"target": target[0]})
                    self._count_error("_targets", "internal")
                    _reply_err(query, _Rejected("internal", "internal error; see the service log"))
                finally:
                    _drop(query)
                continue
            robot = self._robot_of(query.key_expr, "detect")
            try:
                self._answer(query, robot)
            except Exception:
                log.exception("zenoh query worker: unexpected error", extra={"robot": robot})
                self._count_error(robot or "_invalid", "internal")
                _reply_err(query, _Rejected("internal", "internal error; see the service log"))
            finally:
                _drop(query)

    def _answer(self, query: zenoh.Query, robot: str | None) -> None:
        if robot is None:
            self._count_error("_invalid", "bad_request")
            _reply_err(
                query,
                _Rejected(
                    "bad_request",
                    f"query one robot at a time: {self.options.prefix}/<robot>/detect, got {query.key_expr}",
                ),
            )
            return
        if self.metrics is not None:
            self.metrics.frame_received(robot)
        payload = query.payload
        try:
            if payload is None:
                raise _Rejected("bad_request", "the query carries no payload: send a wire frame")
            if len(payload) > self.options.max_frame_bytes:
                raise _Rejected(
                    "payload_too_large",
                    f"frame of {len(payload)} bytes exceeds the limit of "
                    f"{self.options.max_frame_bytes} bytes",
                )
            result, timings = self._detect(payload.to_bytes(), robot)
        except _Rejected as rejected:
            self._count_error(robot, rejected.code)
            log.warning(
                "rejected query from %s: %s: %s",
                robot,
                rejected.code,
                rejected.message,
                extra={"robot": robot, "reason": rejected.code, "frame_id": rejected.frame_id},
            )
            _reply_err(query, rejected)
            return
        query.reply(f"{self.options.prefix}/{robot}/detect", result, encoding=_JSON)
        self._count("queries_answered")
        if self.metrics is not None:
            self.metrics.result_published(robot, timings)

    def _target_of(self, key_expr: Any) -> tuple[str, str] | None:
        """``(name, action)`` of ``<prefix>/targets/<name>/<action>``, ``("", "list")`` for
        ``<prefix>/targets``, ``("", "")`` for another key below it, None for any other key."""
        key = str(key_expr)
        head = f"{self.options.prefix}/targets"
        if key == head:
            return "", "list"
        if not key.startswith(head + "/"):
            return None
        parts = key[len(head) + 1 :].split("/")
        return (parts[0], parts[1]) if len(parts) == 2 else ("", "")

    def _answer_target(self, query: zenoh.Query, name: str, action: str) -> None:
        from service.targets import EnrolmentError, decode_enrolment, enrolment_to_dict, parse_references

        opts = self.options
        try:
            if self.targets is None or action not in ("list", "enrol", "delete"):
                raise _Rejected(
                    "bad_request",
                    f"expected {opts.prefix}/targets, {opts.prefix}/targets/<name>/enrol or "
                    f".../delete, got {query.key_expr}",
                )
            if action == "list":
                from service.targets import target_info

                listing = [target_info(model, fixed) for model, fixed in self.targets.profiles()]
                reply = json.dumps({"targets": listing}).encode()
            elif action == "delete":
                self.targets.delete(name)
                reply = json.dumps({"deleted": name}).encode()
            else:
                payload = query.payload
                if payload is None:
                    raise _Rejected("bad_request", "the query carries no payload: send an enrolment payload")
                if len(payload) > opts.max_frame_bytes:
                    raise _Rejected(
                        "payload_too_large",
                        f"enrolment of {len(payload)} bytes exceeds the limit of "
                        f"{opts.max_frame_bytes} bytes",
                    )

                def decode(data: bytes) -> Any:
                    return frame_from_wire(
                        data, max_bytes=opts.max_frame_bytes, max_pixels=opts.max_frame_pixels
                    )

                data = payload.to_bytes()
                command = f"zenoh {opts.prefix}/targets/{name}/enrol"
                if data.lstrip()[:1] == b"{":  # by reference: JSON (the upload starts with b"FCME")
                    try:
                        body = json.loads(data)
                    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                        raise _Rejected("bad_request", f"enrolment by reference: not JSON ({exc})") from None
                    refs, threshold = parse_references(body)
                    result = self.targets.enrol_references(
                        name, refs, threshold=0.65 if threshold is None else threshold, command=command
                    )
                else:
                    examples, threshold = decode_enrolment(data, decode)
                    result = self.targets.enrol(
                        name, examples, threshold=0.65 if threshold is None else threshold, command=command
                    )
                reply = json.dumps(enrolment_to_dict(result)).encode()
        except EnrolmentError as exc:
            self._reject_target(query, _Rejected(exc.code, str(exc)))
            return
        except FrameTooLarge as exc:
            self._reject_target(query, _Rejected("payload_too_large", str(exc)))
            return
        except FrameError as exc:
            self._reject_target(query, _Rejected("bad_frame", str(exc)))
            return
        except _Rejected as rejected:
            self._reject_target(query, rejected)
            return
        query.reply(str(query.key_expr), reply, encoding=_JSON)
        self._count("queries_answered")

    def _reject_target(self, query: zenoh.Query, rejected: _Rejected) -> None:
        self._count_error("_targets", rejected.code)
        log.warning("rejected targets query %s: %s: %s", query.key_expr, rejected.code, rejected.message)
        _reply_err(query, rejected)

    def _fail_pending_queries(self) -> None:
        while True:
            try:
                query = self._queries.get_nowait()
            except queue.Empty:
                return
            if query is not None:
                _reply_err(query, _Rejected("not_ready", "the service is shutting down"))


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def _error_payload(rejected: _Rejected) -> bytes:
    return wire.encode_error(rejected.code, rejected.message, rejected.frame_id)


def _reply_err(query: zenoh.Query, rejected: _Rejected) -> None:
    try:
        query.reply_err(_error_payload(rejected), encoding=_JSON)
    except Exception:
        log.debug("reply_err failed", exc_info=True)
    finally:
        _drop(query)


def _drop(query: zenoh.Query) -> None:
    """Finalise a query (the querier waits until every queryable instance is dropped)."""
    try:
        query.drop()
    except Exception:  # already dropped
        pass
