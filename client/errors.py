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
        │   ├── RequestRejected the frame or request is wrong (an :class:`ErrorCode` with a
        │   │                   4xx status, over HTTP or Zenoh): do not retry it
        │   └── ServiceBusy     overloaded or not ready (a retryable :class:`ErrorCode`:
        │                       ``busy``, ``too_many_robots``, ``not_ready``): retry later;
        │                       ``retry_after`` seconds when the server said
        ├── ConnectionFailed    the service could not be reached (after the retries)
        └── DetectTimeout       no answer within the timeout (also a ``TimeoutError``)

:class:`client.wire.WireError` (a ``ValueError``) is raised as it is for frames that cannot be
encoded: a programming error, not a runtime condition.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = [
    "CaptureError",
    "ClientError",
    "ConnectionFailed",
    "DetectError",
    "DetectTimeout",
    "ErrorCode",
    "RequestRejected",
    "ServiceBusy",
    "ServiceError",
    "service_error",
]


class ErrorCode(StrEnum):
    """Every error code of the service's error payload ``{"error": {"code", "message"}, "frame_id"}``,
    over HTTP and Zenoh alike: the one vocabulary of both sides.

    :attr:`http_status` is the status HTTP answers it with; :attr:`retryable` says whether the
    same request may succeed later (busy, not ready) rather than being wrong as it is.
    """

    BAD_FRAME = "bad_frame"  # undecodable wire bytes, an invalid frame or form field value
    BAD_REQUEST = "bad_request"  # a malformed request around the frame (form, header, key)
    UNAUTHORIZED = "unauthorized"  # no API token where one is needed
    FORBIDDEN = "forbidden"  # a wrong API token, or target changes closed without a token
    PAYLOAD_TOO_LARGE = "payload_too_large"  # the body or frame exceeds a limit
    UNSUPPORTED_MEDIA_TYPE = "unsupported_media_type"
    VALIDATION_ERROR = "validation_error"  # an invalid query parameter
    NOT_FOUND = "not_found"  # no such target, or no such route
    METHOD_NOT_ALLOWED = "method_not_allowed"
    REQUEST_TIMEOUT = "request_timeout"  # the body did not arrive in time
    BAD_NAME = "bad_name"  # not a valid target name
    BAD_EXAMPLE = "bad_example"  # an enrolment example that cannot be used
    UNKNOWN_FRAME = "unknown_frame"  # a reference to a frame not (or no longer) kept
    CONFLICT = "conflict"  # a fixed target cannot be changed at run time
    BUSY = "busy"  # every detection place or query slot is taken
    TOO_MANY_ROBOTS = "too_many_robots"  # Zenoh: every robot slot is taken
    NOT_READY = "not_ready"  # starting or shutting down
    INTERNAL = "internal"  # a bug: see the service log

    @property
    def http_status(self) -> int:
        return _HTTP_STATUS[self]

    @property
    def retryable(self) -> bool:
        return self in _RETRYABLE

    @classmethod
    def for_status(cls, status: int) -> ErrorCode:
        """The code an HTTP ``status`` stands for when nothing more specific is known."""
        return _STATUS_CODE.get(status, cls.BAD_REQUEST if status < 500 else cls.INTERNAL)


_HTTP_STATUS: dict[ErrorCode, int] = {
    ErrorCode.BAD_FRAME: 400,
    ErrorCode.BAD_REQUEST: 400,
    ErrorCode.BAD_NAME: 400,
    ErrorCode.UNAUTHORIZED: 401,
    ErrorCode.FORBIDDEN: 403,
    ErrorCode.NOT_FOUND: 404,
    ErrorCode.METHOD_NOT_ALLOWED: 405,
    ErrorCode.REQUEST_TIMEOUT: 408,
    ErrorCode.CONFLICT: 409,
    ErrorCode.PAYLOAD_TOO_LARGE: 413,
    ErrorCode.UNSUPPORTED_MEDIA_TYPE: 415,
    ErrorCode.VALIDATION_ERROR: 422,
    ErrorCode.BAD_EXAMPLE: 422,
    ErrorCode.UNKNOWN_FRAME: 422,
    ErrorCode.INTERNAL: 500,
    ErrorCode.BUSY: 503,
    ErrorCode.TOO_MANY_ROBOTS: 503,
    ErrorCode.NOT_READY: 503,
}
_RETRYABLE = frozenset({ErrorCode.BUSY, ErrorCode.TOO_MANY_ROBOTS, ErrorCode.NOT_READY})
# the generic code of each status (the first code listed for it above)
_STATUS_CODE: dict[int, ErrorCode] = {}
for _code, _status in _HTTP_STATUS.items():
    _STATUS_CODE.setdefault(_status, _code)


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
    known = ErrorCode(code) if code in ErrorCode._value2member_map_ else None
    cls: type[ServiceError] = ServiceError
    if (known is not None and known.retryable) or status == 503:
        cls = ServiceBusy
    elif (known is not None and known.http_status < 500) or (status is not None and 400 <= status < 500):
        cls = RequestRejected
    return cls(code, message, status=status, frame_id=frame_id, retry_after=retry_after)
