"""``/v1/targets``: enrol, list and delete the target persons searched for.

``POST /v1/targets/{name}`` takes a multipart body of examples of one person: the i-th ``depth``,
``color`` and ``mask`` files form example i (nonzero mask pixels mark the person; the example
is the gated domain the mask overlaps most, see :mod:`service.targets`), or ``domain_id`` text
fields instead of masks; optional negatives the same way (``negative_depth``, ``negative_color``,
``negative_mask`` / ``negative_domain_id``); the ``intrinsics`` and floor fields of
``/v1/detect`` (shared by every example); ``threshold``; ``frame_id`` (repeated, one per
positive then negative example; default: the depth file's name).  It takes a place in the
detection pool like a detection, and the profile replaces any earlier one of that name only
once it is trained and written: detections running meanwhile keep the previous target set.

By reference, ``POST /v1/targets/{name}`` takes ``application/json`` ``{"examples": [{"robot",
"frame_id", "domain_id"}, ...], "negatives": [...] (optional), "threshold": t (optional)}``:
domains of frames the service detected recently (robot ``"http"`` for ``/v1/detect`` calls
given a ``frame_id``; a Zenoh robot's name for its frames), as their results numbered them.
Nothing is uploaded or detected again (:mod:`service.recent`).  A frame no longer kept gets
422 ``unknown_frame``; a domain that does not exist or is not human, or a frame without
colour, 422 ``bad_example``.
"""

from __future__ import annotations

import asyncio
import functools
import logging
from typing import Annotated, Any

from fastapi import APIRouter, Path, Request
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.core.frame import FrameError
from service.core.loading import TARGET_NAME_PATTERN
from service.core.models import ClassifierModel
from service.errors import ErrorCode, ServiceFault, fault_of
from service.frames import frame_from_upload
from service.settings import Settings
from service.targets import (
    DEFAULT_THRESHOLD,
    MAX_EXAMPLES,
    EnrolmentResult,
    Example,
    TargetRegistry,
    check_name,
    decode_mask,
    enrolment_to_dict,
    parse_reference_body,
    target_info,
)

from .deps import ReadyTargets, State, TargetToken
from .detect import FRAME_FIELDS_SCHEMA, MULTIPART
from .errors import error_responses
from .schemas import EnrolResponse, TargetInfo, TargetsResponse

__all__ = ["router"]

log = logging.getLogger("service.http")
router = APIRouter(tags=["targets"])

ROBOT = "http"
ROLES = {"positive": "", "negative": "negative_"}
FLOOR_FIELDS = ("floor_plane", "sensor_height", "pitch", "roll")
TEXT_FIELDS = ("intrinsics", *FLOOR_FIELDS, "threshold")
REPEATED_TEXT = ("frame_id", "domain_id", "negative_domain_id")
FILE_FIELDS = tuple(f"{p}{k}" for p in ROLES.values() for k in ("depth", "color", "mask"))
JSON = "application/json"
MAX_JSON_BYTES = 64 * 1024  # 32 references take about 3 kB

