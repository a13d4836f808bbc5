"""Dependencies of the routers, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from service.core.detector import Detector
from service.targets import TargetRegistry

from .errors import ApiError
from .state import ServiceState

__all__ = ["ReadyDetector", "ReadyTargets", "State"]


def get_state(request: Request) -> ServiceState:
    state: ServiceState = request.app.state.service
    return state


State = Annotated[ServiceState, Depends(get_state)]


def get_detector(state: State) -> Detector:
    if state.detector is None:
        raise ApiError(503, "not_ready", f"not ready: {state.not_ready_reason}", headers={"Retry-After": "1"})
    return state.detector


ReadyDetector = Annotated[Detector, Depends(get_detector)]


def get_targets(state: State) -> TargetRegistry:
    if state.detector is None or state.targets is None:
        raise ApiError(503, "not_ready", f"not ready: {state.not_ready_reason}", headers={"Retry-After": "1"})
    registry: TargetRegistry = state.targets
    return registry


ReadyTargets = Annotated[TargetRegistry, Depends(get_targets)]
