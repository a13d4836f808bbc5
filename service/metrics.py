"""Prometheus metrics of the service, in a registry of their own (not prometheus-client's global one).

One :class:`ServiceMetrics` is built per process (in the app's lifespan) and handed to every front
end: HTTP uses ``robot="http"``, the Zenoh front end the robot id of the key expression.  Every
method is thread-safe (prometheus-client's metrics are) and cheap, so callers may call them from
subscriber callbacks and worker threads alike.

Exported series (``robot`` on all of them; at most ``max_robots`` distinct robot values are kept,
later ones are counted under ``robot="_other"`` so that a misbehaving fleet cannot grow the
series without bound):

=============================================== ========= ========================================
name                                            type      meaning
=============================================== ========= ========================================
``fcm_people_frames_received_total``            counter   frames that arrived (valid or not)
``fcm_people_results_published_total``          counter   results sent back (HTTP 200, Zenoh put)
``fcm_people_frames_dropped_total``             counter   frames replaced by a newer one or
                                                          refused because the service was busy
``fcm_people_errors_total{reason}``             counter   frames answered with an error
``fcm_people_stage_seconds{stage}``             histogram time of each detector stage, and
                                                          ``total``, per published result
``fcm_people_inflight``                         gauge     detections running or waiting (HTTP)
=============================================== ========= ========================================

Typical use by a front end::

    metrics.frame_received(robot)
    try:
        detection = detector.detect(frame)
    except FrameError:
        metrics.error(robot, "bad_frame")
    else:
        metrics.result_published(robot, detection.timings)   # the detector's "*_ms" timings

``reason`` should come from a small fixed set of codes (the error codes of the HTTP API are
``bad_request``, ``bad_frame``, ``payload_too_large``, ``unsupported_media_type``,
``validation_error``, ``busy``, ``not_ready``, ``internal``); never put a message in it.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram
from prometheus_client.exposition import CONTENT_TYPE_LATEST, generate_latest

__all__ = ["CONTENT_TYPE", "OTHER_ROBOT", "ServiceMetrics"]

CONTENT_TYPE = CONTENT_TYPE_LATEST
OTHER_ROBOT = "_other"

# Stage times run from ~0.05 ms (gating) to ~100 ms (a full 640x480 frame on a slow core).
_BUCKETS = (0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5)


class ServiceMetrics:
    """The service's counters and histograms (see the module docstring for the series).

    Parameters
    ----------
    max_robots : int, optional
        Distinct ``robot`` label values kept; further robots share ``robot="_other"``.
    """

    def __init__(self, *, max_robots: int = 256) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.max_robots = max_robots
        self._robots: set[str] = set()
        self._lock = threading.Lock()
        prefix = "fcm_people"
        self._received = Counter(
            f"{prefix}_frames_received", "Frames received", ["robot"], registry=self.registry
        )
        self._published = Counter(
            f"{prefix}_results_published", "Results published", ["robot"], registry=self.registry
        )
        self._dropped = Counter(
            f"{prefix}_frames_dropped",
            "Frames dropped (replaced by a newer frame, or refused while busy)",
            ["robot"],
            registry=self.registry,
        )
        self._errors = Counter(
            f"{prefix}_errors", "Frames answered with an error", ["robot", "reason"], registry=self.registry
        )
        self._stages = Histogram(
            f"{prefix}_stage_seconds",
            "Time of each detector stage per result (stage=total for the whole detection)",
            ["robot", "stage"],
            buckets=_BUCKETS,
            registry=self.registry,
        )
        self._inflight = Gauge(
            f"{prefix}_inflight", "Detections running or waiting", ["robot"], registry=self.registry
        )

    def _robot(self, robot: str) -> str:
        robot = str(robot)
        with self._lock:
            if robot in self._robots:
                return robot
            if len(self._robots) < self.max_robots:
                self._robots.add(robot)
                return robot
        return OTHER_ROBOT

    def frame_received(self, robot: str) -> None:
        """Count one frame that arrived from ``robot`` (before any validation)."""
        self._received.labels(self._robot(robot)).inc()

    def frame_dropped(self, robot: str, count: int = 1) -> None:
        """Count ``count`` frames of ``robot`` that were never processed."""
        self._dropped.labels(self._robot(robot)).inc(count)

    def error(self, robot: str, reason: str) -> None:
        """Count one frame of ``robot`` answered with an error; ``reason`` is a short fixed code."""
        self._errors.labels(self._robot(robot), str(reason)).inc()

    def result_published(self, robot: str, timings: Mapping[str, float]) -> None:
        """Count one result sent to ``robot`` and observe its stage times.

        ``timings`` is the detector's ``{"<stage>_ms": milliseconds, ..., "total_ms": ...}``
        (``Detection.timings``); each key becomes ``stage="<stage>"``.  Front ends may add their
        own stages the same way (for instance ``"decode_ms"``).
        """
        robot = self._robot(robot)
        self._published.labels(robot).inc()
        for key, ms in timings.items():
            stage = key[:-3] if key.endswith("_ms") else key
            self._stages.labels(robot, stage).observe(float(ms) / 1000.0)

    def inflight(self, robot: str, delta: int) -> None:
        """Add ``delta`` (+1 when a detection is admitted, -1 when it ends) to the in-flight gauge."""
        self._inflight.labels(self._robot(robot)).inc(delta)

    def render(self) -> bytes:
        """The registry in the Prometheus text format (serve it with :data:`CONTENT_TYPE`)."""
        return generate_latest(self.registry)