_THRESHOLD_SCHEMA = {
    "type": "number",
    "minimum": 0,
    "maximum": 1,
    "description": f"decision threshold, default {DEFAULT_THRESHOLD}",
}
# positives and negatives are at most MAX_EXAMPLES in all: half each, as JSON Schema can say it
_HALF = MAX_EXAMPLES // 2
_FILE = {"type": "array", "items": {"type": "string", "format": "binary"}, "maxItems": _HALF}
_DOMAIN_IDS = {"type": "array", "items": {"type": "integer", "minimum": 0}, "maxItems": _HALF}
NAME_PATTERN = f"^{TARGET_NAME_PATTERN.pattern}$"
# the pattern in the schema only: check_name answers 400 bad_name (not 422) for other names
TargetName = Annotated[
    str, Path(json_schema_extra={"pattern": NAME_PATTERN}, description=TARGET_NAME_PATTERN.pattern)
]
FRAME_REFERENCE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["robot", "frame_id", "domain_id"],
    "additionalProperties": False,
    "properties": {
        "robot": {
            "type": "string",
            "minLength": 1,
            "description": 'the Zenoh robot that sent the frame, or "http" for a /v1/detect call',
        },
        "frame_id": {"type": "string", "minLength": 1, "description": "the frame id of that frame's result"},
        "domain_id": {
            "type": "integer",
            "minimum": 0,
            "description": "the person's domain id in that result",
        },
    },
}
_REQUEST_BODY: dict[str, Any] = {
    "required": True,
    "description": "Examples of the target person: the i-th depth, color and mask (or domain_id) "
    f"form example i; at most {MAX_EXAMPLES} examples in all.",
    "content": {
        MULTIPART: {
            "schema": {
                "type": "object",
                "required": ["depth", "color", "intrinsics"],
                "additionalProperties": False,
                "not": {"required": ["floor_plane", "sensor_height"]},
                "properties": {
                    "depth": {
                        **_FILE,
                        "minItems": 1,
                        "description": "16-bit PNG/TIFF depth, mm, one per example",
                    },
                    "color": {
                        **_FILE,
                        "description": "colour image registered to the depth, one per example",
                    },
                    "mask": {
                        **_FILE,
                        "description": "PNG, same size; nonzero pixels mark the target person (or domain_id)",
                    },
                    "domain_id": {
                        **_DOMAIN_IDS,
                        "description": "instead of masks: the person's domain id in /v1/detect's result",
                    },
                    "negative_depth": {
                        **_FILE,
                        "description": "optional negative examples (people who are not the target)",
                    },
                    "negative_color": _FILE,
                    "negative_mask": _FILE,
                    "negative_domain_id": _DOMAIN_IDS,
                    **FRAME_FIELDS_SCHEMA,
                    "threshold": _THRESHOLD_SCHEMA,
                    "frame_id": {
                        "type": "array",
                        "items": {"type": "string", "minLength": 1, "maxLength": 256},
                        "maxItems": MAX_EXAMPLES,
                        "description": "one per example (positives, then negatives); default: the depth "
                        "file's name",
                    },
                },
            }
        },
        JSON: {
            "schema": {
                "type": "object",
                "description": "Enrolment by reference: domains of frames the service detected recently "
                "(the last enrol_cache_frames frames with a frame id of each robot; HTTP detections are "
                'robot "http"). Nothing is uploaded or detected again.',
                "required": ["examples"],
                "additionalProperties": False,
                "properties": {
                    "examples": {
                        "type": "array",
                        "minItems": 1,
                        "maxItems": _HALF,
                        "items": FRAME_REFERENCE_SCHEMA,
                        "description": "the target person, one human domain per example",
                    },
                    "negatives": {
                        "type": "array",
                        "maxItems": _HALF,
                        "items": FRAME_REFERENCE_SCHEMA,
                        "description": "optional: people who are not the target; default: the other "
                        "humans of the examples' frames plus the generic negatives",
                    },
                    "threshold": _THRESHOLD_SCHEMA,
                },
            },
            "example": {
                "examples": [
                    {"robot": "r1", "frame_id": "r1-000412", "domain_id": 0},
                    {"robot": "r2", "frame_id": "r2-000398", "domain_id": 2},
                ],
                "threshold": DEFAULT_THRESHOLD,
            },
        },
    },
}


def _info(model: ClassifierModel, fixed: bool) -> TargetInfo:
    return TargetInfo.model_validate(target_info(model, fixed))


