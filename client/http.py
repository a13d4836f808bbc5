"""Send frames to the service's HTTP API (``POST /v1/detect``, binary wire frames) with httpx.

Retries: a request that could not be sent (connection refused, connect time-out, the
connection dropped before an answer) and a ``503`` (busy or not ready) are retried up to
``retries`` times, waiting ``backoff * 2**attempt`` seconds (capped at ``max_backoff``, with
jitter) or, for a 503, the server's ``Retry-After`` (capped likewise).  Detection has no side
effect, so resending is safe.  A read time-out is not retried (the service is working on it):
it raises :class:`~client.errors.DetectTimeout`.  4xx answers raise
:class:`~client.errors.RequestRejected` carrying the server's ``code`` and ``message``.

``transport`` is httpx's seam: pass ``httpx.MockTransport`` or an ``httpx.WSGITransport`` to
run against an in-process app in tests.
"""

from __future__ import annotations

import itertools
import json
import random
import time
from collections.abc import Callable, Iterable, Iterator
from types import TracebackType
from typing import Any

import httpx

from ._pending import SenderStats
from .capture.base import CapturedFrame
from .errors import ConnectionFailed, DetectError, DetectTimeout, ServiceBusy, ServiceError, service_error
from .results import DetectionResult, parse_result

__all__ = ["HttpClient"]

_OCTET_STREAM = {"content-type": "application/octet-stream"}
_RETRYABLE = (httpx.ConnectError, httpx.ConnectTimeout, httpx.RemoteProtocolError, httpx.WriteError)


