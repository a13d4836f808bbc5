"""Dependencies of the routers, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.auth import check_browser_request, check_token, configured_token, token_of
from service.core.detector import Detector
from service.errors import ErrorCode, ServiceFault
from service.targets import TargetRegistry

from .state import ServiceState

__all__ = ["DetectToken", "ReadyDetector", "ReadyTargets", "State", "TargetToken"]


def get_state(request: Request) -> ServiceState:
    state: ServiceState = request.app.state.service
    return state


State = Annotated[ServiceState, Depends(get_state)]


def get_detector(state: State) -> Detector:
    """The registry's current detector, read once for the request."""
    return get_targets(state).detector


ReadyDetector = Annotated[Detector, Depends(get_detector)]


def get_targets(state: State) -> TargetRegistry:
    registry = state.targets
    if registry is None:
        raise ServiceFault(ErrorCode.NOT_READY, f"not ready: {state.not_ready_reason}")
    return registry


ReadyTargets = Annotated[TargetRegistry, Depends(get_targets)]


_BEARER = HTTPBearer(
    auto_error=False,
    scheme_name="api_token",
    description="the service's api_token: needed to enrol and delete targets (and to detect, with "
    "token_for_detect); without one configured, target changes are open on loopback only",
)
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_BEARER)]


def _check(request: Request, state: ServiceState, loopback: bool) -> None:
    try:
        check_browser_request(
            request.headers.get("host"),
            request.headers.get("origin"),
            loopback_without_token=loopback and configured_token(state.settings) is None,
        )
        check_token(
            configured_token(state.settings),
            token_of(request.headers.get("authorization")),
            action=f"{request.method} {request.url.path}",
            loopback=loopback,
        )
    except ServiceFault as fault:
        if fault.code is ErrorCode.UNAUTHORIZED:
            fault.headers = {"WWW-Authenticate": "Bearer"}
        raise


def require_target_token(request: Request, state: State, _credentials: Credentials) -> None:
    _check(request, state, state.settings.http_loopback)


def require_detect_token(request: Request, state: State, _credentials: Credentials) -> None:
    if state.settings.token_for_detect:
        _check(request, state, True)


TargetToken = Annotated[None, Depends(require_target_token)]
DetectToken = Annotated[None, Depends(require_detect_token)]
