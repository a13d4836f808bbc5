"""Typed detection results, parsed from the service's JSON (no pydantic).

The JSON is ``{"frame_id", "domains": [...], "timings": {...}}`` (``detection_to_dict`` in the
service), or the error payload ``{"error": {"code", "message"}, "frame_id"}``.  Unknown keys are
ignored, so a newer service can add fields without breaking older robots.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import DetectError, ServiceError, service_error

__all__ = ["DetectionResult", "DomainResult", "parse_result"]


@dataclass(frozen=True, eq=False)
class DomainResult:
    """One gated domain of a frame.

    ``bbox`` is ``(x0, y0, x1, y1)`` inclusive pixels; ``contour`` int32 ``(K, 2)`` of ``[x, y]``
    pixels (x right, y down); ``centroid_m`` the mean camera-frame point (x right, y down,
    z forward) in metres.  ``human`` is the membership to the human cluster (0..1);
    ``target`` the membership to the target person's clothes, None when the frame had no colour,
    no target model is loaded or the domain is not human.  With several targets loaded,
    ``targets`` maps each target's name to ``(membership, is_target)`` and ``target`` /
    ``is_target`` / ``target_name`` repeat the best match (absent from older services).
    """

    id: int
    bbox: tuple[int, int, int, int]
    contour: np.ndarray
    centroid_m: tuple[float, float, float]
    height_m: float
    width_m: float
    pixel_count: int
    human: float
    is_human: bool
    target: float | None = None
    is_target: bool | None = None
    target_name: str | None = None
    targets: Mapping[str, tuple[float, bool]] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class DetectionResult:
    """The service's answer for one frame.

    ``error`` is None for a detection; for an error payload received while streaming it holds
    the :class:`~client.errors.ServiceError` and ``domains`` is empty (request/reply calls raise
    it instead).  ``latency_ms`` is measured by the client, from just before the frame was
    sent to the arrival of its result (None when unknown).  ``raw`` is the JSON object as
    received.
    """

    frame_id: str
    domains: tuple[DomainResult, ...] = ()
    timings: Mapping[str, float] = field(default_factory=dict)
    error: ServiceError | None = None
    latency_ms: float | None = None
    raw: Mapping[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def humans(self) -> tuple[DomainResult, ...]:
        """Domains judged human."""
        return tuple(d for d in self.domains if d.is_human)

    @property
    def targets(self) -> tuple[DomainResult, ...]:
        """Domains judged to be the target person."""
        return tuple(d for d in self.domains if d.is_target)

    def raise_for_error(self) -> DetectionResult:
        """Raise the error of an error result; return ``self`` otherwise."""
        if self.error is not None:
            raise self.error
        return self

    def __len__(self) -> int:
        return len(self.domains)


def _domain(value: Any, index: int) -> DomainResult:
    if not isinstance(value, Mapping):
        raise DetectError(f"result: domains[{index}] is a {type(value).__name__}, expected an object")
    try:
        contour = np.asarray(value.get("contour") or [], dtype=np.int32).reshape(-1, 2)
        target = value.get("target")
        is_target = value.get("is_target")
        targets = value.get("targets") or {}
        target_name = value.get("target_name")
        x0, y0, x1, y1 = (int(v) for v in value["bbox"])
        cx, cy, cz = (float(v) for v in value["centroid_m"])
        return DomainResult(
            id=int(value["id"]),
            bbox=(x0, y0, x1, y1),
            contour=contour,
            centroid_m=(cx, cy, cz),
            height_m=float(value["height_m"]),
            width_m=float(value["width_m"]),
            pixel_count=int(value["pixel_count"]),
            human=float(value["human"]),
            is_human=bool(value["is_human"]),
            target=None if target is None else float(target),
            is_target=None if is_target is None else bool(is_target),
            target_name=None if target_name is None else str(target_name),
            targets={
                str(name): (float(match["membership"]), bool(match["is_target"]))
                for name, match in targets.items()
            },
        )
    except KeyError as exc:
        raise DetectError(f"result: domains[{index}] has no field {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise DetectError(f"result: domains[{index}] is malformed ({exc})") from None


def parse_result(
    value: Mapping[str, Any], *, latency_ms: float | None = None, status: int | None = None
) -> DetectionResult:
    """A :class:`DetectionResult` from the decoded JSON (a result or an error payload).

    Error payloads give a result whose ``error`` is set (see ``raise_for_error``); ``status`` is
    the HTTP status to record in it, when there was one.

    Raises
    ------
    DetectError
        If the object is neither a result nor an error payload.
    """
    if not isinstance(value, Mapping):
        raise DetectError(f"result: expected a JSON object, got {type(value).__name__}")
    frame_id = value.get("frame_id")
    error = value.get("error")
    if isinstance(error, Mapping):
        err = service_error(
            str(error.get("code", "unknown")),
            str(error.get("message", "")),
            status=status,
            frame_id=None if frame_id is None else str(frame_id),
        )
        return DetectionResult(
            frame_id="" if frame_id is None else str(frame_id), error=err, latency_ms=latency_ms, raw=value
        )
    domains = value.get("domains")
    if not isinstance(domains, list):
        raise DetectError("result: expected a 'domains' list or an 'error' object")
    timings = value.get("timings") or {}
    if not isinstance(timings, Mapping):
        raise DetectError(f"result: 'timings' is a {type(timings).__name__}, expected an object")
    return DetectionResult(
        frame_id="" if frame_id is None else str(frame_id),
        domains=tuple(_domain(d, i) for i, d in enumerate(domains)),
        timings={str(k): float(v) for k, v in timings.items()},
        latency_ms=latency_ms,
        raw=value,
    )
