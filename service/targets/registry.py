"""The running set of targets: the current detector, its enrolled profiles, and their JSON views."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from service.core.detector import Detector
from service.core.loading import targets_dir
from service.core.models import (
    ClassifierModel,
    save_model,
)
from service.recent import RecentFrames
from service.targets.enrolment import (
    DEFAULT_THRESHOLD,
    EnrolmentError,
    EnrolmentResult,
    Example,
    check_name,
    enrol,
)
from service.targets.negatives import (
    GENERIC_NEGATIVES_FILE,
    GENERIC_PARTS_FILE,
    GenericNegatives,
    load_generic_negatives,
    shipped_generic_negatives,
)
from service.targets.references import FrameRef, enrol_by_reference

log = logging.getLogger(__name__)

def profile_summary(model: ClassifierModel) -> dict[str, Any]:
    """What a listing shows of a profile: counts and date, from its provenance."""
    counts = model.provenance.get("counts") or {}
    negatives = counts.get("negatives")
    if not isinstance(negatives, dict):
        negatives = {}
    return {
        "n_positives": counts.get("positives"),
        "negatives": {k: int(v) for k, v in negatives.items() if isinstance(v, int)},
        "date": model.provenance.get("date"),
    }


def target_info(model: ClassifierModel, fixed: bool) -> dict[str, Any]:
    """The JSON description of a loaded target (``GET /v1/targets`` entries)."""
    return {
        "name": model.name,
        "threshold": model.threshold,
        "fuzziness": model.fuzziness,
        "fixed": fixed,
        **profile_summary(model),
        "provenance": model.provenance,
    }


def enrolment_to_dict(result: EnrolmentResult) -> dict[str, Any]:
    """The JSON answer to an enrolment (HTTP and Zenoh): ``{"target", "replaced", "warnings", "timings"}``."""
    return {
        "target": target_info(result.model, False),
        "replaced": result.replaced,
        "warnings": list(result.warnings),
        "timings": {k: round(v, 3) for k, v in result.timings.items()},
    }


# --------------------------------------------------------------------------------------------
# the running set
# --------------------------------------------------------------------------------------------


class FixedDetector:
    """A detector that never changes, where there is no registry (a front end in a test or a
    bench): what a front end reads of a :class:`TargetRegistry`, ``detector`` and ``recent``."""

    __slots__ = ("detector",)

    recent: RecentFrames | None = None

    def __init__(self, detector: Detector) -> None:
        self.detector = detector


class TargetRegistry:
    """The service's current detector and its enrolled targets (``<state>/targets/*.json``).

    The registry is the one holder of the current detector: the front ends and the HTTP
    routes read :attr:`detector` once per frame, so the frame after an enrolment or deletion
    is detected with the new target set while frames in flight finish with the old one.
    ``listeners`` are called with each new detector, after its profile file is written (or
    removed), under the registry's lock, so they see the detectors in order (the detection
    processes take the new targets this way).  Targets that did not come from ``targets/`` (a
    ``--target`` file, ``target-default.json``) are *fixed*: they cannot be replaced or
    deleted at run time (``conflict``).
    """

    def __init__(
        self,
        detector: Detector,
        state_dir: Path,
        *,
        generic: GenericNegatives | Sequence[GenericNegatives] | None = None,
        listeners: Sequence[Callable[[Detector], None]] = (),
        recent: RecentFrames | None = None,
    ) -> None:
        self._detector = detector
        self.recent = recent  # the recently detected frames, for enrolment by reference
        self.directory = targets_dir(Path(state_dir))
        self.generic = generic
        self._listeners = list(listeners)
        self._lock = threading.Lock()
        self.fixed = frozenset(n for n in detector.targets if not self.path(n).is_file())

    @classmethod
    def create(
        cls,
        detector: Detector,
        *,
        state_dir: Path,
        models_dir: str | Path | None = None,
        recent: RecentFrames | None = None,
    ) -> TargetRegistry:
        """A registry writing its profiles to ``state_dir/targets/``, with the generic negatives
        found for ``models_dir`` (:func:`shipped_generic_negatives`: those of the paper's method
        and of the parts one)."""
        folder = None if models_dir is None else Path(models_dir)
        generic = []
        for name in (GENERIC_NEGATIVES_FILE, GENERIC_PARTS_FILE):
            path = shipped_generic_negatives(folder, name=name)
            if path is not None:
                generic.append(load_generic_negatives(path, detector.config))
        return cls(detector, Path(state_dir), generic=generic or None, recent=recent)

    @property
    def detector(self) -> Detector:
        """The current detector (one reference, replaced, never mutated, on each change)."""
        return self._detector

    def add_listener(self, listener: Callable[[Detector], None]) -> None:
        with self._lock:
            self._listeners.append(listener)

    def path(self, name: str) -> Path:
        return self.directory / f"{name}.json"

    def profiles(self) -> list[tuple[ClassifierModel, bool]]:
        """``(model, fixed)`` for every loaded target, by name."""
        detector = self._detector
        return [(detector.targets[n], n in self.fixed) for n in sorted(detector.targets)]

    def get(self, name: str) -> ClassifierModel:
        model = self._detector.targets.get(name)
        if model is None:
            raise EnrolmentError(f"no target named {name!r}", code="not_found")
        return model

    def _publish(self, detector: Detector) -> None:
        self._detector = detector
        for listener in self._listeners:
            listener(detector)

    def enrol(
        self,
        name: str,
        examples: Sequence[Example],
        *,
        threshold: float = DEFAULT_THRESHOLD,
        command: str = "service.targets",
    ) -> EnrolmentResult:
        """Learn ``name``, write its profile, then publish the detector that includes it."""
        return self._learn(
            name,
            lambda detector: enrol(
                detector, name, examples, generic=self.generic, threshold=threshold, command=command
            ),
            f"{len(examples)} example(s)",
        )

    def enrol_references(
        self,
        name: str,
        refs: Sequence[FrameRef],
        *,
        threshold: float = DEFAULT_THRESHOLD,
        command: str = "service.targets",
    ) -> EnrolmentResult:
        """As :meth:`enrol`, from domains of recently detected frames (:func:`enrol_by_reference`)."""
        check_name(name)
        if self.recent is None:
            raise EnrolmentError(
                "enrolment by reference is off: the service keeps no recent frames (enrol_cache_frames=0); "
                "upload the frames instead",
                code="unknown_frame",
            )
        recent = self.recent
        return self._learn(
            name,
            lambda detector: enrol_by_reference(
                detector, name, refs, recent, generic=self.generic, threshold=threshold, command=command
            ),
            f"{len(refs)} reference(s)",
        )

    def _learn(self, name: str, train: Callable[[Detector], EnrolmentResult], what: str) -> EnrolmentResult:
        """Train under the lock, write the profile atomically, then publish the new detector; a
        failure anywhere before the swap leaves the old profile and detector in place."""
        check_name(name)
        with self._lock:
            self._check_not_fixed(name)
            result = train(self._detector)
            save_model(result.model, self.path(name))
            self._publish(result.detector)
        log.info(
            "target %s %s from %s in %.1f ms",
            name,
            "replaced" if result.replaced else "enrolled",
            what,
            result.timings["total_ms"],
            extra={"target": name},
        )
        return result

    def _check_not_fixed(self, name: str) -> None:
        if name in self.fixed:
            raise EnrolmentError(
                f"target {name!r} is loaded from a fixed model file, not enrolled; it cannot be replaced "
                "at run time",
                code="conflict",
            )

    def delete(self, name: str) -> None:
        """Remove ``name``'s profile file, then publish the detector without it."""
        check_name(name)
        with self._lock:
            if name in self.fixed:
                raise EnrolmentError(
                    f"target {name!r} is loaded from a fixed model file, not enrolled; restart without it",
                    code="conflict",
                )
            if name not in self._detector.targets:
                raise EnrolmentError(f"no target named {name!r}", code="not_found")
            remaining = {n: m for n, m in self._detector.targets.items() if n != name}
            detector = self._detector.with_targets(remaining)
            self.path(name).unlink(missing_ok=True)
            self._publish(detector)
        log.info("target %s deleted", name, extra={"target": name})

