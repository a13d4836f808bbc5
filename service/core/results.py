"""The result types shared by the detector, the service, the CLI and the client.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §5.2: what each domain reports (membership, eq 8;
       contour).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

from . import _results
from .kernels import require_kernel

__all__ = [
    "Detection",
    "Domain",
    "FloorUsed",
    "PartMatch",
    "TargetMatch",
    "detection_to_dict",
    "detection_to_json",
]

_KERNEL_VERSION = 1
require_kernel(_results, _KERNEL_VERSION)


class FloorUsed(NamedTuple):
    """The floor a detection removed (§2.1): ``plane`` ``(a, b, c, d)`` in the camera frame,
    metres, unit normal up (``d`` is the camera's height above it), or ``None``; ``source`` says
    where it came from: ``"given"`` (with the frame, used as it is), ``"refined"`` (the given one,
    fitted in the frame near itself), ``"fitted"`` (found in the frame, none given) or ``"none"``
    (none given and none visible: nothing removed, heights along the camera's -y)."""

    plane: tuple[float, float, float, float] | None
    source: str


class PartMatch(NamedTuple):
    """One body part's verdict: its membership to the target's clothes of that part and whether
    it reaches the target's threshold."""

    membership: float
    matched: bool


_NO_PARTS: Mapping[str, PartMatch] = MappingProxyType({})


class TargetMatch(NamedTuple):
    """One target's verdict on one domain: eq 8 membership to its clothes and the decision;
    ``parts`` maps each body part (``"upper"``, ``"lower"``) to its :class:`PartMatch` for a
    target of the ``parts`` method, and is empty for one of the paper's method."""

    membership: float
    is_target: bool
    parts: Mapping[str, PartMatch] = _NO_PARTS


@dataclass(frozen=True, eq=False)
class Domain:
    """One gated domain of a frame and its memberships.

    ``box`` is ``[x0, y0, x1, y1]`` inclusive pixels; ``contour`` int32 ``(K, 2)`` ``[x, y]`` is
    the domain's outer boundary; ``centroid_m`` the mean camera-frame point (x right, y down,
    z forward) in metres; ``height_m``/``width_m`` the extents used by the size gate.
    ``targets`` maps each loaded target's name to its :class:`TargetMatch`; it is empty unless
    the frame has colour, a target is loaded and the domain is judged human.  ``target``,
    ``is_target`` and ``target_name`` repeat the best-matching target (largest membership) and
    are ``None`` when ``targets`` is empty.
    """

    id: int
    box: tuple[int, int, int, int]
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
    targets: Mapping[str, TargetMatch] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Detection:
    """All gated domains of one frame, the floor removed (``floor``, ``None`` for a detection
    made without the detector, e.g. in tests) and the time each stage took (ms, with
    ``total_ms``)."""

    domains: tuple[Domain, ...]
    timings: dict[str, float]
    frame_id: str = ""
    shape: tuple[int, int] = (0, 0)
    n_domains: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    floor: FloorUsed | None = None

    def __len__(self) -> int:
        return len(self.domains)

    @property
    def humans(self) -> tuple[Domain, ...]:
        return tuple(d for d in self.domains if d.is_human)


def _domain_to_dict(domain: Domain) -> dict[str, Any]:
    return {**_domain_fields(domain), "contour": domain.contour.astype(int).tolist()}


def _domain_fields(domain: Domain) -> dict[str, Any]:
    """Every field of a domain's JSON form but its contour (which comes last)."""
    return {
        "id": domain.id,
        "bbox": [int(v) for v in domain.box],
        "centroid_m": [round(float(v), 4) for v in domain.centroid_m],
        "height_m": round(float(domain.height_m), 4),
        "width_m": round(float(domain.width_m), 4),
        "pixel_count": int(domain.pixel_count),
        "human": round(float(domain.human), 6),
        "is_human": bool(domain.is_human),
        "target": None if domain.target is None else round(float(domain.target), 6),
        "is_target": None if domain.is_target is None else bool(domain.is_target),
        "target_name": domain.target_name,
        "targets": {name: _match_dict(match) for name, match in domain.targets.items()},
    }


def _match_dict(match: TargetMatch) -> dict[str, Any]:
    return {
        "membership": round(float(match.membership), 6),
        "is_target": bool(match.is_target),
        "parts": {
            part: {"membership": round(float(p.membership), 6), "matched": bool(p.matched)}
            for part, p in match.parts.items()
        },
    }


def detection_to_dict(detection: Detection) -> dict[str, Any]:
    """The JSON form: ``{"frame_id", "floor": {"plane", "source"}, "domains": [...], "timings":
    {..., "total_ms"}}`` (``floor`` only when the detection has one, see :class:`FloorUsed`;
    ``plane`` is ``[a, b, c, d]`` rounded to 6 decimals, or null).

    Each domain carries ``target``/``is_target``/``target_name`` (the best-matching target, or
    null) and ``targets``: ``{name: {"membership", "is_target", "parts"}}`` for every loaded
    target, ``{}`` when the domain was not scored (no colour in the frame, not judged human, no
    target); ``parts`` is ``{"upper": {"membership", "matched"}, "lower": {...}}`` for a target
    of the ``parts`` method and ``{}`` for one of the paper's.
    """
    out: dict[str, Any] = {"frame_id": detection.frame_id}
    if detection.floor is not None:
        out["floor"] = _floor_dict(detection.floor)
    out["domains"] = [_domain_to_dict(d) for d in detection.domains]
    out["timings"] = {k: round(float(v), 4) for k, v in detection.timings.items()}
    return out


def _floor_dict(floor: FloorUsed) -> dict[str, Any]:
    plane = None if floor.plane is None else [round(float(v), 6) for v in floor.plane]
    return {"plane": plane, "source": floor.source}


def _json(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def _points_json(points: np.ndarray) -> str:
    """``[[x,y],...]`` of an int ``(K, 2)`` array (as ``astype(int)``), written by a kernel."""
    return _results.points_json(np.ascontiguousarray(np.asarray(points).astype(np.int64).reshape(-1, 2)))


def detection_to_json(detection: Detection) -> bytes:
    """:func:`detection_to_dict` as compact UTF-8 JSON (what the service sends), the same text
    as ``client.wire.encode_result`` of it, but each domain's ``contour`` formatted straight
    from its array.

    Through nested lists and ``json.dumps`` the contours were most of the cost: 2.0-2.6 ms for
    office1's 9 domains (4000 contour points, 40 kB), of which 0.5 ms were garbage collections
    set off by the 8000 small lists; one ``%`` format per contour took that to 0.8 ms, and the
    compiled writer of ``_results.pyx`` to ~0.15 ms (``tests/test_results.py`` checks the text
    is the same).
    """
    domains = ",".join(
        _json(_domain_fields(d))[:-1] + ',"contour":' + _points_json(d.contour) + "}"
        for d in detection.domains
    )
    timings = _json({k: round(float(v), 4) for k, v in detection.timings.items()})
    text = '{"frame_id":' + _json(detection.frame_id)
    if detection.floor is not None:
        text += ',"floor":' + _json(_floor_dict(detection.floor))
    text += ',"domains":[' + domains + "]"
    return (text + ',"timings":' + timings + "}").encode("utf-8")
