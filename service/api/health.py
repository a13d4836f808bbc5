"""Liveness, readiness and Prometheus metrics."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from service.errors import ErrorCode, ServiceFault
from service.metrics import CONTENT_TYPE

from .deps import State
from .errors import error_responses
from .schemas import Health, Ready

__all__ = ["router"]

router = APIRouter(tags=["operations"])


@router.get("/healthz", response_model=Health, summary="The process is alive")
async def healthz() -> Health:
    return Health()


@router.get(
    "/readyz",
    response_model=Ready,
    summary="Models loaded and, when enabled, the Zenoh session up",
    responses=error_responses(503),
)
async def readyz(state: State) -> Ready:
    reason = state.readiness()
    detector = state.detector
    if reason is not None or detector is None:
        raise ServiceFault(ErrorCode.NOT_READY, f"not ready: {reason}")
    names = [detector.shape_model.name, *sorted(detector.targets)]
    return Ready(models=names, zenoh="up" if state.settings.zenoh_enabled else "disabled")


@router.get(
    "/metrics",
    summary="Prometheus metrics (text exposition format)",
    response_class=Response,
    responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}},
)
async def metrics(state: State) -> Response:
    return Response(state.metrics.render(), media_type=CONTENT_TYPE)