async def _read_examples(request: Request, body: bytes) -> dict[str, Any]:
    """The form as ``{field: [bytes | str, ...]}`` (files read), refusing unknown fields."""

    async def replay() -> dict[str, Any]:
        return {"type": "http.request", "body": body, "more_body": False}

    try:
        form = await Request(request.scope, replay).form(
            max_files=3 * MAX_EXAMPLES, max_fields=len(TEXT_FIELDS) + 2 * MAX_EXAMPLES
        )
    except StarletteHTTPException as exc:
        raise ServiceFault(ErrorCode.BAD_REQUEST, f"multipart body: {exc.detail}") from None
    try:
        unknown = sorted(set(form.keys()) - set(FILE_FIELDS) - set(TEXT_FIELDS) - set(REPEATED_TEXT))
        if unknown:
            raise ServiceFault(
                ErrorCode.BAD_REQUEST,
                f"unknown form field(s) {', '.join(unknown)}; expected files {', '.join(FILE_FIELDS)} and "
                f"fields {', '.join(TEXT_FIELDS + REPEATED_TEXT)}",
            )
        fields: dict[str, Any] = {}
        for name in FILE_FIELDS:
            files: list[tuple[str, bytes]] = []
            for value in form.getlist(name):
                if not isinstance(value, UploadFile):
                    raise ServiceFault(
                        ErrorCode.BAD_REQUEST, f"{name}: expected a file upload, got a text field"
                    )
                files.append((value.filename or "", await value.read()))
            fields[name] = files
        for name in TEXT_FIELDS + REPEATED_TEXT:
            values = form.getlist(name)
            if any(isinstance(v, UploadFile) for v in values):
                raise ServiceFault(ErrorCode.BAD_REQUEST, f"{name}: expected a text field, got a file upload")
            if name in TEXT_FIELDS and len(values) > 1:
                raise ServiceFault(ErrorCode.BAD_REQUEST, f"{name}: given {len(values)} times, expected once")
            fields[name] = values if name in REPEATED_TEXT else (values[0] if values else None)
        return fields
    finally:
        await form.close()


def _examples(fields: dict[str, Any], settings: Settings) -> list[Example]:
    """Decode every example (in a worker thread); raises ``ServiceFault``, ``FrameError`` or
    ``EnrolmentError``."""
    floor = {k: fields[k] for k in FLOOR_FIELDS}
    frame_ids = list(fields["frame_id"])
    examples: list[Example] = []
    for role, prefix in ROLES.items():
        depths, colours, masks = (fields[f"{prefix}{k}"] for k in ("depth", "color", "mask"))
        domain_ids = fields[f"{prefix}domain_id"]
        n = len(depths)
        if role == "positive" and n == 0:
            raise ServiceFault(
                ErrorCode.BAD_REQUEST, "depth: at least one example is needed (files depth, color, mask)"
            )
        if len(colours) != n or (masks and domain_ids) or len(masks or domain_ids) != n:
            raise ServiceFault(
                ErrorCode.BAD_REQUEST,
                f"{prefix}depth, {prefix}color and {prefix}mask (or {prefix}domain_id) must come in equal "
                f"numbers, the i-th of each forming example i; got {n} {prefix}depth, {len(colours)} "
                f"{prefix}color, {len(masks)} {prefix}mask and {len(domain_ids)} {prefix}domain_id",
            )
        for i in range(n):
            (depth_name, depth), (_, colour) = depths[i], colours[i]
            frame_id = frame_ids.pop(0) if frame_ids else depth_name
            try:
                frame = frame_from_upload(
                    depth,
                    colour,
                    intrinsics=fields["intrinsics"],
                    **floor,
                    frame_id=frame_id,
                    max_pixels=settings.max_frame_pixels,
                )
            except FrameError as exc:
                raise type(exc)(f"{role} example {i}: {exc}") from None
            mask, domain_id = None, None
            if masks:
                mask = decode_mask(masks[i][1], f"{role} example {i}: {prefix}mask")
            else:
                text = str(domain_ids[i]).strip()
                if not text.lstrip("-").isdigit():
                    raise ServiceFault(
                        ErrorCode.BAD_REQUEST, f"{prefix}domain_id {i}: expected an integer, got {text!r}"
                    )
                domain_id = int(text)
            examples.append(Example(frame, mask, domain_id, role))  # type: ignore[arg-type]
    if frame_ids:
        raise ServiceFault(ErrorCode.BAD_REQUEST, f"{len(frame_ids)} frame_id field(s) more than examples")
    return examples


