"""One way from a frame to its result: decode, detect, keep, encode.

:func:`run_detection` is what every front end calls (``POST /v1/detect``, the Zenoh frame workers
and queryable, the ROS 2 front end).  It takes the frame as wire bytes (decoded by the one wire
decoder, :func:`service.frames.frame_from_wire`) or, for multipart uploads, a function that builds
the ``Frame``; detects it with :func:`detect_frame` in the caller's thread, or hands it to a
detection process (:class:`service.processes.DetectionProcesses`, whose workers call the same
:func:`detect_frame`); keeps it among the recent frames (:mod:`service.recent`) when it has a frame
id; and returns an :class:`Outcome`: the result already encoded as JSON (``detection_to_json``,
the text of ``client.wire.encode_result(detection_to_dict(...))``), the detector's timings, the
decode time and the overlay PNG when asked for.  Both paths give the same bytes except the
timings.  Bad frames raise :class:`~service.frames.FrameTooLarge` or
:class:`~service.core.frame.FrameError` (with ``frame_id`` set when the frame id was known), in
both paths; :func:`service.errors.fault_of` turns them into error codes.

The recent-frames cache is filled in two ways on purpose: in this process the entry keeps each
human domain's colour box and mask and computes its features only if an enrolment asks
(:func:`service.recent.cached_frame`: nothing is computed per frame), while a detection process
computes the features at once and sends them (13 or 32 floats a person, instead of a colour box
through the pipe); see :mod:`service.processes`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from client import wire
from service.core.detector import Analysis, Detector
from service.core.floor_fit import FloorFit
from service.core.frame import FloorPlane, Frame, FrameError
from service.floor_tracker import FloorTracker
from service.frames import frame_from_wire, frame_to_wire
from service.recent import RecentFrames

if TYPE_CHECKING:
    from service.processes import DetectionProcesses

__all__ = ["Outcome", "detect_frame", "run_detection", "warm_colour_table"]

log = logging.getLogger(__name__)

FEATURE_DTYPE = np.float64  # the cached features, as the pipe carries them


@dataclass(frozen=True)
class Outcome:
    """One detected frame, whatever path it took."""

    result: bytes  # detection_to_json(detection)
    timings: dict[str, float]  # the detector's (with total_ms), as in the result
    decode_ms: float
    frame_id: str
    n_domains: int  # gated domains in the result
    png: bytes | None = None  # the overlay, when asked for
    floor: tuple[tuple[float, float, float, float] | None, str] | None = None  # (plane, source) removed


# --------------------------------------------------------------------------------------------
# the seam
# --------------------------------------------------------------------------------------------


def run_detection(
    source: bytes | Callable[[], Frame],
    robot: str,
    *,
    detector: Detector,
    recent: RecentFrames | None,
    processes: DetectionProcesses | None,
    max_bytes: int,
    max_pixels: int,
    overlay: bool = False,
    floors: FloorTracker | None = None,
) -> Outcome:
    """Detect one frame (wire bytes, or a function building the ``Frame``) for ``robot``.

    Runs in the caller's thread (``processes is None``) or in a worker process; keeps the frame
    in ``recent`` when it has a frame id.  With ``floors``, a frame that comes without a floor is
    fitted near the robot's tracked floor (the prior of ``fit_floor``), and the floor the frame
    used is folded into the robot's track.  See the module docstring.
    """
    now = time.monotonic()
    floor_prior = None if floors is None else floors.prior(robot, now)
    if processes is not None:
        if isinstance(source, bytes | bytearray | memoryview):
            data, decode_ms, limit = bytes(source), 0.0, max_bytes
        else:  # an upload, checked as decoded images: its wire copy is internal, bounded by pixels
            start = time.perf_counter()
            frame = source()
            decode_ms = (time.perf_counter() - start) * 1000.0
            data, limit = _frame_wire(frame), wire.frame_bytes_bound(max_pixels)
        outcome, cached = processes.detect(
            data, keep=recent is not None, overlay=overlay, max_bytes=limit, floor_prior=floor_prior
        )
        if cached is not None and recent is not None:
            from service.processes import cached_entry  # processes is imported: it was given

            recent.put(cached_entry(robot, cached))
        if decode_ms:
            outcome = dataclasses.replace(outcome, decode_ms=outcome.decode_ms + decode_ms)
    else:
        start = time.perf_counter()
        if isinstance(source, bytes | bytearray | memoryview):
            frame = frame_from_wire(bytes(source), max_bytes=max_bytes, max_pixels=max_pixels)
        else:
            frame = source()
        decode_ms = (time.perf_counter() - start) * 1000.0
        outcome, analysis = detect_frame(
            detector,
            frame,
            keep=recent is not None,
            overlay=overlay,
            decode_ms=decode_ms,
            floor_prior=floor_prior,
        )
        if recent is not None and analysis is not None:
            recent.keep(robot, frame, analysis)
    if floors is not None and outcome.floor is not None:
        plane, used = outcome.floor
        fit = FloorFit(None if plane is None else FloorPlane(*plane), used, 0, math.nan, "detected")  # type: ignore[arg-type]
        floors.update(robot, fit, now)
    return outcome


def _frame_wire(frame: Frame) -> bytes:

    try:
        return frame_to_wire(frame)
    except wire.WireError as exc:  # a value the wire format cannot carry (checked on upload too)
        raise FrameError(str(exc)) from None


def detect_frame(
    detector: Detector,
    frame: Frame,
    *,
    keep: bool,
    overlay: bool,
    decode_ms: float,
    floor_prior: FloorPlane | None = None,
) -> tuple[Outcome, Analysis | None]:
    """Detect ``frame``: with ``keep`` (and a frame id), :meth:`Detector.detect_kept` for the
    recent-frames cache, else :meth:`Detector.detect`; a ``FrameError`` gets the frame's id."""
    analysis = None
    try:
        if keep and frame.frame_id:
            analysis = detector.detect_kept(frame, floor_prior=floor_prior)
            detection = analysis.detection
        else:
            detection = detector.detect(frame, floor_prior=floor_prior)
    except FrameError as exc:
        exc.frame_id = frame.frame_id  # type: ignore[attr-defined]
        raise
    return _outcome(detection, frame, decode_ms, overlay), analysis


