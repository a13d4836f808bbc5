"""The detector: one frame in, every gated domain with its memberships out (paper Fig. 7).

Stages, each timed: back-projection, floor removal and 50 mm labelling in one compiled pass
(§2.1) -> size gating (§2.1) -> upper half, dilation and outline (§2.2, §5.2) -> P-type Fourier
descriptors (§2.2) -> shape FCM membership (§3.3) -> fuzzy colour histogram (§4.1) and target
FCM memberships (§5.2), one per loaded target, the latter only for domains judged human.

Targets
-------
A detector holds any number of named target colour models (``targets``); every human domain
of a frame with colour gets one fuzzy colour histogram and, from it, one eq 8 membership per
target (a 13-feature, 2-centre closed form: microseconds per target).  A detector is
immutable: :meth:`Detector.with_targets` builds a new one sharing the shape model and the
colour lookup table, so a service swaps one reference and a running detection never sees a
half-changed target set.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from .colour import build_membership_lut, fuzzy_colour_histogram
from .config import DetectorConfig
from .contour import outer_contour
from .features import domain_shape_features
from .frame import Frame, FrameError
from .gating import size_gate
from .labelling import DomainStats, Labelling, label_domains
from .models import (
    SHAPE_FORMAT,
    TARGET_FORMAT,
    ClassifierModel,
    ModelError,
    colour_feature_spec,
    load_model,
    shape_feature_spec,
)
from .results import Detection, Domain, TargetMatch

__all__ = ["Analysis", "Detector", "Segmentation", "colour_lut", "segment_frame"]

_LUTS: dict[float, np.ndarray] = {}
_LUT_LOCK = threading.Lock()


def colour_lut(m: float) -> np.ndarray:
    """The process-wide colour membership table for fuzziness ``m`` (built once, ~1 s, 13.6 MB)."""
    key = float(m)
    with _LUT_LOCK:
        lut = _LUTS.get(key)
        if lut is None:
            lut = build_membership_lut(m=key)
            lut.setflags(write=False)
            _LUTS[key] = lut
        return lut


@dataclass(frozen=True, eq=False)
class Segmentation:
    """A frame cut into domains (§2.1): the labelling (labels, heights, every domain's
    measurements) and the indices (into ``stats``) of the domains that pass the size gate,
    largest first.  The methods take such an index."""

    labelling: Labelling
    gated: np.ndarray

    @property
    def stats(self) -> DomainStats:
        return self.labelling.stats

    @property
    def height(self) -> np.ndarray:
        return self.labelling.height

    def box(self, index: int) -> tuple[int, int, int, int]:
        x0, y0, x1, y1 = (int(v) for v in self.stats.box[index])
        return x0, y0, x1, y1

    def domain_mask(self, index: int) -> np.ndarray:
        """Boolean mask of domain ``index`` inside its box."""
        return self.labelling.domain_mask(int(self.stats.domain[index]), self.box(index))

    def centroid_m(self, index: int) -> tuple[float, float, float]:
        """Mean camera-frame point of domain ``index``, metres (x right, y down, z forward)."""
        x, y, z = (self.stats.point_sum[index] / int(self.stats.pixel_count[index]) / 1000.0).tolist()
        return x, y, z

    def shape_features(
        self, index: int, mask: np.ndarray, config: DetectorConfig
    ) -> tuple[np.ndarray, np.ndarray]:
        """Descriptors and outline (box coordinates) of domain ``index`` whose mask is ``mask``."""
        x0, y0, x1, y1 = self.box(index)
        return domain_shape_features(
            mask,
            self.height[y0 : y1 + 1, x0 : x1 + 1],
            float(self.stats.height_min[index]),
            float(self.stats.height_max[index]),
            config,
        )


def _stopwatch(timings: dict[str, float]) -> Callable[[str], None]:
    """``lap(stage)`` adds the milliseconds since the previous lap (or since now) to ``timings``."""
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[stage] = timings.get(stage, 0.0) + (now - clock) * 1000.0
        clock = now

    return lap


def segment_frame(
    frame: Frame, config: DetectorConfig, timings: dict[str, float] | None = None
) -> Segmentation:
    """Back-projection, floor removal, labelling (one compiled pass, §2.1) and size gating."""
    if not isinstance(frame, Frame):
        raise FrameError(f"expected a Frame, got {type(frame).__name__}")
    timings = timings if timings is not None else {}
    lap = _stopwatch(timings)
    labelling = label_domains(
        frame.depth,
        frame.intrinsics,
        frame.floor,
        max_distance_mm=config.neighbour_distance_mm,
        max_depth_mm=config.max_depth_mm,
        floor_tolerance_mm=config.floor_tolerance_mm,
    )
    if labelling.n_readings == 0:
        raise FrameError(
            f"depth has no reading between 1 and {config.max_depth_mm} mm (all zero or out of range): "
            "expected uint16 millimetres"
        )
    lap("labelling_ms")
    gated = size_gate(labelling.stats, config, frame.shape)
    lap("gating_ms")
    return Segmentation(labelling=labelling, gated=gated)


@dataclass(frozen=True, eq=False)
class Analysis:
    """A detection plus what enrolment needs: each domain's mask (inside its box, in
    ``detection.domains`` order) and its fuzzy colour histogram (``None`` without colour)."""

    detection: Detection
    masks: tuple[np.ndarray, ...]
    histograms: tuple[np.ndarray | None, ...]


def _check_target(name: str, model: ClassifierModel, config: DetectorConfig) -> None:
    if model.format != TARGET_FORMAT:
        raise ModelError(f"target model {name!r} has format {model.format!r}, not {TARGET_FORMAT!r}")
    model.check_feature_spec(colour_feature_spec(config))


class Detector:
    """The paper's pipeline with a trained shape model and any number of named target models.

    Build it once (it checks the models against the configuration and, when there are targets,
    gets the colour lookup table) and call ``detect`` for every frame; it holds no per-frame
    state, so one instance may serve several threads.  ``target_model`` (a single model,
    registered under its own name) is kept for callers of the one-target API; ``targets`` maps
    names to models and is read-only.
    """

    def __init__(
        self,
        shape_model: ClassifierModel,
        target_model: ClassifierModel | None = None,
        *,
        targets: Mapping[str, ClassifierModel] | None = None,
        config: DetectorConfig | None = None,
    ) -> None:
        self.config = config if config is not None else DetectorConfig()
        if shape_model.format != SHAPE_FORMAT:
            raise ModelError(
                f"shape model {shape_model.name!r} has format {shape_model.format!r}, not {SHAPE_FORMAT!r}"
            )
        shape_model.check_feature_spec(shape_feature_spec(self.config))
        chosen: dict[str, ClassifierModel] = {}
        if target_model is not None:
            chosen[target_model.name] = target_model
        for name, model in (targets or {}).items():
            if name in chosen:
                raise ModelError(f"two target models are named {name!r}")
            chosen[name] = model
        for name, model in chosen.items():
            _check_target(name, model, self.config)
        self.shape_model = shape_model
        self.targets: Mapping[str, ClassifierModel] = MappingProxyType(chosen)
        self._colour_lut = colour_lut(self.config.colour_fuzziness) if chosen else None

    @classmethod
    def from_files(
        cls,
        shape_path: str | Path,
        target_path: str | Path | None = None,
        *,
        config: DetectorConfig | None = None,
    ) -> Detector:
        shape = load_model(shape_path, expected_format=SHAPE_FORMAT)
        target = None if target_path is None else load_model(target_path, expected_format=TARGET_FORMAT)
        return cls(shape, target, config=config)

    def with_targets(self, targets: Mapping[str, ClassifierModel]) -> Detector:
        """A new detector with the same shape model and configuration and exactly ``targets``."""
        return Detector(self.shape_model, targets=targets, config=self.config)

    @property
    def target_model(self) -> ClassifierModel | None:
        """The target model when exactly one is loaded, else ``None`` (the one-target API)."""
        if len(self.targets) == 1:
            return next(iter(self.targets.values()))
        return None

    @property
    def human_threshold(self) -> float:
        return self.shape_model.threshold

    @property
    def colour_lut(self) -> np.ndarray:
        """The colour membership table (built on first use when there are no targets)."""
        if self._colour_lut is None:
            self._colour_lut = colour_lut(self.config.colour_fuzziness)
        return self._colour_lut

    def colour_histogram(self, pixels: np.ndarray) -> np.ndarray:
        """The fuzzy colour histogram (§4.1) of ``(n, 3)`` uint8 RGB pixels, as detection computes it."""
        return fuzzy_colour_histogram(pixels, m=self.config.colour_fuzziness, lut=self.colour_lut)

    def detect(self, frame: Frame) -> Detection:
        """Segment ``frame`` and classify every gated domain."""
        return self._run(frame, analyse=False).detection

    def analyse(self, frame: Frame) -> Analysis:
        """``detect`` plus every gated domain's mask and colour histogram (for enrolment)."""
        return self._run(frame, analyse=True)

    def detect_kept(self, frame: Frame) -> Analysis:
        """``detect`` plus what it computed anyway: every gated domain's mask and the histograms
        of the human domains when targets are loaded and the frame has colour (``None``
        elsewhere).  Unlike :meth:`analyse` it does no extra work; the service caches its
        output for enrolment by reference (:mod:`service.recent`)."""
        return self._run(frame, analyse=False, keep=True)

    def _run(self, frame: Frame, *, analyse: bool, keep: bool = False) -> Analysis:
        config = self.config
        timings: dict[str, float] = {}
        seg = segment_frame(frame, config, timings)
        lap = _stopwatch(timings)

        indices = [int(i) for i in seg.gated]
        boxes = [seg.box(i) for i in indices]
        masks = [seg.domain_mask(i) for i in indices]
        features = [seg.shape_features(i, mask, config)[0] for i, mask in zip(indices, masks, strict=True)]
        lap("descriptors_ms")
        human = self.shape_model.membership(np.asarray(features)) if features else np.zeros(0)
        is_human = human >= self.shape_model.threshold
        lap("shape_fcm_ms")

        # One histogram per human domain (every domain when analysing), then one eq 8
        # membership per target from it.
        histograms: list[np.ndarray | None] = [None] * len(indices)
        if frame.color is not None and (analyse or (self.targets and is_human.any())):
            for i in range(len(indices)) if analyse else np.flatnonzero(is_human):
                x0, y0, x1, y1 = boxes[i]
                histograms[i] = self.colour_histogram(frame.color[y0 : y1 + 1, x0 : x1 + 1][masks[i]])
        matches: list[dict[str, TargetMatch]] = [{} for _ in indices]
        scored = [i for i in range(len(indices)) if is_human[i] and histograms[i] is not None]
        if scored and self.targets:
            stacked = np.asarray([histograms[i] for i in scored])
            for name, model in self.targets.items():
                for i, value in zip(scored, model.membership(stacked), strict=True):
                    matches[i][name] = TargetMatch(float(value), bool(value >= model.threshold))
        lap("colour_ms")

        domains = []
        for i, index in enumerate(indices):
            x0, y0, x1, y1 = boxes[i]
            best = max(matches[i], key=lambda n: matches[i][n].membership) if matches[i] else None
            domains.append(
                Domain(
                    id=i,
                    box=boxes[i],
                    contour=outer_contour(masks[i], simplify=True) + np.array([x0, y0], dtype=np.int32),
                    centroid_m=seg.centroid_m(index),
                    height_m=float(seg.stats.height_m[index]),
                    width_m=float(seg.stats.width_m[index]),
                    pixel_count=int(seg.stats.pixel_count[index]),
                    human=float(human[i]),
                    is_human=bool(is_human[i]),
                    target=None if best is None else matches[i][best].membership,
                    is_target=None if best is None else matches[i][best].is_target,
                    target_name=best,
                    targets=MappingProxyType(matches[i]),
                )
            )
        lap("results_ms")
        timings["total_ms"] = sum(timings.values())
        detection = Detection(
            domains=tuple(domains),
            timings=timings,
            frame_id=frame.frame_id,
            shape=frame.shape,
            n_domains=seg.labelling.n_domains,
        )
        kept = analyse or keep
        return Analysis(detection, tuple(masks) if kept else (), tuple(histograms) if kept else ())
