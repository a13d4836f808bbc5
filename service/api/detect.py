"""``POST /v1/detect``: one frame in (multipart image files or a binary wire frame), results out.

Order of work, so that nothing unbounded happens before a check:

1. readiness (503), the API token when ``token_for_detect`` (401, 403), the media type (415);
2. a free place in the detection pool, or 503 + ``Retry-After`` at once (nothing queues
   beyond ``max_inflight``);
3. the body (:mod:`service.api.bodies`, without holding a detection place, so that slow
   clients cannot starve the others): refused from its ``Content-Length`` or while streaming
   past ``max_body_bytes`` (413), when it does not arrive within ``body_timeout_s`` or slower
   than ``min_body_rate`` (408), or when ``max_body_reads`` bodies are already arriving (503);
   an answer sent before the body ended closes the connection;
4. a place in the detection pool (503 when they were taken meanwhile);
5. in a worker thread (:func:`service.pipeline.run_detection`, which hands the frame to a
   detection process when ``detect_processes`` > 0; a process that dies answers 500
   ``internal``): decoding (400 ``bad_frame``, 413 past ``max_frame_pixels``), detection,
   and the overlay PNG when asked for.  A frame with a frame id (the ``frame_id`` field, or the
   wire frame's) is kept among the recent frames as robot ``"http"`` for enrolment by reference
   (``POST /v1/targets/{name}`` with JSON; :mod:`service.recent`).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from client.wire import MAX_FRAME_ID_BYTES
from service.core.frame import Frame, FrameError
from service.errors import ErrorCode, ServiceFault, fault_of
from service.frames import frame_from_upload
from service.pipeline import run_detection
from service.recent import RecentFrames

from .deps import DetectToken, ReadyDetector, State
from .errors import error_responses
from .schemas import DetectResponse
from .state import ServiceState

__all__ = ["router"]

log = logging.getLogger("service.http")
router = APIRouter(tags=["detection"])

ROBOT = "http"
MULTIPART = "multipart/form-data"
OCTET_STREAM = "application/octet-stream"
FILE_FIELDS = ("depth", "color")
TEXT_FIELDS = ("intrinsics", "floor_plane", "sensor_height", "pitch", "roll", "frame_id")

# What the form fields accept, as far as JSON Schema can say it: number lists by pattern
# (decimals without exponents; fx and fy positive, at most 12 digits before the point, cx and cy
# at most 9: inside service.core.frame's ranges), scalars by range.  What it cannot say is
# checked by the service and answered 400 bad_frame: the images' contents (16-bit depth of at
# least 2 x 2 pixels, colour of the same size), a floor plane's geometry (a non-zero normal that
# is not the camera's x axis, the camera at most 1000 m above it), and that the floor is either
# floor_plane or sensor_height.
_DECIMAL = r"[-+]?[0-9]{1,9}(\.[0-9]*)?"
_POSITIVE = r"\+?[1-9][0-9]{0,11}(\.[0-9]*)?"
INTRINSICS_PATTERN = rf"^ *{_POSITIVE} *, *{_POSITIVE} *, *{_DECIMAL} *, *{_DECIMAL} *$"
FLOOR_PLANE_PATTERN = rf"^ *{_DECIMAL} *, *{_DECIMAL} *, *{_DECIMAL} *, *{_DECIMAL} *$"
FRAME_FIELDS_SCHEMA: dict[str, Any] = {
    "intrinsics": {
        "type": "string",
        "pattern": INTRINSICS_PATTERN,
        "description": "fx,fy,cx,cy in pixels (fx, fy in [0.001, 1e12]; |cx|, |cy| <= 1e9)",
        "example": "525,525,320,240",
    },
    "floor_plane": {
        "type": "string",
        "pattern": FLOOR_PLANE_PATTERN,
        "description": "a,b,c,d of the floor plane in the camera frame, metres (or sensor_height): "
        "a non-zero normal (a, b, c), not the camera's x axis, |d| / |(a, b, c)| in (0, 1000]",
        "example": "0,-1,0,0.74",
    },
    "sensor_height": {
        "type": "number",
        "minimum": 0.001,
        "maximum": 1000,
        "description": "camera height above the floor, metres (instead of floor_plane)",
    },
    "pitch": {
        "type": "number",
        "exclusiveMinimum": -90,
        "exclusiveMaximum": 90,
        "description": "camera pitch, degrees, down positive (with sensor_height)",
    },
    "roll": {
        "type": "number",
        "exclusiveMinimum": -90,
        "exclusiveMaximum": 90,
        "description": "camera roll, degrees (with sensor_height)",
    },
}
_MULTIPART_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["depth", "intrinsics"],
    "additionalProperties": False,
    "dependentRequired": {"pitch": ["sensor_height"], "roll": ["sensor_height"]},
    "not": {"required": ["floor_plane", "sensor_height"]},
    "properties": {
        "depth": {
            "type": "string",
            "format": "binary",
            "description": "16-bit single-channel PNG or TIFF, millimetres (0 = no reading)",
        },
        "color": {
            "type": "string",
            "format": "binary",
            "description": "8-bit PNG or JPEG registered to the depth image (same size); optional",
        },
        **FRAME_FIELDS_SCHEMA,
        "frame_id": {
            "type": "string",
            "maxLength": 256,
            "description": 'carried into the result; with it the frame is kept (robot "http") for '
            "enrolment by reference, POST /v1/targets/{name} with JSON; the service takes up to "
            f"{MAX_FRAME_ID_BYTES} bytes of UTF-8",
        },
    },
}

_REQUEST_BODY: dict[str, Any] = {
    "required": True,
    "description": "Either image files and fields (multipart) or one binary wire frame (client.wire).",
    "content": {
        MULTIPART: {
            "schema": _MULTIPART_SCHEMA,
            "encoding": {
                "depth": {"contentType": "image/png, image/tiff, application/octet-stream"},
                "color": {"contentType": "image/png, image/jpeg, application/octet-stream"},
            },
        },
        OCTET_STREAM: {
            "schema": {
                "type": "string",
                "format": "binary",
                "description": "a wire frame: header 'FCMP', version, shape, intrinsics, floor, "
                "frame id, timestamp, then raw uint16 depth and optional uint8 RGB (see client/wire.py)",
            }
        },
    },
}

_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The domains of the frame (JSON), or with ?overlay=png the overlay image",
        "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
    },
    **error_responses(400, 401, 403, 408, 413, 415, 422, 503),
}


def _media_type(request: Request) -> str:
    media = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
    if media not in (MULTIPART, OCTET_STREAM):
        found = media or "no Content-Type"
        raise ServiceFault(
            ErrorCode.UNSUPPORTED_MEDIA_TYPE,
            f"expected {MULTIPART} (files depth, color; fields intrinsics, ...) or {OCTET_STREAM} "
            f"(a wire frame), found {found}",
        )
    return media


async def _read_form(request: Request, body: bytes) -> dict[str, Any]:
    """The multipart fields as ``frame_from_upload`` keyword arguments (files read into bytes)."""

    async def replay() -> dict[str, Any]:
        return {"type": "http.request", "body": body, "more_body": False}

    try:
        form = await Request(request.scope, replay).form(
            max_files=len(FILE_FIELDS), max_fields=len(TEXT_FIELDS)
        )
    except StarletteHTTPException as exc:  # malformed multipart, too many parts
        raise ServiceFault(ErrorCode.BAD_REQUEST, f"multipart body: {exc.detail}") from None
    try:
        unknown = sorted(set(form.keys()) - set(FILE_FIELDS) - set(TEXT_FIELDS))
        if unknown:
            raise FrameError(
                f"unknown form field(s) {', '.join(unknown)}; expected files {', '.join(FILE_FIELDS)} "
                f"and fields {', '.join(TEXT_FIELDS)}"
            )
        for name in FILE_FIELDS + TEXT_FIELDS:
            if len(form.getlist(name)) > 1:
                raise FrameError(f"{name}: given {len(form.getlist(name))} times, expected once")
        fields: dict[str, Any] = {}
        for name in FILE_FIELDS:
            value = form.get(name)
            if isinstance(value, UploadFile):
                fields[name] = await value.read()
            elif value:
                raise FrameError(f"{name}: expected a file upload (image bytes), got a text field")
        if "depth" not in fields:
            raise FrameError("depth: required file field missing (a 16-bit PNG or TIFF in millimetres)")
        for name in TEXT_FIELDS:
            value = form.get(name)
            if isinstance(value, UploadFile):
                raise FrameError(f"{name}: expected a text field, got a file upload")
            fields[name] = value
        return fields
    finally:
        await form.close()


def _recent(state: ServiceState) -> RecentFrames | None:
    targets = state.targets
    return None if targets is None else targets.recent


@router.post(
    "/v1/detect",
    response_model=DetectResponse,
    summary="Detect people in one RGB-D frame",
    responses=_RESPONSES,
    openapi_extra={"requestBody": _REQUEST_BODY},
)
async def detect(
    request: Request,
    state: State,
    detector: ReadyDetector,
    _token: DetectToken,
    overlay: Annotated[
        Literal["png"] | None, Query(description="png: answer with the overlay image instead of JSON")
    ] = None,
) -> Response:
    settings, metrics, pool, bodies = state.settings, state.metrics, state.pool, state.bodies
    assert pool is not None and bodies is not None  # ReadyDetector guarantees a started service
    frame_id: str | None = None
    try:
        media = _media_type(request)
        metrics.frame_received(ROBOT)
        try:
            pool.check_free()  # refuse at once when saturated, before receiving the body
            body = await bodies.read(
                request, limit=settings.max_body_bytes, timeout_s=settings.body_timeout_s
            )
            async with pool.place():
                metrics.inflight(ROBOT, 1)
                try:
                    source: bytes | Callable[[], Frame]
                    if media == OCTET_STREAM:
                        source = body
                    else:
                        fields = await _read_form(request, body)
                        frame_id = fields.get("frame_id")
                        source = functools.partial(
                            frame_from_upload, **fields, max_pixels=settings.max_frame_pixels
                        )
                    outcome = await pool.run(
                        functools.partial(
                            run_detection,
                            source,
                            ROBOT,
                            detector=detector,
                            recent=_recent(state),
                            processes=state.processes,
                            max_bytes=settings.max_body_bytes,
                            max_pixels=settings.max_frame_pixels,
                            overlay=overlay == "png",
                        )
                    )
                finally:
                    metrics.inflight(ROBOT, -1)
        except Exception as exc:
            fault = fault_of(exc, frame_id)
            if fault is None:
                raise
            if fault.code is ErrorCode.INTERNAL:
                log.error("detect failed: %s", exc)
            raise fault from None
    except ServiceFault as fault:
        if fault.code is ErrorCode.BUSY:  # a busy refusal is counted as a drop
            metrics.frame_dropped(ROBOT)
        else:
            metrics.error(ROBOT, fault.code)
        log.info("detect refused: %s %s", fault.status, fault.message, extra={"code": fault.code})
        raise
    metrics.result_published(ROBOT, {**outcome.timings, "decode_ms": outcome.decode_ms})
    if state.live is not None:  # the live view's board: stores references, never waits
        state.live.offer(ROBOT, source, outcome.result)
    log.debug(
        "detect %s: %d domains in %.1f ms",
        outcome.frame_id,
        outcome.n_domains,
        outcome.timings["total_ms"],
        extra={"frame_id": outcome.frame_id, "total_ms": outcome.timings["total_ms"]},
    )
    if outcome.png is not None:
        return Response(outcome.png, media_type="image/png")
    return Response(outcome.result, media_type="application/json")
