"""Dependencies of the routers, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from service.core.detector import Detector
from service.errors import ErrorCode, ServiceFault
from service.targets import TargetRegistry

from .state import ServiceState

__all__ = ["ReadyDetector", "ReadyTargets", "State"]


def get_state(request: Request) -> ServiceState:
    state: ServiceState = request.app.state.service
    return state


State = Annotated[ServiceState, Depends(get_state)]


def get_detector(state: State) -> Detector:
    if state.detector is None:
        raise ServiceFault(ErrorCode.NOT_READY, f"not ready: {state.not_ready_reason}")
    return state.detector


ReadyDetector = Annotated[Detector, Depends(get_detector)]


def get_targets(state: State) -> TargetRegistry:
    if state.detector is None or state.targets is None:
        raise ServiceFault(ErrorCode.NOT_READY, f"not ready: {state.not_ready_reason}")
    registry: TargetRegistry = state.targets
    return registry


ReadyTargets = Annotated[TargetRegistry, Depends(get_targets)]
