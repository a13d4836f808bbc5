"""Response models of the API (what the OpenAPI schema documents); requests are decoded by hand
in :mod:`service.api.frames` because ``/v1/detect`` takes two media types."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

__all__ = ["DetectResponse", "DomainResult", "Health", "ModelInfo", "ModelsResponse", "Ready"]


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
    target: float | None = Field(None, description="membership to the target's clothes (colour frames)")
    is_target: bool | None = None


class DetectResponse(BaseModel):
    frame_id: str
    domains: list[DomainResult]
    timings: dict[str, float] = Field(description="milliseconds per stage, with total_ms")
