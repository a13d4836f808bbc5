"""Enrolment by reference: learn a target from domains of frames the service detected recently."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from service.core.detector import Detector
from service.recent import CachedDomain, CachedFrame, RecentFrames
from service.targets.enrolment import (
    DEFAULT_THRESHOLD,
    MAX_EXAMPLES,
    CollectedExamples,
    EnrolmentError,
    EnrolmentResult,
    Method,
    Role,
    Update,
    check_method,
    check_name,
    train_collected,
)
from service.targets.negatives import GenericNegatives

REFERENCE_KEYS = frozenset({"robot", "frame_id", "domain_id"})
BODY_KEYS = frozenset({"examples", "negatives", "threshold"})


@dataclass(frozen=True)
class FrameRef:
    """A domain of a frame the service detected recently: ``robot`` (``"http"`` for HTTP
    detections), the frame's ``frame_id`` and the ``domain_id`` its result reported."""

    robot: str
    frame_id: str
    domain_id: int
    role: Role = "positive"


def parse_references(data: Any) -> tuple[list[FrameRef], float | None]:
    """The JSON enrolment by reference, ``{"examples": [{"robot", "frame_id", "domain_id"}, ...],
    "negatives": [...] (optional), "threshold": t (optional)}``, as references (positives first)
    and the threshold; :class:`EnrolmentError` ``bad_request`` when malformed."""

    def bad(message: str) -> EnrolmentError:
        return EnrolmentError(f"enrolment by reference: {message}", code="bad_request")

    if not isinstance(data, dict):
        raise bad('expected a JSON object {"examples": [{"robot", "frame_id", "domain_id"}, ...]}')
    unknown = sorted(set(data) - BODY_KEYS)
    if unknown:
        raise bad(f"unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(BODY_KEYS))}")
    threshold = data.get("threshold")
    if threshold is not None and (isinstance(threshold, bool) or not isinstance(threshold, (int, float))):
        raise bad(f"threshold must be a number in [0, 1] or null, got {threshold!r}")
    refs: list[FrameRef] = []
    for key, role in (("examples", "positive"), ("negatives", "negative")):
        entries = data.get(key, [] if key == "negatives" else None)
        if entries is None and key == "negatives":
            entries = []
        if not isinstance(entries, list) or (role == "positive" and not entries):
            raise bad(
                f"{key!r} must be a list of {{robot, frame_id, domain_id}}"
                + (" with at least one entry" if role == "positive" else "")
            )
        for i, entry in enumerate(entries):
            what = f"{key}[{i}]"
            if not isinstance(entry, dict) or set(entry) != REFERENCE_KEYS:
                raise bad(f"{what}: expected exactly the keys robot, frame_id and domain_id, got {entry!r}")
            robot, frame_id, domain_id = entry["robot"], entry["frame_id"], entry["domain_id"]
            if not (isinstance(robot, str) and robot and isinstance(frame_id, str) and frame_id):
                raise bad(f"{what}: robot and frame_id must be non-empty strings")
            if isinstance(domain_id, bool) or not isinstance(domain_id, int):
                raise bad(f"{what}: domain_id must be an integer, got {domain_id!r}")
            refs.append(FrameRef(robot, frame_id, domain_id, role))  # type: ignore[arg-type]
    if len(refs) > MAX_EXAMPLES:
        raise bad(f"{len(refs)} examples is more than the limit of {MAX_EXAMPLES}")
    seen: dict[tuple[str, str, int], str] = {}
    for ref in refs:
        key3 = (ref.robot, ref.frame_id, ref.domain_id)
        if seen.get(key3, ref.role) != ref.role:
            raise bad(
                f"domain {ref.domain_id} of {ref.robot}/{ref.frame_id} is both a positive and a negative"
            )
        seen[key3] = ref.role
    return refs, None if threshold is None else float(threshold)


def parse_reference_body(body: bytes) -> tuple[list[FrameRef], float]:
    """An enrolment by reference as HTTP and Zenoh receive it (JSON bytes, see
    :func:`parse_references`): its references and threshold (:data:`DEFAULT_THRESHOLD` when not
    given); :class:`EnrolmentError` ``bad_request`` when the bytes are not JSON or malformed."""
    try:
        data = json.loads(body)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise EnrolmentError(
            f"enrolment by reference: the body is not JSON ({exc})", code="bad_request"
        ) from None
    refs, threshold = parse_references(data)
    return refs, DEFAULT_THRESHOLD if threshold is None else threshold


def cached_histogram(detector: Detector, domain: CachedDomain) -> np.ndarray:
    if domain.histogram is not None:
        return domain.histogram
    if domain.crop is None or domain.mask is None:
        raise EnrolmentError("the frame was kept without the colours of the paper's method; detect it again")
    return detector.colour_histogram(domain.crop[domain.mask])


