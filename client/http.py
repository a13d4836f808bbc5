"""Send frames to the service's HTTP API (``POST /v1/detect``, binary wire frames) with httpx,
and enrol, list and delete target persons (``/v1/targets``).

Retries: a request that could not be sent (connection refused, connect time-out, the
connection dropped before an answer) and a ``503`` (busy or not ready) are retried up to
``retries`` times, waiting ``backoff * 2**attempt`` seconds (capped at ``max_backoff``, with
jitter) or, for a 503, the server's ``Retry-After`` (capped likewise).  Detection has no side
effect, so resending is safe; enrolment trains the same profile from the same examples (the
training is seeded), so a resent enrolment whose first answer was lost only reports
``replaced``; a resent delete that finds the target gone counts as deleted (its first attempt
did it).  A read time-out is not retried (the service is working on it): it raises
:class:`~client.errors.DetectTimeout`.  4xx answers are never retried: they raise
:class:`~client.errors.RequestRejected` carrying the server's ``code`` and ``message``.

Enrolment uploads each example as the multipart files ``POST /v1/targets/{name}`` takes:
depth, colour and mask as PNGs (:func:`client.capture.png.encode_png`: the pixels arrive
exactly), the intrinsics and the floor as text fields shared by every example.

``transport`` is httpx's seam: pass ``httpx.MockTransport`` or an ``httpx.WSGITransport`` to
run against an in-process app in tests.
"""

from __future__ import annotations

import itertools
import json
import random
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from types import TracebackType
from typing import Any
from urllib.parse import quote

import numpy as np

try:
    import httpx
except ModuleNotFoundError as exc:  # a robot-side install without the [http] extra
    if exc.name != "httpx":
        raise
    raise ModuleNotFoundError(
        'the HTTP sender (client.http) needs httpx, which is not installed: pip install "fcm-people[http]"',
        name="httpx",
    ) from None