def _threshold(text: str | None) -> float:
    if text is None or not str(text).strip():
        return DEFAULT_THRESHOLD
    try:
        value = float(text)
    except ValueError:
        raise ServiceFault(
            ErrorCode.BAD_REQUEST, f"threshold: expected a number in [0, 1], got {text!r}"
        ) from None
    if not 0.0 <= value <= 1.0:
        raise ServiceFault(ErrorCode.BAD_REQUEST, f"threshold: expected a number in [0, 1], got {value}")
    return value


def _enrol_references(registry: TargetRegistry, name: str, body: bytes) -> EnrolmentResult:
    refs, threshold = parse_reference_body(body)
    return registry.enrol_references(name, refs, threshold=threshold, command=f"POST /v1/targets/{name}")


def _enrol_work(
    registry: TargetRegistry, name: str, fields: dict[str, Any], settings: Settings
) -> EnrolmentResult:
    examples = _examples(fields, settings)
    return registry.enrol(
        name, examples, threshold=_threshold(fields["threshold"]), command=f"POST /v1/targets/{name}"
    )


@router.post(
    "/v1/targets/{name}",
    response_model=EnrolResponse,
    summary="Enrol (or re-enrol) a target person from examples",
    responses=error_responses(400, 401, 403, 404, 408, 409, 413, 415, 422, 503),
    openapi_extra={"requestBody": _REQUEST_BODY},
)
async def enrol_target(
    name: TargetName, request: Request, state: State, registry: ReadyTargets, _token: TargetToken
) -> EnrolResponse:
    settings, metrics, pool, bodies = state.settings, state.metrics, state.pool, state.bodies
    assert pool is not None and bodies is not None
    try:
        media = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
        if media not in (MULTIPART, JSON):
            raise ServiceFault(
                ErrorCode.UNSUPPORTED_MEDIA_TYPE,
                f"expected {MULTIPART} (files depth, color, mask; fields intrinsics, ...) or {JSON} "
                '(by reference: {"examples": [{"robot", "frame_id", "domain_id"}]}), '
                f"found {media or 'no Content-Type'}",
            )
        try:
            check_name(name)
            pool.check_free()
            limit = min(settings.max_body_bytes, MAX_JSON_BYTES) if media == JSON else settings.max_body_bytes
            body = await bodies.read(request, limit=limit, timeout_s=settings.body_timeout_s)
            async with pool.place():
                if media == JSON:
                    work = functools.partial(_enrol_references, registry, name, body)
                else:
                    fields = await _read_examples(request, body)
                    work = functools.partial(_enrol_work, registry, name, fields, settings)
                result = await pool.run(work)
        except Exception as exc:
            fault = fault_of(exc)
            if fault is None:
                raise
            raise fault from None
    except ServiceFault as fault:
        metrics.error(ROBOT, fault.code)
        log.info(
            "enrolment of %s refused: %s %s", name, fault.status, fault.message, extra={"code": fault.code}
        )
        raise
    return EnrolResponse.model_validate(enrolment_to_dict(result))


@router.get(
    "/v1/targets",
    response_model=TargetsResponse,
    summary="The targets searched for",
    responses=error_responses(503),
)
async def list_targets(registry: ReadyTargets) -> TargetsResponse:
    return TargetsResponse(targets=[_info(model, fixed) for model, fixed in registry.profiles()])


@router.get(
    "/v1/targets/{name}",
    response_model=TargetInfo,
    summary="One target and its provenance",
    responses=error_responses(400, 404, 422, 503),
)
async def get_target(name: TargetName, registry: ReadyTargets) -> TargetInfo:
    check_name(name)  # an EnrolmentError is answered with its code (service.api.errors)
    model = registry.get(name)
    return _info(model, name in registry.fixed)


@router.delete(
    "/v1/targets/{name}",
    status_code=204,
    summary="Stop searching for a target and delete its profile",
    responses=error_responses(400, 401, 403, 404, 409, 422, 503),
)
async def delete_target(name: TargetName, registry: ReadyTargets, _token: TargetToken) -> None:
    await asyncio.to_thread(registry.delete, name)  # EnrolmentError: its code
