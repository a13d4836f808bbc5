"""The detector: one frame in, every gated domain with its memberships out (paper Fig. 7).

Stages, each timed: back-projection, floor removal and 50 mm labelling in one compiled pass
(§2.1) -> size gating (§2.1) -> upper half, dilation and outline (§2.2, §5.2) -> P-type Fourier
descriptors (§2.2) -> shape FCM membership (§3.3) -> fuzzy colour histogram (§4.1) and target
FCM memberships (§5.2), one per loaded target, the latter only for domains judged human.

Targets
-------
A detector holds any number of named target colour models (``targets``); every human domain
of a frame with colour gets one fuzzy colour histogram and, from it, one eq 8 membership per
target (a 13-feature, 2-centre closed form: microseconds per target).  Targets of the
``parts`` method (``DetectorConfig.target_method``) are scored on the domain's body-part
features instead (:func:`~service.core.colour.part_features`: the histogram and mean L*a*b* of
the upper and the lower body, split by height above the floor, or by the domain's own extent
when there is no floor): one membership and one per part.  Each feature is computed only when
a loaded target needs it.  A detector is
immutable: :meth:`Detector.with_targets` builds a new one sharing the shape model and the
colour lookup table, so a service swaps one reference and a running detection never sees a
half-changed target set.

References
----------
.. [1] The paper, ``../shared/paper.md``: *Human Detection by Fourier descriptors and Fuzzy Color
       Histograms with Fuzzy c-means method*, §2.1 (segmentation), §2.2 (shape feature), §3.3 and
       §5.1 (FCM), §4.1 (colour feature), §5.2 (the two detectors), Fig. 7 (the pipeline).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from .candidates import person_candidates
from .colour import (
    build_membership_lut,
    build_part_table,
    domain_colour_histogram,
    fuzzy_colour_histogram,
    part_features,
    part_labels,
    pixels_part_features,
)
from .config import DetectorConfig
from .contour import ContourError, outer_contour
from .features import domain_shape_features, domains_shape_features
from .floor_fit import FloorFit, fit_floor
from .frame import FloorPlane, Frame, FrameError
from .gating import size_gate
from .labelling import DomainStats, Labelling, label_domains
from .models import (
    SHAPE_FORMAT,
    TARGET_FORMAT,
    ClassifierModel,
    ModelError,
    load_model,
    shape_feature_spec,
    target_feature_spec,
)
from .person_checks import person_checks
from .results import Detection, Domain, FloorUsed, PartMatch, TargetMatch

__all__ = [
    "PARTS_KIND",
    "Analysis",
    "Detector",
    "Segmentation",
    "choose_floor",
    "colour_lut",
    "part_table",
    "segment_frame",
]

PARTS_KIND = "fuzzy-colour-parts"

_LUTS: dict[float, np.ndarray] = {}
_PART_TABLES: dict[tuple[float, float], np.ndarray] = {}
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


def part_table(m: float, lab_weight: float) -> np.ndarray:
    """The process-wide body-part table (:func:`~service.core.colour.build_part_table`, from
    :func:`colour_lut`; ~0.1 s and 16.8 MB once the colour table exists)."""
    lut = colour_lut(m)
    key = (float(m), float(lab_weight))
    with _LUT_LOCK:
        table = _PART_TABLES.get(key)
        if table is None:
            table = build_part_table(lut.shape[0], key[0], lab_weight=key[1], lut=lut)
            table.setflags(write=False)
            _PART_TABLES[key] = table
        return table


@dataclass(frozen=True, eq=False)
class Segmentation:
    """A frame cut into domains (§2.1): the floor removed, the labelling (labels, heights, every
    domain's measurements) and the indices (into ``stats``) of the domains that pass the size
    gate and the person checks, largest first; ``set_aside`` maps the size-gated domains that
    failed a check to the reason.  The methods take such an index."""

    labelling: Labelling
    gated: np.ndarray
    floor: FloorFit
    set_aside: Mapping[int, str]  # size-gated domains that failed a person check, with the reason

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

    def part_labels(self, index: int, mask: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
        """:func:`~service.core.colour.part_labels` of domain ``index`` (``mask`` inside its box):
        heights as a fraction of the domain's top above the floor, or of its own extent when no
        floor was removed."""
        x0, y0, x1, y1 = self.box(index)
        height = self.height[y0 : y1 + 1, x0 : x1 + 1]
        top = float(self.stats.height_max[index])
        base = 0.0 if self.floor.plane is not None else float(self.stats.height_min[index])
        fraction = (height - base) / max(top - base, 1e-6)
        return part_labels(fraction, mask, bounds)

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


def _shape_features(seg: Segmentation, config: DetectorConfig) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The descriptors and masks of every gated domain of ``seg`` (``domains_shape_features``)."""
    stats = seg.stats
    return domains_shape_features(
        seg.labelling.labels,
        seg.height,
        [seg.box(int(i)) for i in seg.gated],
        stats.domain[seg.gated],
        stats.height_min[seg.gated],
        stats.height_max[seg.gated],
        config,
    )


def _without_empty_upper_halves(seg: Segmentation, config: DetectorConfig) -> Segmentation:
    """``seg`` with the gated domains that have no upper half set aside.

    A domain's upper half is empty only where its heights are too coarse to split at its
    mid-height (float32 heights far from the camera, under extreme intrinsics or floors): it has
    no shape to describe, so it is set aside as the person checks set domains aside, and the
    frame's other domains are detected as usual.
    """
    empty = {}
    for index in seg.gated.tolist():
        one = dataclasses.replace(seg, gated=np.array([index], dtype=seg.gated.dtype))
        try:
            _shape_features(one, config)
        except ContourError as exc:
            empty[int(index)] = f"no shape: {exc}"
    gated = seg.gated[~np.isin(seg.gated, list(empty))]
    return dataclasses.replace(seg, gated=gated, set_aside=MappingProxyType({**seg.set_aside, **empty}))


def _stopwatch(timings: dict[str, float]) -> Callable[[str], None]:
    """``lap(stage)`` adds the milliseconds since the previous lap (or since now) to ``timings``."""
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[stage] = timings.get(stage, 0.0) + (now - clock) * 1000.0
        clock = now

    return lap


def choose_floor(frame: Frame, config: DetectorConfig, prior: FloorPlane | None = None) -> FloorFit:
    """The floor to remove (§2.1): the frame's own, refined in the frame, or fitted in it.

    With ``config.fit_floor`` a floor that came with the frame is refined near it
    (``"refined"``, or ``"given"`` unchanged when nothing fits there); without one the floor is
    fitted, near ``prior`` first when there is one (a tracked plane of earlier frames), and
    ``"none"`` when no floor is visible.  Without ``config.fit_floor`` (the paper) the frame's
    floor is used as it is.
    """
    if not config.fit_floor:
        if frame.floor is None:
            return FloorFit(None, "none", 0, float("nan"), "no floor given, and fitting is off")
        return FloorFit(frame.floor, "given", 0, float("nan"), "the frame's floor, as given")
    if frame.floor is not None:
        return fit_floor(frame.depth, frame.intrinsics, prior=frame.floor, given=True)
    return fit_floor(frame.depth, frame.intrinsics, prior=prior)


def segment_frame(
    frame: Frame,
    config: DetectorConfig,
    timings: dict[str, float] | None = None,
    *,
    floor_prior: FloorPlane | None = None,
) -> Segmentation:
    """Floor, back-projection, floor removal and labelling (one compiled pass, §2.1), person
    candidates (``candidates.py``) and size gating."""
    if not isinstance(frame, Frame):
        raise FrameError(f"expected a Frame, got {type(frame).__name__}")
    timings = timings if timings is not None else {}
    lap = _stopwatch(timings)
    floor = choose_floor(frame, config, floor_prior)
    lap("floor_ms")
    labelling = label_domains(
        frame.depth,
        frame.intrinsics,
        floor.plane,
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
    labelling = person_candidates(labelling, frame.depth, frame.intrinsics, floor.plane, config)
    lap("candidates_ms")
    gated = size_gate(labelling.stats, config, labelling.reading_box)
    set_aside = person_checks(labelling, gated, frame.depth, frame.intrinsics, floor.plane, config)
    if set_aside:
        gated = gated[~np.isin(gated, list(set_aside))]
    lap("gating_ms")
    return Segmentation(labelling=labelling, gated=gated, floor=floor, set_aside=MappingProxyType(set_aside))


@dataclass(frozen=True, eq=False)
class Analysis:
    """A detection plus what enrolment needs: each domain's mask (inside its box, in
    ``detection.domains`` order), its fuzzy colour histogram and its body-part features
    (``None`` without colour, or where they were not computed) and its body-part labels
    (:meth:`Segmentation.part_labels`, kept for human domains by ``detect_kept``)."""

    detection: Detection
    masks: tuple[np.ndarray, ...]
    histograms: tuple[np.ndarray | None, ...]
    part_features: tuple[np.ndarray | None, ...] = ()
    part_labels: tuple[np.ndarray | None, ...] = ()
    target_method: str = "paper"  # what the detector's enrolments learn from (config.target_method)


def _check_target(name: str, model: ClassifierModel, config: DetectorConfig) -> None:
    if model.format != TARGET_FORMAT:
        raise ModelError(f"target model {name!r} has format {model.format!r}, not {TARGET_FORMAT!r}")
    model.check_feature_spec(target_feature_spec(str(model.feature.get("kind")), config))


def _is_parts(model: ClassifierModel) -> bool:
    return model.feature.get("kind") == PARTS_KIND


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
        self._part_table: np.ndarray | None = None
        if any(_is_parts(m) for m in chosen.values()):
            self._part_table = part_table(self.config.colour_fuzziness, self.config.target_lab_weight)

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

    @property
    def part_table(self) -> np.ndarray:
        """The body-part table (built on first use when no ``parts`` target is loaded)."""
        if self._part_table is None:
            self._part_table = part_table(self.config.colour_fuzziness, self.config.target_lab_weight)
        return self._part_table

    def domain_part_features(self, crop: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """The body-part features of a domain from its box's colour ``crop`` and part ``labels``
        (as :attr:`Analysis.part_labels` holds them), as detection computes them."""
        h, w = labels.shape
        return part_features(crop, (0, 0, w - 1, h - 1), labels, self.part_table)

    def pixels_part_features(self, pixels: np.ndarray, fraction: np.ndarray) -> np.ndarray:
        """Body-part features of ``(n, 3)`` pixels at height fractions ``fraction`` ``(n,)``."""
        return pixels_part_features(pixels, fraction, self.part_table, self.config.target_parts)

    def colour_histogram(self, pixels: np.ndarray) -> np.ndarray:
        """The fuzzy colour histogram (§4.1) of ``(n, 3)`` uint8 RGB pixels, as detection computes it."""
        return fuzzy_colour_histogram(pixels, m=self.config.colour_fuzziness, lut=self.colour_lut)

    def detect(self, frame: Frame, *, floor_prior: FloorPlane | None = None) -> Detection:
        """Segment ``frame`` and classify every gated domain.  ``floor_prior`` is a plane to look
        for the floor near when the frame gives none (a robot's floor of earlier frames)."""
        return self._run(frame, analyse=False, floor_prior=floor_prior).detection

    def analyse(self, frame: Frame, *, floor_prior: FloorPlane | None = None) -> Analysis:
        """``detect`` plus every gated domain's mask and colour histogram (for enrolment)."""
        return self._run(frame, analyse=True, floor_prior=floor_prior)

    def detect_kept(self, frame: Frame, *, floor_prior: FloorPlane | None = None) -> Analysis:
        """``detect`` plus what it computed anyway: every gated domain's mask and the histograms
        of the human domains when targets are loaded and the frame has colour (``None``
        elsewhere).  Unlike :meth:`analyse` it does no extra work; the service caches its
        output for enrolment by reference (:mod:`service.recent`)."""
        return self._run(frame, analyse=False, keep=True, floor_prior=floor_prior)

    def _run(
        self, frame: Frame, *, analyse: bool, keep: bool = False, floor_prior: FloorPlane | None = None
    ) -> Analysis:
        config = self.config
        timings: dict[str, float] = {}
        seg = segment_frame(frame, config, timings, floor_prior=floor_prior)
        lap = _stopwatch(timings)

        try:
            features, masks = _shape_features(seg, config)
        except ContourError:
            seg = _without_empty_upper_halves(seg, config)
            features, masks = _shape_features(seg, config)
        indices = [int(i) for i in seg.gated]
        boxes = [seg.box(i) for i in indices]
        stats = seg.stats
        lap("descriptors_ms")
        human = self.shape_model.membership(features) if indices else np.zeros(0)
        is_human = human >= self.shape_model.threshold
        lap("shape_fcm_ms")

        # One histogram and/or one set of part features per human domain (every domain when
        # analysing), as the loaded targets need them, then one eq 8 membership per target.
        n = len(indices)
        histograms: list[np.ndarray | None] = [None] * n
        parts: list[np.ndarray | None] = [None] * n
        labels: list[np.ndarray | None] = [None] * n
        want_paper = analyse or any(not _is_parts(m) for m in self.targets.values())
        want_parts = analyse or any(_is_parts(m) for m in self.targets.values())
        if frame.color is not None and (analyse or keep or (self.targets and is_human.any())):
            for i in range(n) if analyse else np.flatnonzero(is_human):
                if want_paper:
                    histograms[i] = domain_colour_histogram(
                        frame.color, boxes[i], masks[i], m=config.colour_fuzziness, lut=self.colour_lut
                    )
                if want_parts or keep:
                    label = labels[i] = seg.part_labels(indices[i], masks[i], config.target_parts)
                    if want_parts:
                        parts[i] = part_features(frame.color, boxes[i], label, self.part_table)
        matches: list[dict[str, TargetMatch]] = [{} for _ in indices]
        if self.targets and frame.color is not None:
            scored = [i for i in range(n) if is_human[i]]
            for name, model in self.targets.items():
                source = parts if _is_parts(model) else histograms
                rows = [i for i in scored if source[i] is not None]
                if not rows:
                    continue
                stacked = np.asarray([source[i] for i in rows])
                values, per_part = model.memberships(stacked)
                for j, i in enumerate(rows):
                    value = float(values[j])
                    part_matches = {
                        part: PartMatch(float(u), bool(u >= model.threshold))
                        for part, u in zip(model.part_names, per_part[j], strict=True)
                    }
                    matches[i][name] = TargetMatch(
                        value, bool(value >= model.threshold), MappingProxyType(part_matches)
                    )
        lap("colour_ms")

        # the gated domains' measurements at once (DomainStats' height_m and width_m compute
        # every domain's, and numpy scalars cost a call each)
        domains = []
        if indices:
            gated = seg.gated
            height_m = ((stats.height_max[gated] - stats.height_min[gated]) / 1000.0).tolist()
            width_m = ((stats.width_max[gated] - stats.width_min[gated]) / 1000.0).tolist()
            pixel_count = stats.pixel_count[gated]
            centroid_m = (stats.point_sum[gated] / pixel_count[:, np.newaxis] / 1000.0).tolist()
            pixel_counts, human_values, human_flags = pixel_count.tolist(), human.tolist(), is_human.tolist()
        for i in range(len(indices)):
            x0, y0 = boxes[i][:2]
            best = max(matches[i], key=lambda n: matches[i][n].membership) if matches[i] else None
            domains.append(
                Domain(
                    id=i,
                    box=boxes[i],
                    contour=outer_contour(masks[i], simplify=True, offset=(x0, y0)),
                    centroid_m=tuple(centroid_m[i]),
                    height_m=height_m[i],
                    width_m=width_m[i],
                    pixel_count=pixel_counts[i],
                    human=human_values[i],
                    is_human=human_flags[i],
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
            floor=FloorUsed(
                None if seg.floor.plane is None else seg.floor.plane.as_tuple(), seg.floor.source
            ),
        )
        kept = analyse or keep
        if not kept:
            return Analysis(detection, (), ())
        return Analysis(
            detection, tuple(masks), tuple(histograms), tuple(parts), tuple(labels), config.target_method
        )
