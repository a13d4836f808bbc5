"""The detector: one frame in, every gated domain with its memberships out (paper Fig. 7).

Stages, each timed: back-projection -> floor removal (§2.1) -> 50 mm labelling (§2.1) ->
size gating (§2.1) -> upper half, dilation and outline (§2.2, §5.2) -> P-type Fourier
descriptors (§2.2) -> shape FCM membership (§3.3) -> fuzzy colour histogram (§4.1) and target
FCM membership (§5.2), the latter only for domains judged human.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .backproject import PointGrid, backproject
from .colour import build_membership_lut, fuzzy_colour_histogram
from .config import DetectorConfig
from .contour import outer_contour
from .features import domain_shape_features
from .floor import height_and_width_axes, remove_floor
from .frame import Frame, FrameError
from .gating import DomainStats, domain_stats, size_gate
from .labelling import Labelling, Runs, label_domains
from .models import (
    SHAPE_FORMAT,
    TARGET_FORMAT,
    ClassifierModel,
    ModelError,
    colour_feature_spec,
    load_model,
    shape_feature_spec,
)
from .results import Detection, Domain

__all__ = ["Detector", "Segmentation", "segment_frame"]


@dataclass(frozen=True, eq=False)
class Segmentation:
    """A frame cut into domains (§2.1): the points, the up-axis heights, the labelling, the
    measurements of the candidate domains and the indices (into ``stats``) of those that pass
    the size gate.  The methods take such an index."""

    points: PointGrid
    height: np.ndarray
    labelling: Labelling
    stats: DomainStats
    gated: np.ndarray
    gated_runs: Runs  # the runs of the gated domains, numbered in the order of ``gated``
    gated_labels: np.ndarray  # int32 (H, W): 1 + position in ``gated``, 0 elsewhere

    def box(self, index: int) -> tuple[int, int, int, int]:
        x0, y0, x1, y1 = (int(v) for v in self.stats.box[index])
        return x0, y0, x1, y1

    def domain_mask(self, index: int) -> np.ndarray:
        """Boolean mask of domain ``index`` inside its box."""
        x0, y0, x1, y1 = self.box(index)
        position = np.flatnonzero(self.gated == index)
        if len(position):
            return self.gated_labels[y0 : y1 + 1, x0 : x1 + 1] == position[0] + 1
        return self.labelling.domain_mask(int(self.stats.domain[index]), (x0, y0, x1, y1))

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


def segment_frame(
    frame: Frame, config: DetectorConfig, timings: dict[str, float] | None = None
) -> Segmentation:
    """Back-projection, floor removal, labelling and size gating of one frame (§2.1)."""
    if not isinstance(frame, Frame):
        raise FrameError(f"expected a Frame, got {type(frame).__name__}")
    timings = timings if timings is not None else {}
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[stage] = timings.get(stage, 0.0) + (now - clock) * 1000.0
        clock = now

    points = backproject(frame.depth, frame.intrinsics, max_depth_mm=config.max_depth_mm)
    if not points.valid.any():
        raise FrameError(
            f"depth has no reading between 1 and {config.max_depth_mm} mm (all zero or out of range): "
            "expected uint16 millimetres"
        )
    lap("backproject_ms")
    height, across = height_and_width_axes(points, frame.floor)
    valid = points.valid
    if frame.floor is not None:
        valid = remove_floor(valid, height, config.floor_tolerance_mm)
    lap("floor_ms")
    labelling = label_domains(points, valid, config.neighbour_distance_mm)
    lap("labelling_ms")
    stats = domain_stats(labelling, height, across, min_pixels=config.min_pixels)
    gated = size_gate(stats, config, frame.shape)
    gated_runs = labelling.runs.subset(stats.domain[gated])
    gated_labels = np.zeros(frame.shape[0] * frame.shape[1], dtype=np.int32)
    gated_labels[gated_runs.pixels] = np.repeat(gated_runs.domain + 1, gated_runs.lengths)
    lap("gating_ms")
    return Segmentation(
        points=points,
        height=height,
        labelling=labelling,
        stats=stats,
        gated=gated,
        gated_runs=gated_runs,
        gated_labels=gated_labels.reshape(frame.shape),
    )


class Detector:
    """The paper's pipeline with a trained shape model and, optionally, a target colour model.

    Build it once (it checks the models against the configuration and precomputes the colour
    lookup table) and call ``detect`` for every frame; it holds no per-frame state, so one
    instance may serve several threads.
    """

    def __init__(
        self,
        shape_model: ClassifierModel,
        target_model: ClassifierModel | None = None,
        *,
        config: DetectorConfig | None = None,
    ) -> None:
        self.config = config if config is not None else DetectorConfig()
        if shape_model.format != SHAPE_FORMAT:
            raise ModelError(
                f"shape model {shape_model.name!r} has format {shape_model.format!r}, not {SHAPE_FORMAT!r}"
            )
        shape_model.check_feature_spec(shape_feature_spec(self.config))
        if target_model is not None:
            if target_model.format != TARGET_FORMAT:
                raise ModelError(f"target model {target_model.name!r} has format {target_model.format!r}")
            target_model.check_feature_spec(colour_feature_spec(self.config))
        self.shape_model = shape_model
        self.target_model = target_model
        self._colour_lut = (
            build_membership_lut(m=self.config.colour_fuzziness) if target_model is not None else None
        )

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

    @property
    def human_threshold(self) -> float:
        return self.shape_model.threshold

    def detect(self, frame: Frame) -> Detection:
        """Segment ``frame`` and classify every gated domain."""
        config = self.config
        timings: dict[str, float] = {}
        seg = segment_frame(frame, config, timings)
        clock = time.perf_counter()

        def lap(stage: str) -> None:
            nonlocal clock
            now = time.perf_counter()
            timings[stage] = timings.get(stage, 0.0) + (now - clock) * 1000.0
            clock = now

        indices = [int(i) for i in seg.gated]
        boxes = [seg.box(i) for i in indices]
        masks = [seg.domain_mask(i) for i in indices]
        features = [seg.shape_features(i, mask, config)[0] for i, mask in zip(indices, masks, strict=True)]
        lap("descriptors_ms")
        human = self.shape_model.membership(np.asarray(features)) if features else np.zeros(0)
        is_human = human >= self.shape_model.threshold
        lap("shape_fcm_ms")

        target: list[float | None] = [None] * len(indices)
        if self.target_model is not None and frame.color is not None and is_human.any():
            chosen = [int(i) for i in np.flatnonzero(is_human)]
            histograms = []
            for i in chosen:
                x0, y0, x1, y1 = boxes[i]
                pixels = frame.color[y0 : y1 + 1, x0 : x1 + 1][masks[i]]
                histograms.append(
                    fuzzy_colour_histogram(pixels, m=config.colour_fuzziness, lut=self._colour_lut)
                )
            for i, value in zip(chosen, self.target_model.membership(np.asarray(histograms)), strict=True):
                target[int(i)] = float(value)
        lap("colour_ms")

        target_threshold = self.target_model.threshold if self.target_model is not None else 1.0
        centroids = np.stack(
            [seg.gated_runs.sum(a) for a in (seg.points.x, seg.points.y, seg.points.z)], axis=1
        )
        domains = []
        for i, index in enumerate(indices):
            x0, y0, x1, y1 = boxes[i]
            count = int(seg.stats.pixel_count[index])
            cx, cy, cz = (centroids[i] / count / 1000.0).tolist()
            membership_target = target[i]
            domains.append(
                Domain(
                    id=i,
                    box=boxes[i],
                    contour=outer_contour(masks[i], simplify=True) + np.array([x0, y0], dtype=np.int32),
                    centroid_m=(cx, cy, cz),
                    height_m=float(seg.stats.height_m[index]),
                    width_m=float(seg.stats.width_m[index]),
                    pixel_count=count,
                    human=float(human[i]),
                    is_human=bool(is_human[i]),
                    target=membership_target,
                    is_target=None if membership_target is None else membership_target >= target_threshold,
                )
            )
        lap("results_ms")
        timings["total_ms"] = sum(timings.values())
        return Detection(
            domains=tuple(domains),
            timings=timings,
            frame_id=frame.frame_id,
            shape=frame.shape,
            n_domains=seg.labelling.n_domains,
        )
