"""What the running service holds: settings, metrics, the detector, the pool, the Zenoh front end."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from service.metrics import ServiceMetrics
from service.settings import Settings

from .bodies import BodyReads
from .pool import DetectionPool

if TYPE_CHECKING:
    from service.core.detector import Detector
    from service.targets import TargetRegistry

__all__ = ["ServiceState"]


@dataclass(eq=False)
class ServiceState:
    """Built by ``create_app``; the lifespan fills in ``targets``, ``pool`` and ``zenoh``.

    The current detector is the registry's (``targets.detector``, replaced, never mutated, each
    time a target is enrolled or deleted); a request reads it once and keeps that detector to
    the end.
    """

    settings: Settings
    metrics: ServiceMetrics = field(default_factory=ServiceMetrics)
    pool: DetectionPool | None = None
    bodies: BodyReads | None = None  # the request bodies being received
    zenoh: Any = None  # service.zenoh_front.ZenohFront when enabled and started
    targets: TargetRegistry | None = None  # the current detector and its targets, once loaded
    processes: Any = None  # service.processes.DetectionProcesses when detect_processes > 0
    ros2: Any = None  # service.ros2.Ros2Front when ROS 2 robots are configured
    live: Any = None  # service.live.LiveBoard: each robot's latest frame for the live view
    not_ready_reason: str = "models are loading"

    @property
    def detector(self) -> Detector | None:
        """The registry's current detector, or None before start-up and after shutdown."""
        targets = self.targets
        return None if targets is None else targets.detector

    def readiness(self) -> str | None:
        """None when ready, else why not."""
        if self.targets is None or self.pool is None:
            return self.not_ready_reason
        if self.settings.zenoh_enabled:
            if self.zenoh is None:
                return "Zenoh front end not started"
            if not self.zenoh.is_up:
                return "Zenoh session is down"
        return None
