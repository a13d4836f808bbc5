"""The live view (``/view/``), its push channel, its assets, and the offline API docs.

Routes (:func:`install` adds them to the app):

=========================== =================================================================
``GET /``, ``GET /view``    redirect to ``/view/``
``GET /view/``              the page (``service/static/view.html``): robots, their latest
                            frame, contours and memberships, targets; click a person to enrol
``/view/static/...``        its script, style sheet and icon (package data; no CDN)
``WS /view/ws``             the push channel (below)
``POST /view/hold``         keep a clicked frame available for enrolment by reference while
                            the operator types a name (:meth:`service.live.LiveBoard.hold`)
``GET /docs``               Swagger UI from assets served here (``/docs/static/``, the files
                            the ``fastapi-offline`` package ships), so it works on a network
                            without internet.  No ``/redoc``: ReDoc's bundle always fetches
                            its vendor's logo from the internet
=========================== =================================================================

The push channel sends JSON text messages, latest state only:

- ``{"type": "hello", "service", "version", "style", "limits"}`` once, ``style`` being
  :func:`service.core.overlay.overlay_style` (the page draws as ``?overlay=png`` does);
- ``{"type": "frame", "robot", "seq", "frame_id", "width", "height", "image", "domains", ...}``
  each time a robot has a newer snapshot than the one this viewer was last sent (the result's
  domains, each with ``kind`` and ``label``; ``image`` a JPEG ``data:`` URL);
- ``{"type": "status", "time", "ready", "robots", "targets"}`` every second: per robot
  rate, latency, last seen and counters (:meth:`service.live.LiveBoard.status`), and the names
  of the targets searched for.

A viewer is sent the next message only when its connection took the previous one, so a slow
viewer skips frames and the service holds nothing for it.  At most ``view_max_viewers``
viewers; past that the socket is closed with code 1013 (try again later).  On shutdown uvicorn
closes the sockets with 1012 (service restart) and the page reconnects by itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from importlib import resources
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request, WebSocket
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field
from starlette.websockets import WebSocketDisconnect

from service.auth import check_browser_request, configured_token
from service.core.overlay import overlay_style
from service.errors import ErrorCode, ServiceFault
from service.live import LiveBoard, TooManyViewers

from .deps import State, TargetToken
from .errors import error_responses
from .state import ServiceState

__all__ = ["install", "router"]

log = logging.getLogger("service.view")
router = APIRouter(tags=["live view"])

STATIC = Path(str(resources.files("service") / "static"))
PAGE = "view.html"
STATUS_EVERY_S = 1.0
SEND_TIMEOUT_S = 5.0  # a viewer that reads nothing for this long is dropped
# Everything from this origin; previews are data: URLs; no inline script or style.
CSP = (
    "default-src 'self'; img-src 'self' data:; script-src 'self'; style-src 'self'; connect-src 'self'; "
    "object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'"
)
_WS_TRY_AGAIN_LATER = 1013
_WS_GOING_AWAY = 1001
_WS_POLICY_VIOLATION = 1008


def _docs_assets() -> Path:
    """The Swagger UI files shipped by ``fastapi-offline`` (a dependency)."""
    return Path(str(resources.files("fastapi_offline") / "static"))


class HoldRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    robot: str = Field(description='the robot of the frame, "http" for /v1/detect calls', max_length=256)
    frame_id: str = Field(description="the frame id of the result shown", max_length=256)


@router.get("/", include_in_schema=False)
async def root() -> RedirectResponse:
    return RedirectResponse("view/", status_code=307)


@router.get("/view", include_in_schema=False)
async def view_redirect() -> RedirectResponse:
    return RedirectResponse("view/", status_code=307)


@router.get("/view/", include_in_schema=False)
async def view_page() -> Response:
    return HTMLResponse(
        (STATIC / PAGE).read_text(encoding="utf-8"),
        headers={
            "Content-Security-Policy": CSP,
            "Cache-Control": "no-cache",
            "X-Content-Type-Options": "nosniff",
        },
    )


@router.post(
    "/view/hold",
    status_code=204,
    summary="Keep a shown frame available for enrolment by reference while a name is typed",
    responses=error_responses(401, 403, 422, 503),
)
async def hold(body: HoldRequest, state: State, _token: TargetToken) -> None:
    """Part of enrolment, so under the same token as enrolment (and the same origin checks)."""
    board, targets = state.live, state.targets
    recent = None if targets is None else targets.recent
    if board is None or recent is None:
        raise ServiceFault(ErrorCode.NOT_READY, "not ready: the live view or the recent frames are off")
    if not board.hold(recent, body.robot, body.frame_id):
        raise ServiceFault(
            ErrorCode.UNKNOWN_FRAME,
            f"frame {body.frame_id!r} of robot {body.robot!r} is no longer kept ({recent.describe()})",
        )


def _hello(request_app: Any, board: LiveBoard) -> dict[str, Any]:
    return {
        "type": "hello",
        "service": request_app.title,
        "version": request_app.version,
        "style": overlay_style(),
        "limits": {
            "max_robots": board.max_robots,
            "fps": round(1.0 / board.interval_s, 3),
            "preview_px": board.preview_px,
        },
    }


def _status(state: ServiceState, board: LiveBoard) -> dict[str, Any]:
    detector = state.detector
    return {
        "type": "status",
        "time": time.time(),
        "ready": state.readiness() is None,
        "robots": board.status(),
        "targets": [] if detector is None else sorted(detector.targets),
    }


@router.websocket("/view/ws")
async def live(websocket: WebSocket) -> None:
    state: ServiceState = websocket.app.state.service
    board = state.live
    try:  # a page of another site must not watch the cameras through the operator's browser
        check_browser_request(
            websocket.headers.get("host"),
            websocket.headers.get("origin"),
            loopback_without_token=state.settings.http_loopback and configured_token(state.settings) is None,
        )
    except ServiceFault as fault:
        log.warning("live view refused: %s", fault.message)
        await websocket.close(_WS_POLICY_VIOLATION, fault.message[:120])
        return
    await websocket.accept()
    if board is None or board.closed:
        await websocket.close(_WS_TRY_AGAIN_LATER, "the service is starting or stopping")
        return
    loop = asyncio.get_running_loop()
    changed = asyncio.Event()

    def notify() -> None:
        with contextlib.suppress(RuntimeError):  # the loop has closed
            loop.call_soon_threadsafe(changed.set)

    try:
        with board.watch(notify):
            await _serve_viewer(websocket, state, board, changed)
    except TooManyViewers as exc:
        await websocket.close(_WS_TRY_AGAIN_LATER, str(exc))
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass  # the viewer went away (RuntimeError: a send after the close)


async def _serve_viewer(
    websocket: WebSocket, state: ServiceState, board: LiveBoard, changed: asyncio.Event
) -> None:
    await _send(websocket.send_json(_hello(websocket.app, board)))
    gone = asyncio.ensure_future(_until_disconnect(websocket))
    sent: dict[str, int] = {}
    next_status = 0.0
    try:
        while not gone.done():
            changed.clear()
            if board.closed:
                await websocket.close(_WS_GOING_AWAY, "the service is stopping")
                return
            for shot in board.snapshots(sent):
                await _send(websocket.send_text(shot.message))
                sent[shot.robot] = shot.seq
            now = time.monotonic()
            if now >= next_status:
                await _send(websocket.send_json(_status(state, board)))
                next_status = now + STATUS_EVERY_S
            waiter = asyncio.ensure_future(changed.wait())
            await asyncio.wait(
                {waiter, gone},
                timeout=max(0.0, next_status - time.monotonic()),
                return_when=asyncio.FIRST_COMPLETED,
            )
            waiter.cancel()
    finally:
        gone.cancel()


async def _send(sending: Any) -> None:
    """One send to a viewer, given up after :data:`SEND_TIMEOUT_S`: a viewer that does not read
    loses its place instead of holding it (``OSError`` ends the viewer's loop)."""
    try:
        await asyncio.wait_for(sending, SEND_TIMEOUT_S)
    except TimeoutError:
        raise OSError(f"the viewer read nothing for {SEND_TIMEOUT_S} s") from None


async def _until_disconnect(websocket: WebSocket) -> None:
    """Read (and ignore) what the viewer sends until it disconnects."""
    while True:
        message = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            return


def _docs_routes(app: FastAPI) -> None:
    assets = "/docs/static"
    app.mount(assets, StaticFiles(directory=_docs_assets()), name="docs-static")
    openapi_url = app.openapi_url or "/openapi.json"
    oauth2 = app.swagger_ui_oauth2_redirect_url or "/docs/oauth2-redirect"

    @app.get("/docs", include_in_schema=False)
    async def swagger(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_swagger_ui_html(
            openapi_url=f"{root}{openapi_url}",
            title=f"{app.title} - Swagger UI",
            oauth2_redirect_url=f"{root}{oauth2}",
            swagger_js_url=f"{root}{assets}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{assets}/swagger-ui.css",
            swagger_favicon_url=f"{root}/view/static/favicon.svg",
            # no validator badge: it would be fetched from validator.swagger.io
            swagger_ui_parameters={**(app.swagger_ui_parameters or {}), "validatorUrl": None},
        )

    @app.get(oauth2, include_in_schema=False)
    async def swagger_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()


def install(app: FastAPI) -> None:
    """Add the live view, its assets and the offline ``/docs`` to ``app`` (built with
    ``docs_url=None, redoc_url=None``, so that FastAPI's CDN pages are not there)."""
    app.include_router(router)
    app.mount("/view/static", StaticFiles(directory=STATIC), name="view-static")
    _docs_routes(app)
