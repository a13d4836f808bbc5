"""Send frames to the service over Zenoh and receive the results.

Key expressions (``prefix`` ``fcm`` by default, ``robot`` one key chunk)::

    <prefix>/<robot>/frame           this sender publishes wire frames (congestion control BLOCK)
    <prefix>/<robot>/detections      this sender subscribes: results (or error payloads) by frame id
    <prefix>/<robot>/detect          the service's queryable: request/reply (:meth:`ZenohSender.detect`)
    <prefix>/targets/<name>/enrol    the service's queryable: enrol a target person
                                     (:meth:`ZenohSender.enrol`, :meth:`ZenohSender.enrol_by_reference`)
    <prefix>/targets/<name>/delete   the service's queryable: :meth:`ZenohSender.delete_target`

Publishing (:meth:`ZenohSender.send`) returns as soon as zenoh has taken the frame; its result
arrives later on the detections key, is matched to the frame by frame id, and is handed to the
``on_result`` callback and to the :meth:`ZenohSender.results` iterator.  The service keeps only
the newest frame of a robot that sends faster than it detects, so some frames never get a
result: they expire from the pending map (``stats.expired``) after ``pending_ttl_s`` seconds,
and the map never holds more than ``max_pending`` frames.  :meth:`ZenohSender.detect` asks the
queryable instead and waits for that frame's own answer (or raises).  Enrolment uploads the
examples as one :func:`client.enrolment.encode_enrolment` payload (each frame's wire bytes, with
this sender's floor, and its mask exactly), or by reference the JSON of
:func:`client.enrolment.reference_body`.

Notes (eclipse-zenoh 1.x)
-------------------------
- A process with a callback subscriber hangs at exit unless the session is closed: use the
  sender as a context manager (or call ``close()``).
- Frames use congestion control BLOCK so that zenoh never silently drops one of them; a
  publication blocks at most for zenoh's ``wait_before_close`` when the link is stuck.
- ``zenoh`` is imported when the sender opens, so HTTP-only robots never load it.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from . import wire
from ._pending import PendingFrames, ResultQueue, SenderStats
from .auth import attachment
from .capture.base import CapturedFrame
from .enrolment import Example, Reference, check_target_name, encode_enrolment, enrol_examples, reference_body
from .errors import ClientError, ConnectionFailed, DetectError, DetectTimeout, service_error
from .results import (
    DetectionResult,
    EnrolmentResult,
    TargetInfo,
    parse_enrolment,
    parse_result,
    parse_targets,
)

__all__ = ["RECONNECT_DEFAULTS", "ZenohSender", "zenoh_config"]

_WILDCARDS = frozenset("*$?#/")


def zenoh_config(
    *,
    mode: str | None = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Any:
    """A ``zenoh.Config``: the json5 file (or zenoh's defaults), then these values.

    Without a file and without ``mode`` the mode is ``peer``, as for the service.
    ``overrides`` are ``insert_json5`` pairs (key path -> JSON-serialisable value), for
    instance ``{"scouting/multicast/enabled": False}``.
    """
    zenoh = _zenoh()
    conf = zenoh.Config.from_file(str(config_file)) if config_file is not None else zenoh.Config()
    if mode is None and config_file is None:
        mode = "peer"
    if mode is not None:
        conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    for key, value in (overrides or {}).items():
        conf.insert_json5(key, json.dumps(value))
    for key, value in RECONNECT_DEFAULTS.items():
        if key not in (overrides or {}) and (config_file is None or _unset(conf, key)):
            conf.insert_json5(key, json.dumps(value))
    return conf


# Reconnection, where neither the config file nor ``overrides`` set it: zenoh retries a lost
# connect endpoint after 1 s, then 2 s, then every 4 s (its defaults), so a session notices a
# returning router up to 4 s late; retrying every 0.25-0.5 s brings it back within 1 s of the
# router's return (bench/reconnect.py, docs/deployment.md).  The lease (zenoh's default 10 s,
# 4 keep-alives per lease) bounds how long a router that vanished without closing its sockets
# (power loss, a cable) goes unnoticed: 3 s.
RECONNECT_DEFAULTS: dict[str, Any] = {
    "connect/retry": {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 1.5},
    "transport/link/tx/lease": 3000,
}


def _unset(conf: Any, key: str) -> bool:
    """The config file left ``key`` at zenoh's default (null; the lease reads as 10000 either
    way, so a file's lease is always kept)."""
    try:
        value = json.loads(conf.get_json(key))
    except Exception:
        return False
    if isinstance(value, dict):
        return all(v is None for v in value.values())
    return value is None


def _zenoh() -> Any:
    try:
        import zenoh
    except ImportError:
        raise ClientError("the Zenoh sender needs eclipse-zenoh: pip install eclipse-zenoh") from None
    return zenoh


class ZenohSender:
    """Publish frames of one robot and receive their results (a context manager).

    Parameters
    ----------
    robot : str
        The robot id: one key chunk (no ``/`` or wildcards).
    prefix : str
        Key prefix, as the service's ``--key-prefix`` (``fcm``).
    mode, connect, listen, config_file, overrides
        Zenoh configuration (see :func:`zenoh_config`); or pass ``config`` (a ``zenoh.Config``)
        or an open ``session`` to share (it is then not closed by the sender).
    on_result : callable, optional
        Called with each :class:`DetectionResult` (errors included: see ``result.error``) on
        zenoh's thread; keep it short.
    floor_plane, sensor_pose
        Sent with every frame (see :func:`client.wire.encode_frame`).
    max_pending, pending_ttl_s
        Bounds of the pending map (frames waiting for their results).
    max_queued : int
        Bound of the queue behind :meth:`results` (oldest results dropped beyond it).
    token : str, optional
        The service's API token, sent as the attachment ``Bearer <token>`` of target queries only
        (the queryable is the service's); default: ``$FCM_PEOPLE_API_TOKEN`` when set.
    token_with_frames : bool
        Also attach the token to frames and detect queries, for a service with
        ``token_for_detect``.  A frame's attachment reaches every subscriber of the frames key:
        use it only on a network whose peers are trusted (Zenoh TLS and access control).
    """

    def __init__(
        self,
        robot: str,
        *,
        prefix: str = "fcm",
        mode: str | None = None,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        config_file: str | Path | None = None,
        overrides: Mapping[str, Any] | None = None,
        config: Any = None,
        session: Any = None,
        on_result: Callable[[DetectionResult], None] | None = None,
        floor_plane: Any = None,
        sensor_pose: Any = None,
        max_pending: int = 64,
        pending_ttl_s: float = 10.0,
        max_queued: int = 64,
        token: str | None = None,
        token_with_frames: bool = False,
    ) -> None:
        if not robot or _WILDCARDS & set(robot):
            raise ValueError(f"robot id must be one key chunk without '/' or wildcards, got {robot!r}")
        if not prefix or prefix.startswith("/") or prefix.endswith("/") or set("*$?#") & set(prefix):
            raise ValueError(f"key prefix must be key chunks without wildcards, got {prefix!r}")
        self.robot, self.prefix = robot, prefix
        self.frame_key = f"{prefix}/{robot}/frame"
        self.detections_key = f"{prefix}/{robot}/detections"
        self.detect_key = f"{prefix}/{robot}/detect"
        self._config_args: dict[str, Any] = dict(
            mode=mode,
            connect=tuple(connect),
            listen=tuple(listen),
            config_file=config_file,
            overrides=overrides,
        )
        self._config = config
        self._session = session
        self._own_session = session is None
        self.on_result = on_result
        self.floor_plane, self.sensor_pose = floor_plane, sensor_pose
        self.stats = SenderStats()
        self.pending = PendingFrames(self.stats, limit=max_pending, ttl_s=pending_ttl_s)
        self._queue = ResultQueue(self.stats, max_queued)
        self._publisher: Any = None
        self._subscriber: Any = None
        self._zenoh: Any = None
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self._target_attachment = attachment(token)
        self._attachment = self._target_attachment if token_with_frames else None  # frames, detect

    # -- life cycle ---------------------------------------------------------------------------

    def open(self) -> ZenohSender:
        with self._lock:
            if self._publisher is not None:
                return self
            zenoh = self._zenoh = _zenoh()
            try:
                if self._session is None:
                    self._session = zenoh.open(self._config or zenoh_config(**self._config_args))
                self._subscriber = self._session.declare_subscriber(self.detections_key, self._on_sample)
                self._publisher = self._session.declare_publisher(
                    self.frame_key, congestion_control=zenoh.CongestionControl.BLOCK
                )
            except zenoh.ZError as exc:
                self._close_locked()
                raise ConnectionFailed(f"zenoh: cannot open the session ({exc})") from None
        return self

    def close(self) -> None:
        with self._lock:
            self._close_locked()

    def _close_locked(self) -> None:
        for entity in (self._publisher, self._subscriber):
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:
                    pass
        self._publisher = self._subscriber = None
        if self._session is not None and self._own_session:
            session, self._session = self._session, None
            session.close()

    def __enter__(self) -> ZenohSender:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def wait_for_service(self, timeout: float = 10.0) -> bool:
        """Wait until the service's frame subscriber is matched (True), or ``timeout`` (False).

        Frames published before that are lost: call this once after opening.
        """
        self.open()
        matched = threading.Event()

        def on_status(status: Any) -> None:
            if status.matching:
                matched.set()

        listener = self._publisher.declare_matching_listener(on_status)
        try:
            status = self._publisher.matching_status
            return bool(status if isinstance(status, bool) else status.matching) or matched.wait(timeout)
        finally:
            listener.undeclare()

    # -- sending --------------------------------------------------------------------------------

    def _payload(self, frame: CapturedFrame | bytes, frame_id: str | None) -> tuple[bytes, str]:
        if isinstance(frame, (bytes, bytearray, memoryview)):
            payload = bytes(frame)
            return payload, frame_id if frame_id is not None else wire.decode_frame(payload).frame_id
        fid = frame_id if frame_id is not None else (frame.frame_id or f"{self.robot}-{next(self._seq)}")
        payload = frame.to_wire(frame_id=fid, floor_plane=self.floor_plane, sensor_pose=self.sensor_pose)
        return payload, fid

    def send(self, frame: CapturedFrame | bytes, *, frame_id: str | None = None) -> str:
        """Publish one frame (or wire bytes); returns its frame id.  Its result comes later.

        A frame without an id gets ``<robot>-<n>``.
        """
        self.open()
        payload, fid = self._payload(frame, frame_id)
        self.pending.add(fid)
        try:
            self._publisher.put(payload, attachment=self._attachment)
        except self._zenoh.ZError as exc:
            raise ConnectionFailed(f"zenoh: publishing frame {fid!r} failed ({exc})") from None
        self.stats.sent += 1
        return fid

    def wait_result(self, frame_id: str, timeout: float = 10.0) -> DetectionResult:
        """Wait for the published result of a frame sent with :meth:`send`.

        Raises
        ------
        DetectTimeout
            If it does not arrive within ``timeout`` (the service may have dropped the frame
            for a newer one of this robot), or the frame was never sent or its entry expired
            (a result that came before this call is kept a while: see ``PendingFrames``).
        """
        entry = self.pending.waiter(frame_id)
        if entry is None:
            raise DetectTimeout(f"frame {frame_id!r} is not pending (never sent by this sender, or expired)")
        if not entry.event.wait(timeout):
            raise DetectTimeout(f"no result for frame {frame_id!r} within {timeout} s")
        assert entry.result is not None
        return entry.result

    def send_and_wait(self, frame: CapturedFrame | bytes, *, timeout: float = 10.0) -> DetectionResult:
        """:meth:`send`, then :meth:`wait_result` (the error of an error payload is raised)."""
        self.open()
        payload, fid = self._payload(frame, None)
        self.pending.add(fid)
        entry = self.pending.waiter(fid)
        self._publisher.put(payload, attachment=self._attachment)
        self.stats.sent += 1
        assert entry is not None
        if not entry.event.wait(timeout):
            raise DetectTimeout(f"no result for frame {fid!r} within {timeout} s")
        assert entry.result is not None
        return entry.result.raise_for_error()

    def detect(
        self, frame: CapturedFrame | bytes, *, frame_id: str | None = None, timeout: float = 10.0
    ) -> DetectionResult:
        """Request/reply through the service's queryable: this frame's result, or an exception.

        Raises
        ------
        ServiceError
            ``RequestRejected`` (bad frame ...), ``ServiceBusy`` (query backlog full) ...
        DetectTimeout
            If no service answered within ``timeout``.
        """
        self.open()
        payload, fid = self._payload(frame, frame_id)
        start = time.perf_counter()
        try:
            replies = list(
                self._session.get(
                    self.detect_key, payload=payload, attachment=self._attachment, timeout=timeout
                )
            )
        except self._zenoh.ZError as exc:
            raise ConnectionFailed(f"zenoh: query for frame {fid!r} failed ({exc})") from None
        latency = (time.perf_counter() - start) * 1000.0
        self.stats.sent += 1
        if not replies:
            raise DetectTimeout(f"no service answered {self.detect_key} within {timeout} s")
        reply = replies[0]
        if reply.ok is not None:
            result = parse_result(wire.decode_result(reply.ok.payload.to_bytes()), latency_ms=latency)
        else:
            text = reply.err.payload.to_bytes()
            try:
                value = wire.decode_result(text)
            except wire.WireError:
                raise DetectTimeout(f"zenoh: query failed: {text.decode('utf-8', 'replace')}") from None
            result = parse_result(value, latency_ms=latency)
            if result.error is None:  # a reply_err that is not an error payload
                raise service_error("unknown", str(value), frame_id=fid)
        self._count(result)
        self.stats.latencies_ms.append(latency)
        return result.raise_for_error()

    # -- targets --------------------------------------------------------------------------------

    def enrol(
        self,
        name: str,
        examples: Sequence[Example],
        *,
        negatives: Sequence[Example] = (),
        threshold: float | None = None,
        timeout: float = 10.0,
    ) -> EnrolmentResult:
        """Teach the service target ``name`` from frames (query ``<prefix>/targets/<name>/enrol``).

        ``examples`` (and ``negatives``) are ``(frame, mask)`` or ``(frame, domain_id)`` as for
        :meth:`client.http.HttpClient.enrol`; here each frame keeps its own intrinsics, and masks
        and domain ids may be mixed.  Frames without an id get ``<robot>-<n>``.  The payload is
        limited as one frame is (the service's ``max_body_bytes``, 16 MiB: about ten 640 x 480
        frames with colour); HTTP uploads PNGs, which usually take more.

        Raises
        ------
        ServiceError
            ``RequestRejected`` for refused examples (``bad_example``: empty mask, no such
            domain, a frame without colour ...; ``bad_name``, ``bad_request``, ``conflict``,
            ``payload_too_large``), ``ServiceBusy`` when the query backlog is full.
        DetectTimeout
            If no service answered within ``timeout``.
        """
        key = self._target_key(name, "enrol")
        parts = []
        for example in enrol_examples(examples, negatives):
            frame = example.frame
            fid = frame.frame_id or f"{self.robot}-{next(self._seq)}"
            wire_frame = frame.to_wire(
                frame_id=fid, floor_plane=self.floor_plane, sensor_pose=self.sensor_pose
            )
            parts.append((wire_frame, example.mask, example.domain_id, example.role))
        value, latency = self._ask(key, encode_enrolment(parts, threshold=threshold), timeout)
        return parse_enrolment(value, latency_ms=latency)

    def enrol_by_reference(
        self,
        name: str,
        examples: Sequence[Reference],
        negatives: Sequence[Reference] = (),
        threshold: float | None = None,
        *,
        timeout: float = 10.0,
    ) -> EnrolmentResult:
        """Teach the service target ``name`` from domains of frames it detected recently.

        ``examples`` and ``negatives`` are ``(robot, frame_id, domain_id)``, as for
        :meth:`client.http.HttpClient.enrol_by_reference`: this sender's frames are under its
        ``robot`` id once they were detected with a frame id (:meth:`send` and :meth:`detect`).
        Raises as :meth:`enrol`, with ``unknown_frame`` for a frame the service no longer keeps.
        """
        key = self._target_key(name, "enrol")
        payload = json.dumps(reference_body(examples, negatives, threshold)).encode()
        value, latency = self._ask(key, payload, timeout)
        return parse_enrolment(value, latency_ms=latency)

    def targets(self, *, timeout: float = 10.0) -> list[TargetInfo]:
        """The targets the service searches for, by name (query ``<prefix>/targets``).

        Raises :class:`~client.errors.DetectTimeout` as :meth:`enrol`.
        """
        value, _ = self._ask(f"{self.prefix}/targets", None, timeout)
        return parse_targets(value)

    def delete_target(self, name: str, *, timeout: float = 10.0) -> None:
        """Stop searching for ``name`` and delete its profile (query ``.../targets/<name>/delete``).

        Raises :class:`~client.errors.RequestRejected` ``not_found`` when there is no such
        target, ``conflict`` for a fixed one; :class:`~client.errors.DetectTimeout` as :meth:`enrol`.
        """
        self._ask(self._target_key(name, "delete"), None, timeout)

    def _target_key(self, name: str, action: str) -> str:
        return f"{self.prefix}/targets/{check_target_name(name)}/{action}"

    def _ask(self, key: str, payload: bytes | None, timeout: float) -> tuple[dict[str, Any], float]:
        """Query a targets queryable: the JSON of its reply and the latency (ms), or raise."""
        self.open()
        start = time.perf_counter()
        try:
            replies = list(
                self._session.get(key, payload=payload, attachment=self._target_attachment, timeout=timeout)
            )
        except self._zenoh.ZError as exc:
            raise ConnectionFailed(f"zenoh: query {key} failed ({exc})") from None
        latency = (time.perf_counter() - start) * 1000.0
        if not replies:
            raise DetectTimeout(
                f"no service answered {key} within {timeout} s (is it running, with key prefix "
                f"{self.prefix!r} and targets enabled?)"
            )
        reply = replies[0]
        data = (reply.ok if reply.ok is not None else reply.err).payload.to_bytes()
        try:
            value = wire.decode_result(data)
        except wire.WireError:
            if reply.ok is not None:
                raise DetectError(f"zenoh: {key} answered with a reply that is not JSON") from None
            raise DetectTimeout(f"zenoh: query {key} failed: {data.decode('utf-8', 'replace')}") from None
        if reply.ok is None:
            error = value.get("error")
            if not isinstance(error, dict):  # a reply_err that is not an error payload
                raise service_error("unknown", str(value))
            code, message = str(error.get("code", "unknown")), str(error.get("message", ""))
            raise service_error(code, message)
        return value, latency

    # -- receiving ------------------------------------------------------------------------------

    def _count(self, result: DetectionResult) -> None:
        if result.error is None:
            self.stats.results += 1
        else:
            self.stats.errors += 1

    def _on_sample(self, sample: Any) -> None:
        try:
            value = wire.decode_result(sample.payload.to_bytes())
            frame_id = value.get("frame_id")
            result = self.pending.resolve(
                "" if frame_id is None else str(frame_id),
                lambda latency: parse_result(value, latency_ms=latency),
            )
        except (wire.WireError, DetectError):
            self.stats.errors += 1
            return
        self._count(result)
        self._queue.put(result)
        if self.on_result is not None:
            try:
                self.on_result(result)
            except Exception:  # a failing callback must not kill zenoh's thread
                pass

    def results(self, timeout: float | None = None) -> Iterator[DetectionResult]:
        """Results (and error results) as they arrive; ends after ``timeout`` s without one."""
        return self._queue.iterate(timeout)