class HttpClient:
    """A client of one service (a context manager).

    Parameters
    ----------
    base_url : str
        ``http://HOST:PORT``.
    timeout : float
        Seconds for the whole answer (read); ``connect_timeout`` for the connection.
    retries : int
        Extra attempts after a connection failure or a 503 (0: none).
    backoff, max_backoff : float
        First retry delay and the cap of every delay, seconds.
    floor_plane, sensor_pose
        Sent with every frame (see :func:`client.wire.encode_frame`).
    on_result : callable, optional
        Called with every result of :meth:`send` / :meth:`stream`.
    transport : httpx.BaseTransport, optional
        httpx's transport (tests).
    """

    def __init__(
        self,
        base_url: str,
        *,
        timeout: float = 10.0,
        connect_timeout: float = 3.0,
        retries: int = 3,
        backoff: float = 0.1,
        max_backoff: float = 5.0,
        floor_plane: Any = None,
        sensor_pose: Any = None,
        on_result: Callable[[DetectionResult], None] | None = None,
        transport: httpx.BaseTransport | None = None,
        headers: dict[str, str] | None = None,
        robot: str = "http",
    ) -> None:
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.base_url = base_url.rstrip("/")
        self.retries, self.backoff, self.max_backoff = retries, backoff, max_backoff
        self.floor_plane, self.sensor_pose = floor_plane, sensor_pose
        self.on_result = on_result
        self.robot = robot
        self.stats = SenderStats()
        self._seq = itertools.count(1)
        # absolute, parsed once: a relative "/v1/detect" is re-parsed and merged with base_url on
        # every request (~30-100 us, a tenth of the client-side budget of a frame)
        self._detect_url = httpx.URL(f"{self.base_url}/v1/detect")
        self._client = httpx.Client(
            base_url=self.base_url,
            timeout=httpx.Timeout(timeout, connect=connect_timeout),
            transport=transport,
            headers=headers,
        )

    def __enter__(self) -> HttpClient:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def open(self) -> HttpClient:
        return self

    def close(self) -> None:
        self._client.close()

    # -- health ---------------------------------------------------------------------------------

    def ready(self) -> bool:
        """True when ``/readyz`` answers 200 (models loaded, accepting frames)."""
        try:
            return self._client.get("/readyz").status_code == 200
        except httpx.HTTPError:
            return False

    def wait_for_service(self, timeout: float = 10.0) -> bool:
        """Poll :meth:`ready` until True or ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            if self.ready():
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.1)

    # -- detection ------------------------------------------------------------------------------

    def _payload(self, frame: CapturedFrame | bytes, frame_id: str | None) -> tuple[bytes, str | None]:
        if isinstance(frame, (bytes, bytearray, memoryview)):
            return bytes(frame), frame_id
        fid = frame_id if frame_id is not None else (frame.frame_id or f"{self.robot}-{next(self._seq)}")
        return frame.to_wire(frame_id=fid, floor_plane=self.floor_plane, sensor_pose=self.sensor_pose), fid

    def _delay(self, attempt: int, retry_after: float | None) -> float:
        if retry_after is not None:
            return min(max(retry_after, 0.0), self.max_backoff)
        base = min(self.backoff * (2**attempt), self.max_backoff)
        return base * (0.5 + random.random() / 2)

    def detect(self, frame: CapturedFrame | bytes, *, frame_id: str | None = None) -> DetectionResult:
        """Detect people in one frame (or wire bytes): its result, or an exception.

        Raises
        ------
        RequestRejected
            4xx: the frame is malformed or too large (``code``, ``message`` from the server).
        ServiceBusy
            503 after the retries.
        ServiceError
            Any other error answer (500 ``internal``).
        ConnectionFailed
            The service could not be reached after the retries.
        DetectTimeout
            No answer within ``timeout``.
        """
        payload, fid = self._payload(frame, frame_id)
        headers = _OCTET_STREAM
        attempt = 0
        start = time.perf_counter()
        while True:
            try:
                response = self._client.post(self._detect_url, content=payload, headers=headers)
            except _RETRYABLE as exc:
                if attempt >= self.retries:
                    raise ConnectionFailed(
                        f"cannot reach {self.base_url} ({type(exc).__name__}: {exc}) "
                        f"after {attempt + 1} attempts"
                    ) from None
                time.sleep(self._delay(attempt, None))
            except httpx.TimeoutException as exc:
                raise DetectTimeout(
                    f"{self.base_url} did not answer in time ({type(exc).__name__})"
                ) from None
            except httpx.HTTPError as exc:
                raise ConnectionFailed(f"{self.base_url}: {type(exc).__name__}: {exc}") from None
            else:
                if response.status_code == 200:
                    break
                error = self._error(response, fid)
                if not isinstance(error, ServiceBusy) or attempt >= self.retries:
                    raise error
                time.sleep(self._delay(attempt, error.retry_after))
            attempt += 1
            self.stats.retries += 1
        latency = (time.perf_counter() - start) * 1000.0
        try:
            value = response.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise DetectError(f"{self.base_url} answered 200 with a body that is not JSON") from None
        result = parse_result(value, latency_ms=latency)
        self.stats.latencies_ms.append(latency)
        self.stats.results += 1
        return result

    @staticmethod
    def _error(response: httpx.Response, frame_id: str | None) -> ServiceError:
        retry_after = None
        header = response.headers.get("retry-after")
        if header is not None:
            try:
                retry_after = float(header)
            except ValueError:
                retry_after = None  # an HTTP date: fall back to the backoff
        code, message = "http_error", response.reason_phrase or ""
        try:
            body = response.json()
            error = body.get("error") if isinstance(body, dict) else None
            if isinstance(error, dict):
                code = str(error.get("code", code))
                message = str(error.get("message", message))
                frame_id = body.get("frame_id", frame_id)
        except (json.JSONDecodeError, UnicodeDecodeError):
            message = response.text[:200] or message
        return service_error(
            code, message, status=response.status_code, frame_id=frame_id, retry_after=retry_after
        )

    def send(self, frame: CapturedFrame | bytes, *, frame_id: str | None = None) -> str:
        """Detect one frame and hand the result (or the error result) to ``on_result``.

        The streaming counterpart of :meth:`detect`, shaped like ``ZenohSender.send``: service
        errors become error results instead of exceptions; ``ConnectionFailed`` and
        ``DetectTimeout`` are still raised.  Returns the frame id.
        """
        return self._send(frame, frame_id).frame_id

    def _send(self, frame: CapturedFrame | bytes, frame_id: str | None) -> DetectionResult:
        payload, fid = self._payload(frame, frame_id)
        self.stats.sent += 1
        try:
            result = self.detect(payload, frame_id=fid)
        except ServiceError as exc:
            self.stats.errors += 1
            result = DetectionResult(frame_id=fid or exc.frame_id or "", error=exc)
        if self.on_result is not None:
            self.on_result(result)
        return result

    def stream(self, frames: Iterable[CapturedFrame]) -> Iterator[DetectionResult]:
        """Detect each frame in turn, yielding results (service errors as error results)."""
        for frame in frames:
            yield self._send(frame, None)
