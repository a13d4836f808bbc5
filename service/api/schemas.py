"""Response models of the API (what the OpenAPI schema documents); requests are decoded by hand
in :mod:`service.api.frames` because ``/v1/detect`` takes two media types."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from service.core.loading import TARGET_NAME_PATTERN

__all__ = [
    "DetectResponse",
    "DomainResult",
    "EnrolResponse",
    "Health",
    "ModelInfo",
    "ModelsResponse",
    "PartMembership",
    "Ready",
    "TargetInfo",
    "TargetMembership",
    "TargetsResponse",
]


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Ready(BaseModel):
    status: Literal["ready"] = "ready"
    models: list[str] = Field(description="names of the loaded models")
    zenoh: Literal["up", "disabled"]


class ModelInfo(BaseModel):
    role: Literal["shape", "target"]
    name: str
    format: str
    feature: dict[str, Any] = Field(description="the feature spec the centres were trained on")
    fuzziness: float = Field(description="FCM fuzziness m of eq 8")
    threshold: float = Field(description="membership at or above which the positive class is decided")
    classes: list[str] = Field(description="class names; class 0 is the positive class")
    n_centres: int
    provenance: dict[str, Any] = Field(description="data, sample counts, command, date")


class ModelsResponse(BaseModel):
    mode: Literal["default", "paper"]
    models: list[ModelInfo]


class PartMembership(BaseModel):
    membership: float = Field(ge=0, le=1, description="membership to the target's clothes of this body part")
    matched: bool = Field(description="membership >= the target's threshold")


class TargetMembership(BaseModel):
    membership: float = Field(ge=0, le=1, description="eq 8 membership to the target's clothes")
    is_target: bool = Field(description="membership >= the target's threshold")
    parts: dict[str, PartMembership] = Field(
        default_factory=dict,
        description="per body part ('upper', 'lower') for a target of the parts method; {} for the "
        "paper's method (one histogram of the whole domain)",
    )


class DomainResult(BaseModel):
    id: int
    bbox: list[int] = Field(description="[x0, y0, x1, y1], inclusive pixels", min_length=4, max_length=4)
    contour: list[list[int]] = Field(description="outer boundary, [x, y] pixels (x right, y down)")
    centroid_m: list[float] = Field(description="mean point, camera frame (x right, y down, z forward), m")
    height_m: float
    width_m: float
    pixel_count: int
    human: float = Field(ge=0, le=1, description="membership to the human cluster")
    is_human: bool
    target: float | None = Field(
        None, description="membership to the best-matching target's clothes (human domains of colour frames)"
    )
    is_target: bool | None = Field(None, description="the best-matching target's decision")
    target_name: str | None = Field(None, description="the best-matching target (largest membership)")
    targets: dict[str, TargetMembership] = Field(
        default_factory=dict,
        description="every loaded target's membership and decision; {} when not scored "
        "(no colour, not human, no target)",
    )


class FloorResult(BaseModel):
    plane: list[float] | None = Field(
        description="[a, b, c, d]: a*x + b*y + c*z + d = 0 in the camera frame, metres, unit normal up "
        "(d is the camera's height above it); null when no floor was removed",
        min_length=4,
        max_length=4,
    )
    source: Literal["given", "refined", "fitted", "none"] = Field(
        description="given: the frame's floor as it came; refined: the frame's floor fitted in the frame "
        "near itself; fitted: found in the frame (none given); none: none given and none visible "
        "(nothing removed, heights along the camera's -y)"
    )


class DetectResponse(BaseModel):
    frame_id: str
    floor: FloorResult = Field(description="the floor removed before the 50 mm labelling (paper 2.1)")
    domains: list[DomainResult]
    timings: dict[str, float] = Field(description="milliseconds per stage, with total_ms")


class TargetInfo(BaseModel):
    name: str = Field(description=TARGET_NAME_PATTERN.pattern)
    threshold: float
    fuzziness: float
    fixed: bool = Field(description="loaded from a fixed model file (--target), not enrolled: read-only")
    n_positives: int | None = Field(None, description="positive examples it was learned from")
    negatives: dict[str, int] = Field(
        default_factory=dict, description="negatives by source: given, same_frame_humans, generic"
    )
    date: str | None = Field(None, description="when it was trained (UTC)")
    provenance: dict[str, Any] = Field(description="examples (frame id, domain, pixel counts), training")


class TargetsResponse(BaseModel):
    targets: list[TargetInfo]


class EnrolResponse(BaseModel):
    target: TargetInfo
    replaced: bool = Field(description="a target of this name existed and was replaced")
    warnings: list[str] = Field(description="examples that look doubtful (not judged human, ...)")
    timings: dict[str, float] = Field(description="milliseconds: examples_ms, training_ms, total_ms")
