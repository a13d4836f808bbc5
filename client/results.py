"""Typed results, parsed from the service's JSON (no pydantic).

A detection is ``{"frame_id", "floor": {"plane", "source"}, "domains": [...], "timings": {...}}``
(``detection_to_dict`` in the service), or the error payload ``{"error": {"code", "message"},
"frame_id"}``.  An enrolment is ``{"target": {...}, "replaced", "warnings", "timings"}`` and a
target ``{"name", "threshold", "fuzziness", "fixed", "n_positives", "negatives", "date",
"provenance"}`` (``enrolment_to_dict`` and ``target_info`` in ``service.targets``).  Unknown keys
are ignored, so a newer service can add fields without breaking older robots.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import DetectError, ServiceError, service_error

__all__ = [
    "DetectionResult",
    "DomainResult",
    "EnrolmentResult",
    "FloorResult",
    "TargetInfo",
    "parse_enrolment",
    "parse_result",
    "parse_target",
    "parse_targets",
]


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
    ``target_parts`` maps each target to ``{part: (membership, matched)}`` for the body parts
    (``"upper"``, ``"lower"``) of targets of the parts method (empty for the paper's method and
    from older services).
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
    target_parts: Mapping[str, Mapping[str, tuple[float, bool]]] = field(default_factory=dict)


@dataclass(frozen=True)
class FloorResult:
    """The floor a detection removed: ``plane`` ``(a, b, c, d)`` in the camera frame, metres, unit
    normal up (``d`` = the camera's height above it) or None, and ``source``: ``"given"``,
    ``"refined"`` (the given one fitted in the frame), ``"fitted"`` (found in the frame) or
    ``"none"`` (nothing removed)."""

    plane: tuple[float, float, float, float] | None
    source: str


def _floor(value: Any) -> FloorResult | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise DetectError(f"result: 'floor' is a {type(value).__name__}, expected an object")
    try:
        plane = value.get("plane")
        a, b, c, d = (float(v) for v in plane) if plane is not None else (0.0, 0.0, 0.0, 0.0)
        return FloorResult(None if plane is None else (a, b, c, d), str(value["source"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise DetectError(f"result: 'floor' is malformed ({exc!r})") from None


@dataclass(frozen=True, eq=False)
class DetectionResult:
    """The service's answer for one frame.

    ``floor`` is the floor the service removed (None in an error payload, or from a service that
    does not say);  ``error`` is None for a detection; for an error payload received while streaming it holds
    the :class:`~client.errors.ServiceError` and ``domains`` is empty (request/reply calls raise
    it instead).  ``latency_ms`` is measured by the client, from just before the frame was
    sent to the arrival of its result (None when unknown).  ``raw`` is the JSON object as
    received.
    """

    frame_id: str
    domains: tuple[DomainResult, ...] = ()
    timings: Mapping[str, float] = field(default_factory=dict)
    error: ServiceError | None = None
    floor: FloorResult | None = None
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
            target_parts={
                str(name): {
                    str(part): (float(p["membership"]), bool(p["matched"]))
                    for part, p in (match.get("parts") or {}).items()
                }
                for name, match in targets.items()
                if match.get("parts")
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
        floor=_floor(value.get("floor")),
        latency_ms=latency_ms,
        raw=value,
    )


# --------------------------------------------------------------------------------------------
# targets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TargetInfo:
    """A target person the service searches for.

    ``threshold`` is the membership at or above which a human domain is this target;
    ``fixed`` targets come from a model file given at start-up and cannot be replaced or
    deleted at run time.  ``n_positives`` and ``negatives`` (counts by source: ``given``,
    ``same_frame_humans``, ``generic``) say what it was learned from, ``date`` when (UTC);
    ``provenance`` is the profile's whole record (its ``examples``: frame id, how the domain was
    chosen, pixel counts).
    """

    name: str
    threshold: float
    fuzziness: float
    fixed: bool = False
    n_positives: int | None = None
    negatives: Mapping[str, int] = field(default_factory=dict)
    date: str | None = None
    provenance: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class EnrolmentResult:
    """The service's answer to an enrolment: the target as trained and what happened.

    ``replaced`` is True when a target of that name existed (the new profile replaced it);
    ``warnings`` name examples that look doubtful (a domain not judged human, positives scoring
    below the threshold); ``timings`` are the service's milliseconds (``examples_ms``,
    ``training_ms``, ``total_ms``); ``latency_ms`` is measured by the client.
    """

    target: TargetInfo
    replaced: bool
    warnings: tuple[str, ...] = ()
    timings: Mapping[str, float] = field(default_factory=dict)
    latency_ms: float | None = None
    raw: Mapping[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.target.name


def parse_target(value: Any) -> TargetInfo:
    """A :class:`TargetInfo` from its JSON object; :class:`DetectError` when malformed."""
    if not isinstance(value, Mapping):
        raise DetectError(f"target: expected a JSON object, got {type(value).__name__}")
    try:
        n_positives = value.get("n_positives")
        negatives = value.get("negatives") or {}
        date = value.get("date")
        provenance = value.get("provenance") or {}
        if not isinstance(negatives, Mapping) or not isinstance(provenance, Mapping):
            raise TypeError("'negatives' and 'provenance' must be objects")
        return TargetInfo(
            name=str(value["name"]),
            threshold=float(value["threshold"]),
            fuzziness=float(value["fuzziness"]),
            fixed=bool(value.get("fixed", False)),
            n_positives=None if n_positives is None else int(n_positives),
            negatives={str(k): int(v) for k, v in negatives.items()},
            date=None if date is None else str(date),
            provenance=provenance,
        )
    except KeyError as exc:
        raise DetectError(f"target: no field {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise DetectError(f"target: malformed ({exc})") from None


def parse_targets(value: Any) -> list[TargetInfo]:
    """The targets of ``GET /v1/targets`` (``{"targets": [...]}``), in the service's order."""
    targets = value.get("targets") if isinstance(value, Mapping) else None
    if not isinstance(targets, list):
        raise DetectError('targets: expected {"targets": [...]}')
    return [parse_target(t) for t in targets]


def parse_enrolment(value: Any, *, latency_ms: float | None = None) -> EnrolmentResult:
    """An :class:`EnrolmentResult` from the enrolment JSON.

    Raises
    ------
    ServiceError
        For an error payload (``status`` is not known here).
    DetectError
        If the object is neither an enrolment nor an error payload.
    """
    if not isinstance(value, Mapping):
        raise DetectError(f"enrolment: expected a JSON object, got {type(value).__name__}")
    error = value.get("error")
    if isinstance(error, Mapping):
        raise service_error(str(error.get("code", "unknown")), str(error.get("message", "")))
    if "target" not in value:
        raise DetectError("enrolment: expected a 'target' object or an 'error' object")
    try:
        warnings = value.get("warnings") or []
        timings = value.get("timings") or {}
        if not isinstance(warnings, list) or not isinstance(timings, Mapping):
            raise TypeError("'warnings' must be a list and 'timings' an object")
        return EnrolmentResult(
            target=parse_target(value["target"]),
            replaced=bool(value.get("replaced", False)),
            warnings=tuple(str(w) for w in warnings),
            timings={str(k): float(v) for k, v in timings.items()},
            latency_ms=latency_ms,
            raw=value,
        )
    except (TypeError, ValueError) as exc:
        raise DetectError(f"enrolment: malformed ({exc})") from None
