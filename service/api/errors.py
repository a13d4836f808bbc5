"""The one error shape of the API, its exception and its handlers.

Every error answer, whatever raised it, is ``application/json``::

    {"error": {"code": "bad_frame", "message": "depth: expected 16-bit ..."}, "frame_id": null}

the same payload the Zenoh front end publishes (:func:`client.wire.error_payload`).  ``code`` is
a :class:`client.errors.ErrorCode` (stable, for programs), whose ``http_status`` is the status;
``message`` says what was wrong and what was expected (for people).  Retryable codes (``busy``,
``not_ready``) carry ``Retry-After``.

Exceptions::

    ServiceFault             raised by the routers and the pool: code, message (+ headers)
    HTTPException            Starlette's (404, 405, malformed multipart): code from the status
    RequestValidationError   FastAPI's (query parameters): 422 validation_error
    FrameError, EnrolmentError   a stage's own exception: its code (service.errors.fault_of)
    Exception                anything else: 500 internal, logged with its traceback
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from client.wire import error_payload
from service.core.frame import FrameError
from service.errors import ErrorCode, ServiceFault, fault_of
from service.targets import EnrolmentError

__all__ = ["ErrorBody", "ErrorResponse", "error_responses", "install_handlers"]

log = logging.getLogger("service.http")

_DESCRIPTIONS = {
    400: "The frame or a form field is malformed (code bad_frame or bad_request); the message says how.",
    401: "The API token is needed and was not sent (code unauthorized): 'Authorization: Bearer <token>'.",
    403: "The API token is wrong, or target changes are closed: the service is reachable from the "
    "network and has no API token (code forbidden).",
    404: "No such target (code not_found).",
    408: "The body did not arrive within body_timeout_s, or arrived slower than min_body_rate.",
    409: "The target comes from a fixed model file and cannot be changed at run time (code conflict).",
    413: "The body exceeds max_body_bytes or the frame exceeds max_frame_pixels.",
    415: "Content-Type is not one the endpoint takes (multipart/form-data, or application/octet-stream "
    "for /v1/detect, application/json for enrolment by reference).",
    422: "A query parameter is invalid (validation_error), an enrolment example is unusable "
    "(bad_example: empty mask, no such domain, not a human domain, no colour, mask overlapping no "
    "domain), or a referenced frame is not among the recent frames kept (unknown_frame).",
    503: "Not ready (code not_ready), or every detection place or body reading place is taken "
    "(code busy; see Retry-After).",
}


class ErrorBody(BaseModel):
    code: ErrorCode = Field(description="stable machine-readable code", examples=["bad_frame"])
    message: str = Field(description="what was wrong and what was expected")


class ErrorResponse(BaseModel):
    """An error answer."""

    error: ErrorBody
    frame_id: str | None = Field(None, description="the frame's id when it was read before the error")


def error_response(
    code: ErrorCode, message: str, frame_id: str | None = None, headers: dict[str, str] | None = None
) -> JSONResponse:
    """The JSON error answer of ``code``, with its status (and ``Retry-After`` when retryable)."""
    if code.retryable:
        headers = {"Retry-After": "1", **(headers or {})}
    return JSONResponse(error_payload(code, message, frame_id), status_code=code.http_status, headers=headers)


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` entry of a route answering ``statuses`` with :class:`ErrorResponse`."""
    out: dict[int | str, dict[str, Any]] = {}
    for status in statuses:
        entry: dict[str, Any] = {"model": ErrorResponse, "description": _DESCRIPTIONS.get(status, "Error")}
        if status == 503:
            entry["headers"] = {
                "Retry-After": {"description": "seconds to wait (when busy)", "schema": {"type": "integer"}}
            }
        out[status] = entry
    return out


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err.get("loc", ()) if p not in ("query", "body"))
        parts.append(f"{where}: {err.get('msg', 'invalid')}")
    return "; ".join(parts) or "invalid request"


async def _fault(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ServiceFault)
    return error_response(exc.code, exc.message, exc.frame_id, exc.headers)


async def _http_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    code = ErrorCode.for_status(exc.status_code)
    response = error_response(code, str(exc.detail), headers=getattr(exc, "headers", None))
    response.status_code = exc.status_code
    return response


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    return error_response(ErrorCode.VALIDATION_ERROR, _validation_message(exc))


async def _internal_error(request: Request, exc: Exception) -> JSONResponse:
    log.exception("internal error on %s %s", request.method, request.url.path)
    return error_response(ErrorCode.INTERNAL, f"internal error ({type(exc).__name__}); see the service log")


async def _known_error(request: Request, exc: Exception) -> JSONResponse:
    fault = fault_of(exc)
    assert fault is not None
    return await _fault(request, fault)


def install_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ServiceFault, _fault)
    for known in (FrameError, EnrolmentError):  # a stage's own exception: its code
        app.add_exception_handler(known, _known_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(Exception, _internal_error)
