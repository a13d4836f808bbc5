"""The service process: the FastAPI app, its lifespan, logging, and uvicorn.

``create_app(settings)`` builds the app without loading anything; its lifespan then

1. loads the detector once (``load_detector``, with every target profile of
   ``<state>/targets/``; a bad model file stops the start-up with the model's own message),
   builds its colour table in the background when no target needed it already
   (``service.pipeline.warm_colour_table``: 0.9 s that readiness no longer waits for;
   detection without targets never reads it, an early enrolment waits for it), and
   the target registry (``service.targets.TargetRegistry``), the one holder of the current
   detector (replaced each time a target is enrolled or deleted; the HTTP routes and the front
   ends read ``registry.detector`` per request or frame) and of the recently detected frames
   (``service.recent.RecentFrames``, ``enrol_cache_*`` settings) that HTTP and Zenoh
   detections fill for enrolment by reference,
2. with ``detect_processes`` > 0, spawns the detection processes
   (``service.processes.DetectionProcesses``, each loading its own detector; a registry
   listener bumps their target-set version after each enrolment), before any Zenoh session,
3. builds the live board (``service.live.LiveBoard``: each robot's latest frame and result,
   fed by the front ends, read by the live view ``/view/``) and starts the Zenoh front end
   (``service.zenoh_front.ZenohFront``) unless ``zenoh_enabled`` is off: it is imported only
   then, so an HTTP-only service never imports zenoh; with ROS 2 robots configured (``ros2*``
   settings), the ROS 2 front end (``service.ros2.Ros2Front``) starts on the same session,
4. when the app owns its process (``run``), moves the objects of start-up out of the garbage
   collector's way (``service.memory.freeze_startup_objects``),
5. on shutdown closes the ROS 2 front end, then the Zenoh front end (before anything else, so no
   callback runs on a stopped pool), the detection processes and the detection pool.

``run(settings)`` configures logging, keeps the freed heap between frames
(``service.memory``) and serves the app with uvicorn (one process; Zenoh must not be opened
before a fork, so there are no uvicorn workers).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI

from service.api import ROUTERS, view
from service.api.bodies import BodyReads, CloseUnreadBodies
from service.api.errors import install_handlers
from service.api.pool import DetectionPool
from service.api.state import ServiceState
from service.auth import startup_warnings
from service.core.detector import Detector
from service.live import LiveBoard
from service.logs import configure_logging
from service.memory import freeze_startup_objects, keep_freed_heap
from service.metrics import ServiceMetrics
from service.pipeline import warm_colour_table
from service.settings import Settings

if TYPE_CHECKING:
    from service.targets import TargetRegistry

__all__ = ["create_app", "run"]

log = logging.getLogger("service")

EXIT_BAD_MODEL = 4  # a model file cannot be used (3: uvicorn did not start for another reason)

def _load_detector(settings: Settings) -> Detector:
    from service.core.loading import load_detector

    return load_detector(
        settings.models_dir, mode=settings.mode, target=settings.target, state_dir=_state_dir(settings)
    )


def _state_dir(settings: Settings) -> Path:
    from service.core.loading import default_state_dir

    return settings.state_dir or default_state_dir()


def _load_targets(settings: Settings, detector: Detector) -> TargetRegistry:
    from service.recent import RecentFrames
    from service.targets import TargetRegistry

    recent = None
    if settings.enrol_cache_frames > 0:
        recent = RecentFrames(settings.enrol_cache_frames, settings.enrol_cache_bytes)
    return TargetRegistry.create(
        detector, state_dir=_state_dir(settings), models_dir=settings.models_dir, recent=recent
    )


def _start_processes(settings: Settings) -> Any:
    from service.processes import DetectionProcesses

    return DetectionProcesses(
        settings.detect_processes,
        settings.models_dir,
        settings.mode,
        max_frame_bytes=settings.max_body_bytes,
        max_frame_pixels=settings.max_frame_pixels,
        log_level=settings.log_level,
        log_format=settings.log_format,
    ).start()


def _start_zenoh(state: ServiceState) -> Any:
    try:
        from service.zenoh_front import ZenohFront
    except ModuleNotFoundError as exc:
        if exc.name != "service.zenoh_front":
            raise
        raise RuntimeError(
            "the Zenoh front end (service/zenoh_front/) is not installed; run with --no-zenoh "
            "(FCM_PEOPLE_ZENOH_ENABLED=false) for HTTP only"
        ) from None
    assert state.targets is not None
    front = ZenohFront(
        state.targets,
        state.settings,
        state.metrics,
        processes=state.processes,
        live=state.live,
    )
    front.start()
    return front


def _start_ros2(state: ServiceState) -> Any:
    from service.ros2 import Ros2Front, Ros2Options

    front = state.zenoh
    assert state.targets is not None
    return Ros2Front(
        front.session,
        state.targets,
        Ros2Options.from_settings(state.settings),
        state.metrics,
        processes=state.processes,
        floors=front.floors,
        live=state.live,
    ).start()


@contextlib.asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    state: ServiceState = app.state.service
    settings = state.settings
    start = time.perf_counter()
    log.info("loading models from %s", settings.models_dir or "the shipped models/")
    detector = app.state.preloaded or await asyncio.to_thread(_load_detector, settings)
    app.state.preloaded = None
    warm_colour_table(detector)  # in the background: neither detection nor readiness waits for it
    state.targets = registry = await asyncio.to_thread(_load_targets, settings, detector)
    if settings.detect_processes > 0:  # spawned before the Zenoh session is opened (never fork after)
        state.processes = await asyncio.to_thread(_start_processes, settings)
        state.processes.targets_changed(detector)  # the workers take exactly the parent's targets
        registry.add_listener(state.processes.targets_changed)
    state.pool = DetectionPool(settings.workers, settings.max_inflight)
    state.live = LiveBoard(
        max_robots=settings.view_max_robots,
        fps=settings.view_fps,
        preview_px=settings.view_preview_px,
        max_viewers=settings.view_max_viewers,
        metrics=state.metrics,
    )
    state.bodies = BodyReads(
        settings.max_body_reads,
        settings.body_buffer_bytes,
        min_rate=settings.min_body_rate,
        grace_s=settings.body_grace_s,
    )
    log.info(
        "models loaded in %.0f ms (mode %s, targets: %s)",
        (time.perf_counter() - start) * 1000.0,
        settings.mode,
        ", ".join(detector.targets) or "none",
    )
    try:
        if settings.zenoh_enabled:
            state.zenoh = await asyncio.to_thread(_start_zenoh, state)
            log.info("Zenoh front end started (key prefix %s)", settings.key_prefix)
            if settings.ros2_enabled:  # on the same session (service/ros2/)
                state.ros2 = await asyncio.to_thread(_start_ros2, state)
        if app.state.owns_process:
            freeze_startup_objects()
        yield
    finally:
        state.not_ready_reason = "shutting down"
        if state.ros2 is not None:  # before the session it uses closes
            await asyncio.to_thread(state.ros2.close)
            state.ros2 = None
        if state.zenoh is not None:
            await asyncio.to_thread(state.zenoh.close)
            state.zenoh = None
        pool, state.pool, state.targets = state.pool, None, None
        processes, state.processes = state.processes, None
        live, state.live = state.live, None
        if live is not None:
            live.close()
        if processes is not None:  # first, so that a thread waiting on a worker is answered
            await asyncio.to_thread(processes.close)
        if pool is not None:
            await asyncio.to_thread(pool.shutdown)
        log.info("stopped")


def create_app(
    settings: Settings,
    *,
    metrics: ServiceMetrics | None = None,
    owns_process: bool = False,
    detector: Detector | None = None,
) -> FastAPI:
    """The FastAPI app for ``settings``; nothing is loaded until its lifespan runs.

    ``owns_process`` (as ``run`` does): the app is its process's only one, so once started it
    freezes the start-up objects (``service.memory``); an app among others (tests) does not.
    ``detector``: already loaded from ``settings`` (as ``run`` does, to report a bad model file
    in one line); the lifespan then uses it instead of loading its own."""
    # OpenCV's own decoder limit, a backstop for TIFF/JPEG bombs (read at the first decode).
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(settings.max_frame_pixels))
    app = FastAPI(
        title="fcm-people",
        version=_version(),
        summary="People, and one target person, in RGB-D frames (FCM on Fourier descriptors and colour)",
        lifespan=lifespan,
        docs_url=None,  # served from local assets by service.api.view (no CDN)
        redoc_url=None,
    )
    app.state.service = ServiceState(settings=settings, metrics=metrics or ServiceMetrics())
    app.state.owns_process = owns_process
    app.state.preloaded = detector
    install_handlers(app)
    app.add_middleware(CloseUnreadBodies)
    for router in ROUTERS:
        app.include_router(router)
    view.install(app)
    return app


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fcm-people")
    except PackageNotFoundError:
        return "0+unknown"


def run(settings: Settings) -> int:
    """Serve until SIGINT/SIGTERM; returns the exit status (0; ``EXIT_BAD_MODEL`` when a model
    file cannot be used, logged as one line naming the file; 3 when uvicorn did not start)."""
    import uvicorn

    configure_logging(settings.log_level, settings.log_format)
    keep_freed_heap()
    from service.core.models import ModelError

    try:  # here rather than in the lifespan: a bad model file is one line, not a traceback
        detector = _load_detector(settings)
    except ModelError as exc:
        log.error("cannot start: bad model: %s", exc)
        return EXIT_BAD_MODEL
    for warning in startup_warnings(settings):
        log.warning("%s", warning)
    config = uvicorn.Config(
        create_app(settings, owns_process=True, detector=detector),
        host=settings.host,
        port=settings.port,
        log_config=None,
        log_level=settings.log_level.lower(),
        lifespan="on",
        timeout_graceful_shutdown=5,
        server_header=False,
        http="httptools",  # dependencies of the project: measured faster than h11 (pyproject.toml)
        loop="auto",  # uvloop where installed (not on Windows), else asyncio
    )
    server = uvicorn.Server(config)
    try:
        server.run()
    except KeyboardInterrupt:  # uvicorn re-raises the SIGINT it handled, after a clean shutdown
        pass
    return 0 if server.started else 3
