"""The service's one error type and the one mapping from what went wrong to an error code.

Every front end (HTTP, Zenoh) answers a refused request with the same payload,
``{"error": {"code", "message"}, "frame_id"}``, whose codes are :class:`client.errors.ErrorCode`
(shared with the client, which reads them back).  The stages raise their own exceptions, each
meaning one thing (:class:`~service.core.frame.FrameError` an invalid frame,
:class:`~service.targets.EnrolmentError` an unusable enrolment, ...); :func:`fault_of` is the one
place that turns them into a :class:`ServiceFault` with its code, and the HTTP status of a code is
:attr:`ErrorCode.http_status`.  An exception :func:`fault_of` does not know is a bug: the front
ends log it with its traceback and answer ``internal``.
"""

from __future__ import annotations

from client.errors import ErrorCode
from service.core.frame import FrameError
from service.frames import FrameTooLarge
from service.processes import WorkerFailed
from service.targets import EnrolmentError

__all__ = ["ErrorCode", "ServiceFault", "fault_of"]


class ServiceFault(Exception):
    """A refused request: its :class:`ErrorCode`, a message for people, and the frame's id when
    it was read before the error.  ``headers`` are extra HTTP headers (``Allow``, say)."""

    def __init__(
        self,
        code: ErrorCode | str,
        message: str,
        *,
        frame_id: str | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.code = ErrorCode(code)
        self.message = message
        self.frame_id = frame_id
        self.headers = headers

    @property
    def status(self) -> int:
        """The HTTP status of :attr:`code`."""
        return self.code.http_status


def fault_of(exc: BaseException, frame_id: str | None = None) -> ServiceFault | None:
    """The :class:`ServiceFault` a known exception stands for, or None for an unexpected one.

    ``frame_id`` is used when the exception does not carry one of its own.
    """
    if isinstance(exc, ServiceFault):
        return exc
    frame_id = getattr(exc, "frame_id", None) or frame_id
    if isinstance(exc, FrameTooLarge):
        return ServiceFault(ErrorCode.PAYLOAD_TOO_LARGE, str(exc), frame_id=frame_id)
    if isinstance(exc, FrameError):
        return ServiceFault(ErrorCode.BAD_FRAME, str(exc), frame_id=frame_id)
    if isinstance(exc, EnrolmentError):
        return ServiceFault(exc.code, str(exc))
    if isinstance(exc, WorkerFailed):
        return ServiceFault(ErrorCode.INTERNAL, f"internal error: {exc}", frame_id=frame_id)
    return None
