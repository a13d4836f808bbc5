"""The loaded models: feature spec, threshold and provenance of each (the shape model, then every
target by name)."""

from __future__ import annotations

from fastapi import APIRouter

from service.core.models import ClassifierModel

from .deps import ReadyDetector, State
from .errors import error_responses
from .schemas import ModelInfo, ModelsResponse

__all__ = ["router"]

router = APIRouter(tags=["models"])


def _info(role: str, model: ClassifierModel) -> ModelInfo:
    return ModelInfo.model_validate(
        {
            "role": role,
            "name": model.name,
            "format": model.format,
            "feature": model.feature,
            "fuzziness": model.fuzziness,
            "threshold": model.threshold,
            "classes": list(model.classes),
            "n_centres": int(model.centres.shape[0]),
            "provenance": model.provenance,
        }
    )


@router.get(
    "/v1/models",
    response_model=ModelsResponse,
    summary="The loaded models",
    responses=error_responses(503),
)
async def list_models(state: State, detector: ReadyDetector) -> ModelsResponse:
    models = [_info("shape", detector.shape_model)]
    models += [_info("target", detector.targets[name]) for name in sorted(detector.targets)]
    return ModelsResponse(mode=state.settings.mode, models=models)