def _outcome(detection: Any, frame: Frame, decode_ms: float, overlay: bool) -> Outcome:
    from service.core.results import detection_to_json

    png = _overlay_png(detection, frame) if overlay else None
    floor = None if detection.floor is None else (detection.floor.plane, detection.floor.source)
    return Outcome(
        detection_to_json(detection),
        dict(detection.timings),
        decode_ms,
        detection.frame_id,
        len(detection.domains),
        png,
        floor,
    )


def _overlay_png(detection: Any, frame: Frame) -> bytes:
    import cv2

    from service.core.overlay import draw_overlay

    ok, encoded = cv2.imencode(".png", draw_overlay(detection, frame.depth, frame.color)[:, :, ::-1])
    if not ok:
        raise RuntimeError("OpenCV could not encode the overlay PNG")
    return bytes(encoded.tobytes())


def warm_colour_table(detector: Detector) -> threading.Thread:
    """Build ``detector``'s colour table (``Detector.colour_lut``: 0.9 s of one core, 13.6 MB,
    one per process) in a daemon thread, so that readiness does not wait for it; returns the
    thread.

    A detector with targets already has its table (it is built with the detector).  Without
    targets, detection never reads it; enrolment (and, in a detection process, the histograms
    kept for enrolment by reference) does, and a caller that comes while it is being built
    waits for it (``service.core.detector.colour_lut`` builds it once per process, under a
    lock).  Measured with ``bench/bench_startup.py``: this takes the build off the 3 s start-up
    budget (see ``service/app.py``).  A failed build is logged and left to the first use."""

    def build() -> None:
        start = time.perf_counter()
        try:
            detector.colour_lut  # noqa: B018
        except Exception:
            log.exception("building the colour table failed; it will be built at its first use")
            return
        log.debug("colour table ready after %.0f ms", (time.perf_counter() - start) * 1000.0)

    thread = threading.Thread(target=build, name="fcm-colour-table", daemon=True)
    thread.start()
    return thread