from ._pending import SenderStats
from .auth import auth_headers
from .capture.base import CapturedFrame
from .capture.png import encode_png
from .enrolment import EnrolExample, Example, Reference, check_target_name, enrol_examples, reference_body
from .errors import ConnectionFailed, DetectError, DetectTimeout, ServiceBusy, ServiceError, service_error
from .results import (
    DetectionResult,
    EnrolmentResult,
    TargetInfo,
    parse_enrolment,
    parse_result,
    parse_targets,
)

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
    token : str, optional
        The service's API token, sent as ``Authorization: Bearer <token>`` (needed to enrol and
        delete targets, and to detect when the service says so); default: the environment
        variable ``FCM_PEOPLE_API_TOKEN`` when set.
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
        token: str | None = None,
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
        try:
            self._detect_url = httpx.URL(f"{self.base_url}/v1/detect")
            self._client = httpx.Client(
                base_url=self.base_url,
                timeout=httpx.Timeout(timeout, connect=connect_timeout),
                transport=transport,
                headers={**auth_headers(token), **(headers or {})},
            )
        except httpx.InvalidURL as exc:
            raise ValueError(f"{base_url!r} is not a service URL like http://HOST:PORT ({exc})") from None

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
        start = time.perf_counter()
        response = self._request(
            "POST", self._detect_url, frame_id=fid, content=payload, headers=_OCTET_STREAM
        )
        latency = (time.perf_counter() - start) * 1000.0
        result = parse_result(self._json(response), latency_ms=latency)
        self.stats.latencies_ms.append(latency)
        self.stats.results += 1
        return result

    def _request(
        self,
        method: str,
        url: httpx.URL,
        *,
        frame_id: str | None = None,
        gone_ok: bool = False,
        **kwargs: Any,
    ) -> httpx.Response:
        """One request with the retries of the module docstring: its 2xx answer, or the error.
        ``gone_ok``: a 404 to a resent request is its answer (an earlier attempt deleted it)."""
        attempt = 0
        while True:
            try:
                response = self._client.request(method, url, **kwargs)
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
                if 200 <= response.status_code < 300 or (
                    gone_ok and attempt > 0 and response.status_code == 404
                ):
                    return response
                error = self._error(response, frame_id)
                if not isinstance(error, ServiceBusy) or attempt >= self.retries:
                    raise error
                time.sleep(self._delay(attempt, error.retry_after))
            attempt += 1
            self.stats.retries += 1

    def _json(self, response: httpx.Response) -> Any:
        try:
            return response.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise DetectError(
                f"{self.base_url} answered {response.status_code} with a body that is not JSON"
            ) from None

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

    # -- targets --------------------------------------------------------------------------------

    def _target_url(self, name: str) -> httpx.URL:
        return httpx.URL(f"{self.base_url}/v1/targets/{quote(check_target_name(name), safe='')}")

    def enrol(
        self,
        name: str,
        examples: Sequence[Example],
        *,
        negatives: Sequence[Example] = (),
        threshold: float | None = None,
    ) -> EnrolmentResult:
        """Teach the service target ``name`` from frames (``POST /v1/targets/{name}``).

        Parameters
        ----------
        name : str
            The target's name (``[a-z0-9_-]{1,64}``, checked by the service); an enrolled
            target of that name is replaced.
        examples : sequence of (CapturedFrame, mask or domain id)
            The person: each frame with colour and either a mask (H x W, nonzero = the person;
            a rough box is enough) or the person's domain id in that frame's detection result.
            Over HTTP the examples share one set of intrinsics (the frames' own) and the
            client's floor, and each role gives either masks or domain ids.
        negatives : sequence of (CapturedFrame, mask or domain id), optional
            People who are not the target (default: the service's).
        threshold : float, optional
            Decision threshold in [0, 1] (default: the service's, 0.65).

        Returns
        -------
        EnrolmentResult

        Raises
        ------
        RequestRejected
            The service refused the examples: ``bad_example`` (empty mask, no such domain,
            mask overlapping no person), ``bad_request`` (a frame without colour, a threshold
            outside [0, 1]), ``bad_name``, ``conflict`` (a fixed target), ``payload_too_large``.
        ServiceBusy, ConnectionFailed, DetectTimeout
            As :meth:`detect`.
        ValueError
            For examples that cannot be sent this way (see ``examples``).
        """
        url = self._target_url(name)
        files, data = self._enrolment_form(enrol_examples(examples, negatives), threshold)
        start = time.perf_counter()
        response = self._request("POST", url, files=files, data=data)
        return parse_enrolment(self._json(response), latency_ms=(time.perf_counter() - start) * 1000.0)

    def enrol_by_reference(
        self,
        name: str,
        examples: Sequence[Reference],
        negatives: Sequence[Reference] = (),
        threshold: float | None = None,
    ) -> EnrolmentResult:
        """Teach the service target ``name`` from domains of frames it detected recently.

        ``examples`` and ``negatives`` are ``(robot, frame_id, domain_id)``: robot ``"http"``
        for frames sent to ``/v1/detect`` (by any HTTP client, with a frame id), a Zenoh
        robot's id for its frames; the domain id as the frame's result numbered it.  Nothing is
        uploaded.  Raises as :meth:`enrol`, with ``unknown_frame`` for a frame the service no
        longer keeps and ``bad_example`` for a domain that is not human or a frame without
        colour.
        """
        url = self._target_url(name)
        body = reference_body(examples, negatives, threshold)
        start = time.perf_counter()
        response = self._request("POST", url, json=body)
        return parse_enrolment(self._json(response), latency_ms=(time.perf_counter() - start) * 1000.0)

    def targets(self) -> list[TargetInfo]:
        """The targets the service searches for, by name (``GET /v1/targets``)."""
        return parse_targets(self._json(self._request("GET", httpx.URL(f"{self.base_url}/v1/targets"))))

    def delete_target(self, name: str) -> None:
        """Stop searching for ``name`` and delete its profile (``DELETE /v1/targets/{name}``).

        Raises :class:`~client.errors.RequestRejected` ``not_found`` when there is no such
        target, ``conflict`` for a fixed one.
        """
        self._request("DELETE", self._target_url(name), gone_ok=True)

    def _enrolment_form(
        self, examples: list[EnrolExample], threshold: float | None
    ) -> tuple[list[tuple[str, tuple[str, bytes, str]]], dict[str, Any]]:
        """The multipart files and fields of ``POST /v1/targets/{name}`` for ``examples``."""
        intrinsics = {e.frame.intrinsics.as_tuple() for e in examples}
        if len(intrinsics) > 1:
            raise ValueError(
                "HTTP enrolment sends one set of intrinsics for every example, and these frames have "
                f"{len(intrinsics)}: enrol them with ZenohSender.enrol, which sends each frame's own"
            )
        files: list[tuple[str, tuple[str, bytes, str]]] = []
        data: dict[str, Any] = {
            "intrinsics": ",".join(repr(v) for v in intrinsics.pop()),
            **self._floor_fields(),
        }
        frame_ids: list[str] = []
        for role, prefix in (("positive", ""), ("negative", "negative_")):
            group = [e for e in examples if e.role == role]
            domain_ids = [str(e.domain_id) for e in group if e.mask is None]
            if domain_ids and len(domain_ids) != len(group):
                raise ValueError(
                    f"over HTTP the {role} examples give either masks or domain ids, not both (the form "
                    "pairs them by position); ZenohSender.enrol takes both"
                )
            if domain_ids:
                data[f"{prefix}domain_id"] = domain_ids
            for i, example in enumerate(group):
                frame = example.frame
                images = {"depth": frame.depth, "color": frame.color}  # no colour: the service refuses it
                if example.mask is not None:
                    images["mask"] = example.mask.astype(np.uint8) * 255
                for kind, image in images.items():
                    if image is not None:
                        files.append(
                            (f"{prefix}{kind}", (f"{prefix}{kind}{i}.png", encode_png(image), "image/png"))
                        )
                frame_ids.append(frame.frame_id or f"{self.robot}-{next(self._seq)}")
        data["frame_id"] = frame_ids
        if threshold is not None:
            data["threshold"] = repr(float(threshold))
        return files, data

    def _floor_fields(self) -> dict[str, str]:
        """The floor text fields of the multipart forms (the client's ``floor_plane`` or ``sensor_pose``)."""
        plane, pose = self.floor_plane, self.sensor_pose
        if plane is not None and pose is not None:
            raise ValueError("give the floor either as floor_plane or as sensor_pose, not both")
        if plane is not None:
            values = plane.as_tuple() if hasattr(plane, "as_tuple") else plane
            return {"floor_plane": ",".join(repr(float(v)) for v in values)}
        if pose is not None:
            height, pitch, roll = (float(v) for v in pose)
            return {"sensor_height": repr(height), "pitch": repr(pitch), "roll": repr(roll)}
        return {}