def cached_features(detector: Detector, domain: CachedDomain, method: Method) -> np.ndarray:
    """The referenced domain's features for ``method``, as detection computes them."""
    if method == "paper":
        return cached_histogram(detector, domain)
    if domain.part_features is not None:
        return domain.part_features
    if domain.crop is None or domain.part_labels is None:
        raise EnrolmentError("the frame was kept without the body parts of its people; detect it again")
    return detector.domain_part_features(domain.crop, domain.part_labels)


def enrol_by_reference(
    detector: Detector,
    name: str,
    refs: Sequence[FrameRef],
    recent: RecentFrames,
    *,
    generic: GenericNegatives | Sequence[GenericNegatives] | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    command: str = "service.targets.enrol_by_reference",
    update: Update = "single",
    balance: bool = True,
    method: Method | None = None,
) -> EnrolmentResult:
    """Learn ``name`` from domains of recently detected frames (``recent``), as :func:`enrol`
    does from uploaded examples: the referenced domain's histogram is the one detection took;
    without negatives, the other human domains of the positives' frames plus ``generic``.

    Errors (:class:`EnrolmentError`): ``unknown_frame`` for a frame not (or no longer) cached;
    ``bad_example`` for a frame kept without colour, a domain id the frame did not report, or
    a domain not judged human (only human domains' colours are kept).
    """
    check_name(name)
    method = check_method(detector, method)
    if not (isinstance(threshold, (int, float)) and 0.0 <= float(threshold) <= 1.0):
        raise EnrolmentError(f"threshold must lie in [0, 1], got {threshold!r}", code="bad_request")
    if not any(r.role == "positive" for r in refs):
        raise EnrolmentError("no positive example: give at least one")
    if len(refs) > MAX_EXAMPLES:
        raise EnrolmentError(f"{len(refs)} examples is more than the limit of {MAX_EXAMPLES}")
    start = time.perf_counter()
    collected = CollectedExamples([], [], [], [], [])
    counters = {"positive": 0, "negative": 0}
    frames: dict[tuple[str, str], CachedFrame] = {}
    for ref in refs:  # resolve every reference before using any (one snapshot of each frame)
        index = counters[ref.role]
        counters[ref.role] += 1
        what = f"{ref.role} example {index} ({ref.robot}/{ref.frame_id} domain {ref.domain_id})"
        entry = frames.get((ref.robot, ref.frame_id)) or recent.get(ref.robot, ref.frame_id)
        if entry is None:
            raise EnrolmentError(
                f"{what}: frame {ref.frame_id!r} of robot {ref.robot!r} is not among the recently detected "
                f"frames ({recent.describe()}): it was evicted, or never detected with that frame id; "
                "refer to a newer frame, or upload the frame with a mask",
                code="unknown_frame",
                index=index,
            )
        frames[(ref.robot, ref.frame_id)] = entry
        if not entry.has_colour:
            raise EnrolmentError(
                f"{what}: the frame was detected without a colour image; enrolment learns colours",
                index=index,
            )
        n = len(entry.domains)
        if not 0 <= ref.domain_id < n:
            raise EnrolmentError(
                f"{what}: domain {ref.domain_id} does not exist; the frame has {n} gated domains "
                + (f"(ids 0..{n - 1})" if n else "(none)"),
                index=index,
            )
        domain = entry.domains[ref.domain_id]
        if not domain.is_human:
            raise EnrolmentError(
                f"{what}: domain {ref.domain_id} is not judged human (membership {domain.human:.3f}); "
                "targets are searched among humans only, and only their colours are kept",
                index=index,
            )
        histogram = cached_features(detector, domain, method)
        (collected.positives if ref.role == "positive" else collected.given).append(histogram)
        collected.records.append(
            {
                "role": ref.role,
                "robot": ref.robot,
                "frame_id": ref.frame_id,
                "selected_by": "reference",
                "domain_id": ref.domain_id,
                "domain_pixels": domain.pixel_count,
                "human": round(domain.human, 4),
                "is_human": domain.is_human,
            }
        )
    if not collected.given:  # the other humans of the positives' frames, each once
        chosen = {(r.robot, r.frame_id, r.domain_id) for r in refs if r.role == "positive"}
        for (robot, frame_id), entry in frames.items():
            if not any(r.role == "positive" and (r.robot, r.frame_id) == (robot, frame_id) for r in refs):
                continue
            for i, domain in enumerate(entry.domains):
                if domain.is_human and (robot, frame_id, i) not in chosen:
                    collected.same_frame.append(cached_features(detector, domain, method))
    return train_collected(
        detector,
        name,
        collected,
        generic=generic,
        threshold=threshold,
        command=command,
        update=update,
        balance=balance,
        start=start,
        method=method,
    )

