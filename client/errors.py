"""The client's exceptions.

Every exception the client raises on purpose derives from :class:`ClientError`, so a robot's
main loop can catch one type::

    ClientError
    ├── CaptureError            a camera, driver, recording or replay file cannot be used;
    │                           ``hint`` says what to install or check (also in the message)
    └── DetectError             a frame did not get a detection result
        ├── ServiceError        the service answered with an error payload: ``code`` (stable,
        │   │                   e.g. ``bad_frame``), ``message`` (the server's reason),
        │   │                   ``status`` (HTTP status, None over Zenoh), ``frame_id``
        │   ├── RequestRejected the frame or request is wrong (HTTP 4xx, Zenoh ``bad_frame``,
        │   │                   ``bad_request``, ``payload_too_large``): do not retry it
        │   └── ServiceBusy     overloaded or not ready (HTTP 503, Zenoh ``busy``,
        │                       ``too_many_robots``, ``not_ready``): retry later;
        │                       ``retry_after`` seconds when the server said
        ├── ConnectionFailed    the service could not be reached (after the retries)
        └── DetectTimeout       no answer within the timeout (also a ``TimeoutError``)

:class:`client.wire.WireError` (a ``ValueError``) is raised as it is for frames that cannot be
encoded: a programming error, not a runtime condition.
"""

from __future__ import annotations

__all__ = [
    "CaptureError",
    "ClientError",
    "ConnectionFailed",
    "DetectError",
    "DetectTimeout",
    "RequestRejected",
    "ServiceBusy",
    "ServiceError",
    "service_error",
]

# Error codes of the service (HTTP and Zenoh) that mean "do not resend this as it is".
_REJECTED_CODES = frozenset(
    {
        "bad_frame",
        "bad_request",
        "payload_too_large",
        "unsupported_media_type",
        "validation_error",
        "not_found",
        "method_not_allowed",
        "request_timeout",
        # enrolment (``/v1/targets/{name}``, ``<prefix>/targets/<name>/enrol``)
        "bad_name",
        "bad_example",
        "unknown_frame",
        "conflict",
    }
)
_BUSY_CODES = frozenset({"busy", "too_many_robots", "not_ready"})


class ClientError(Exception):
    """Base of every error the client raises on purpose."""


class CaptureError(ClientError):
    """A frame source cannot be opened or read: missing driver, no device, bad recording.

    ``hint`` is the one thing to do about it (an install command, a path to check), or ``""``;
    the message already ends with it.
    """

    def __init__(self, message: str, hint: str = "") -> None:
        super().__init__(f"{message}; {hint}" if hint else message)
        self.hint = hint


class DetectError(ClientError):
    """A request to the service (a detection, an enrolment) did not get its answer."""


class ServiceError(DetectError):
    """The service answered with an error payload ``{"error": {"code", "message"}, "frame_id"}``."""

    def __init__(
        self,
        code: str,
        message: str,
        *,
        status: int | None = None,
        frame_id: str | None = None,
        retry_after: float | None = None,
    ) -> None:
        where = f"HTTP {status} " if status is not None else ""
        super().__init__(f"{where}{code}: {message}")
        self.code = code
        self.message = message
        self.status = status
        self.frame_id = frame_id
        self.retry_after = retry_after


class RequestRejected(ServiceError):
    """The service refused the frame or request as malformed or too large (do not retry it)."""


class ServiceBusy(ServiceError):
    """The service is overloaded or not ready; retry after ``retry_after`` seconds (or shortly)."""


class ConnectionFailed(DetectError):
    """The service could not be reached."""


class DetectTimeout(DetectError, TimeoutError):
    """No answer arrived within the timeout."""


def service_error(
    code: str,
    message: str,
    *,
    status: int | None = None,
    frame_id: str | None = None,
    retry_after: float | None = None,
) -> ServiceError:
    """The most specific :class:`ServiceError` subclass for an error ``code`` (and HTTP status)."""
    cls: type[ServiceError] = ServiceError
    if code in _BUSY_CODES or status == 503:
        cls = ServiceBusy
    elif code in _REJECTED_CODES or (status is not None and 400 <= status < 500):
        cls = RequestRejected
    return cls(code, message, status=status, frame_id=frame_id, retry_after=retry_after)
