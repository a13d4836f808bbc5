"""Evaluating a detector on a labelled RGB-D set, and the shape detector on a silhouette set.

:func:`evaluate_rgbd` runs ``Detector.detect`` on every frame, pairs the gated domains with the
labelled persons (:func:`~service.evaluation.metrics.greedy_match` over mask IoU), attributes
every person to the stage that lost it, and :func:`write_rgbd_report` writes the paper's metrics,
the Fig. 8 curves (CSV and PNG) and per-frame, per-person and per-domain tables.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from service.core.detector import Detector, Segmentation, segment_frame
from service.core.frame import Frame
from service.core.gating import gate_reasons

from .layout import LabelledFrame, RgbdDataset, SilhouetteSet, read_mask
from .metrics import (
    DETECTED,
    GATING,
    STAGES,
    PaperMetrics,
    attribute_person,
    greedy_match,
    human_curve,
    mask_box,
    overlaps_with_domains,
    paper_metrics,
    target_curve,
)
from .plots import plot_curves

__all__ = [
    "DomainRow",
    "FrameResult",
    "PersonRow",
    "Progress",
    "RgbdEvaluation",
    "evaluate_frame",
    "evaluate_rgbd",
    "evaluate_silhouettes",
    "format_metrics",
    "write_rgbd_report",
]

NO_COLOUR_WITH_PEOPLE = "n/a (no registered colour with people)"
NO_TARGET_MODEL = "n/a (no target model loaded: --target FILE)"
NO_TARGET_LABELLED = "n/a (no target person labelled in a frame with colour)"


class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, a line every 10 % otherwise."""

    def __init__(self, total: int, label: str, *, stream: Any = None, enabled: bool = True) -> None:
        self.total, self.label, self.done = max(total, 1), label, 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()

    def step(self, what: str = "") -> None:
        self.done += 1
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        if self.tty:
            filled = round(30 * self.done / self.total)
            bar = "#" * filled + "." * (30 - filled)
            self.stream.write(
                f"\r[{self.label}] [{bar}] {self.done}/{self.total} {elapsed:5.1f}s "
                f"eta {eta:4.0f}s {what[:30]:<30}"
            )
            if self.done >= self.total:
                self.stream.write("\n")
        elif self.done == self.total or self.done % max(self.total // 10, 1) == 0:
            self.stream.write(f"[{self.label}] {self.done}/{self.total} ({elapsed:.1f} s) {what}\n")
        self.stream.flush()


# --------------------------------------------------------------------------------------------
# one frame
# --------------------------------------------------------------------------------------------


@dataclass
class DomainRow:
    """One gated domain and its ground truth."""

    frame: str
    domain: int
    box: tuple[int, int, int, int]
    pixels: int
    height_m: float
    width_m: float
    human: float
    is_human: bool
    target: float | None
    is_target: bool | None
    person: int | None  # the labelled person it matches (IoU >= 0.5), if any
    iou: float
    truth_human: bool
    truth_target: bool
    target_scored: bool  # the frame has colour and a target model is loaded
    ignored: bool = False  # it matches a partial person: don't care, in no metric


@dataclass
class PersonRow:
    """One labelled person and the stage that lost it (or ``detected``)."""

    frame: str
    person: int
    pixels: int
    box: tuple[int, int, int, int]
    target: bool
    stage: str
    domain: int | None  # the matched gated domain (``Detection.domains`` index)
    best_iou: float
    share: float
    pieces: int
    human: float | None
    note: str = ""
    partial: bool = False  # head and shoulders not both in depth: don't care, in no metric
    reason: str = ""  # for "gating dropped": the size rule or person check that dropped it


@dataclass
class FrameResult:
    frame: str
    group: str
    has_colour: bool
    n_persons: int
    n_domains: int
    n_gated: int
    detect_ms: float
    domains: list[DomainRow] = field(default_factory=list)
    persons: list[PersonRow] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)


def evaluate_frame(
    detector: Detector,
    frame: Frame,
    persons: Sequence[np.ndarray],
    *,
    targets: Sequence[bool] = (),
    notes: Sequence[str] = (),
    partial: Sequence[bool] = (),
    group: str = "",
) -> FrameResult:
    """Detect, match the gated domains to ``persons`` (bool masks of the frame's shape) and
    attribute each person to its stage.  A domain matched to a ``partial`` person is marked
    ``ignored`` (don't care)."""
    for k, mask in enumerate(persons):
        if mask.shape != frame.shape:
            raise ValueError(
                f"{frame.frame_id}: person {k} mask has shape {mask.shape}, the frame {frame.shape}"
            )
    start = time.perf_counter()
    detection = detector.detect(frame)
    detect_ms = (time.perf_counter() - start) * 1000.0
    # The detector keeps only gated domains; the stage attribution needs all of them.  The
    # segmentation is deterministic, so this one matches the detector's domain for domain.
    seg = segment_frame(frame, detector.config)
    if [seg.box(int(i)) for i in seg.gated] != [tuple(d.box) for d in detection.domains]:
        raise RuntimeError(f"{frame.frame_id}: segmentation is not reproducible")
    # Stage attribution works in the labelling's full label space (every domain, gated or not,
    # however small); ``gated`` holds the labels of the detector's domains, in its order.
    gated = [int(seg.stats.domain[int(i)]) for i in seg.gated]
    n_all = seg.labelling.n_domains
    labels = seg.labelling.labels
    counts = seg.stats.pixel_count.astype(np.int64)
    is_gated = np.zeros(n_all, dtype=bool)
    is_gated[gated] = True
    said_human_all = np.zeros(n_all, dtype=bool)
    for d, label in zip(detection.domains, gated, strict=True):
        said_human_all[label] = d.is_human

    overlaps = [overlaps_with_domains(labels, n_all, mask) for mask in persons]
    person_pixels = [int(np.count_nonzero(mask)) for mask in persons]
    iou = np.zeros((len(gated), len(persons)))
    for k, overlap in enumerate(overlaps):
        ov = overlap[gated]
        union = person_pixels[k] + counts[gated] - ov
        iou[:, k] = np.where(union > 0, ov / np.maximum(union, 1), 0.0)
    pairs = greedy_match(iou)
    person_of = {r: (c, v) for r, c, v in pairs}
    domain_of = {c: r for r, c, _ in pairs}
    targets = list(targets) + [False] * (len(persons) - len(targets))
    partial = list(partial) + [False] * (len(persons) - len(partial))
    scored = frame.color is not None and bool(detector.targets)

    result = FrameResult(
        frame=frame.frame_id,
        group=group,
        has_colour=frame.color is not None,
        n_persons=len(persons),
        n_domains=n_all,
        n_gated=len(gated),
        detect_ms=detect_ms,
        timings=dict(detection.timings),
    )
    for i, d in enumerate(detection.domains):
        match = person_of.get(i)
        person = None if match is None else match[0]
        v = match[1] if match is not None else (float(iou[i].max()) if len(persons) else 0.0)
        result.domains.append(
            DomainRow(
                frame=frame.frame_id,
                domain=i,
                box=tuple(int(b) for b in d.box),  # type: ignore[arg-type]
                pixels=d.pixel_count,
                height_m=d.height_m,
                width_m=d.width_m,
                human=d.human,
                is_human=d.is_human,
                target=d.target,
                is_target=d.is_target,
                person=person,
                iou=v,
                truth_human=person is not None,
                truth_target=person is not None and bool(targets[person]),
                target_scored=scored,
                ignored=person is not None and bool(partial[person]),
            )
        )
    for k, mask in enumerate(persons):
        matched = domain_of.get(k)
        outcome = attribute_person(
            overlaps[k],
            person_pixels[k],
            counts,
            is_gated,
            said_human_all,
            None if matched is None else gated[matched],
        )
        result.persons.append(
            PersonRow(
                frame=frame.frame_id,
                person=k,
                pixels=person_pixels[k],
                box=mask_box(mask) if person_pixels[k] else (0, 0, 0, 0),
                target=bool(targets[k]),
                stage=outcome.stage,
                domain=matched,
                best_iou=outcome.best_iou,
                share=outcome.share,
                pieces=outcome.pieces,
                human=None if matched is None else detection.domains[matched].human,
                note=notes[k] if k < len(notes) else "",
                partial=bool(partial[k]),
                reason=_gating_reason(seg, detector, outcome.best_domain) if outcome.stage == GATING else "",
            )
        )
    return result


def _gating_reason(seg: Segmentation, detector: Detector, label: int) -> str:
    """The person check or the size rules that kept domain ``label`` out of the gate."""
    if label in seg.set_aside:
        return seg.set_aside[label]
    return gate_reasons(seg.stats, detector.config, seg.labelling.reading_box, np.array([label]))[0]


# --------------------------------------------------------------------------------------------
# a data set
# --------------------------------------------------------------------------------------------


@dataclass
class RgbdEvaluation:
    dataset: str
    mode: str
    human_threshold: float
    target_threshold: float | None
    has_target_model: bool
    frames: list[FrameResult]
    model: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def domains(self) -> list[DomainRow]:
        return [d for f in self.frames for d in f.domains]

    @property
    def persons(self) -> list[PersonRow]:
        return [p for f in self.frames for p in f.persons]

    def target_note(self) -> str:
        with_colour = [f for f in self.frames if f.has_colour]
        if not any(f.n_persons for f in with_colour):
            return NO_COLOUR_WITH_PEOPLE
        if not any(p.target for f in with_colour for p in f.persons):
            return NO_TARGET_LABELLED
        if not self.has_target_model:
            return NO_TARGET_MODEL
        return ""

    @property
    def scored_domains(self) -> list[DomainRow]:
        """The domains the metrics count: all but those matched to a partial person."""
        return [d for d in self.domains if not d.ignored]

    @property
    def required_persons(self) -> list[PersonRow]:
        """The persons a detector must find: all but the partial ones."""
        return [p for p in self.persons if not p.partial]

    def person_summary(self) -> dict[str, Any]:
        """The person-level figures: required persons detected, and false humans (said-human
        domains matching no labelled person) on the frames without people and on the others."""
        required = self.required_persons
        negative = [f for f in self.frames if f.n_persons == 0]
        positive = [f for f in self.frames if f.n_persons > 0]

        def false_humans(frames: list[FrameResult]) -> int:
            return sum(1 for f in frames for d in f.domains if d.is_human and not d.truth_human)

        detected = sum(1 for p in required if p.stage == DETECTED)
        return {
            "required_persons": len(required),
            "partial_persons": len(self.persons) - len(required),
            "detected": detected,
            "true_human": _ratio_or_none(detected, len(required)),
            "negative_frames": len(negative),
            "false_humans_on_negative_frames": false_humans(negative),
            "false_humans_per_negative_frame": _ratio_or_none(false_humans(negative), len(negative)),
            "frames_with_people": len(positive),
            "false_humans_on_frames_with_people": false_humans(positive),
        }

    def metrics(self) -> PaperMetrics:
        rows = self.scored_domains
        return paper_metrics(
            np.array([d.truth_human for d in rows], dtype=bool),
            np.array([d.is_human for d in rows], dtype=bool),
            np.array([d.truth_target for d in rows], dtype=bool),
            np.array([bool(d.is_target) for d in rows], dtype=bool),
            np.array([d.target_scored for d in rows], dtype=bool),
            target_note=self.target_note(),
        )

    def stage_counts(self) -> dict[str, int]:
        counts = Counter(p.stage for p in self.required_persons)
        return {stage: counts.get(stage, 0) for stage in STAGES}

    def human_curve(self) -> list[dict[str, Any]]:
        rows = self.scored_domains
        return human_curve(
            np.array([d.human for d in rows]), np.array([d.truth_human for d in rows], dtype=bool)
        )

    def target_curve(self) -> list[dict[str, Any]]:
        if self.target_note():
            return []
        rows = [d for d in self.scored_domains if d.target_scored]
        return target_curve(
            np.array([np.nan if d.target is None else d.target for d in rows]),
            np.array([d.is_human for d in rows], dtype=bool),
            np.array([d.truth_target for d in rows], dtype=bool),
        )

    def timing(self) -> dict[str, float]:
        ms = np.array([f.detect_ms for f in self.frames])
        return {"frames": len(ms), "median_ms": float(np.median(ms)), "mean_ms": float(ms.mean())}


def evaluate_rgbd(
    dataset: RgbdDataset,
    detector: Detector,
    *,
    mode: str = "default",
    progress: bool = True,
    frames: Iterable[LabelledFrame] | None = None,
    on_frame: Callable[[LabelledFrame, Frame, list[np.ndarray], FrameResult], None] | None = None,
) -> RgbdEvaluation:
    """Evaluate ``detector`` on every frame of ``dataset`` (or the given subset)."""
    chosen = list(dataset.frames if frames is None else frames)
    bar = Progress(len(chosen), f"evaluate {mode}", enabled=progress)
    results = []
    for labelled in chosen:
        frame, masks = labelled.load()
        result = evaluate_frame(
            detector,
            frame,
            masks,
            targets=[p.target for p in labelled.persons],
            notes=[p.note for p in labelled.persons],
            partial=[p.partial for p in labelled.persons],
            group=labelled.group,
        )
        results.append(result)
        if on_frame is not None:
            on_frame(labelled, frame, masks, result)
        bar.step(labelled.id)
    shape = detector.shape_model
    in_training = [f.id for f in chosen if _in_shipped_training(f)]
    notes = list(dataset.notes)
    if in_training:
        notes.append(
            f"{len(in_training)} of {len(chosen)} frames are in the training data of the shipped shape "
            "models (see their provenance): figures on them are in-sample, not held out"
        )
    return RgbdEvaluation(
        dataset=str(dataset.root),
        mode=mode,
        human_threshold=shape.threshold,
        # the best-matching target decides (Domain.is_target); with several, report the lowest threshold
        target_threshold=min((t.threshold for t in detector.targets.values()), default=None),
        has_target_model=bool(detector.targets),
        frames=results,
        model={
            "shape": shape.name,
            "threshold": shape.threshold,
            "provenance_data": shape.provenance.get("data"),
        },
        notes=notes,
    )


def _ratio_or_none(num: int, den: int) -> float | None:
    return num / den if den else None


def _in_shipped_training(frame: LabelledFrame) -> bool:
    """The builder records this per frame; a hand-made set has no such key."""
    return bool(frame.extra.get("in_shipped_training", False))


# --------------------------------------------------------------------------------------------
# reports
# --------------------------------------------------------------------------------------------


def _pct(value: float | None) -> str:
    return (
        "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{100 * value:.1f} %"
    )


def format_metrics(m: PaperMetrics, unit: str = "domains") -> list[str]:
    """Markdown rows ``| metric | value | count |`` of the four metrics."""
    target = _pct(m.true_specific_person) if m.true_specific_person is not None else m.target_note
    return [
        "| metric | value | count |",
        "|---|---|---|",
        f"| accuracy | {_pct(m.accuracy)} | {m.correct} / {m.n_domains} {unit} |",
        f"| true human | {_pct(m.true_human)} | {m.correct_human} / {m.n_human} human {unit} |",
        f"| true specific person | {target} | {m.correct_target} / {m.n_target} target {unit} |",
        f"| true non-human | {_pct(m.true_non_human)} | "
        f"{m.correct_non_human} / {m.n_non_human} non-human {unit} |",
    ]


def _best(curve: list[dict[str, Any]]) -> dict[str, Any] | None:
    valid = [r for r in curve if r["accuracy"] is not None]
    return max(valid, key=lambda r: (r["accuracy"], -abs(r["threshold"] - 0.51))) if valid else None


def _write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fp:
        writer = csv.DictWriter(fp, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in columns})


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, tuple | list):
        return " ".join(str(v) for v in value)
    return value


def frame_table(evaluation: RgbdEvaluation) -> list[dict[str, Any]]:
    rows = []
    for f in evaluation.frames:
        stages = Counter(p.stage for p in f.persons if not p.partial)
        rows.append(
            {
                "frame": f.frame,
                "group": f.group,
                "has_colour": f.has_colour,
                "persons": f.n_persons,
                "domains": f.n_domains,
                "gated": f.n_gated,
                "human_domains": sum(d.truth_human and not d.ignored for d in f.domains),
                "said_human": sum(d.is_human and not d.ignored for d in f.domains),
                "correct_human": sum(d.truth_human and d.is_human and not d.ignored for d in f.domains),
                "false_human": sum(not d.truth_human and d.is_human for d in f.domains),
                "correct_non_human": sum(not d.truth_human and not d.is_human for d in f.domains),
                **{stage.replace(" ", "_"): stages.get(stage, 0) for stage in STAGES},
                "detect_ms": f.detect_ms,
            }
        )
    return rows


FRAME_COLUMNS = (
    "frame",
    "group",
    "has_colour",
    "persons",
    "domains",
    "gated",
    "human_domains",
    "said_human",
    "correct_human",
    "false_human",
    "correct_non_human",
    *(s.replace(" ", "_") for s in STAGES),
    "detect_ms",
)
PERSON_COLUMNS = tuple(PersonRow.__dataclass_fields__)
DOMAIN_COLUMNS = tuple(DomainRow.__dataclass_fields__)
HUMAN_CURVE_COLUMNS = ("threshold", "accuracy", "true_human", "true_non_human", "correct", "n_domains")
TARGET_CURVE_COLUMNS = ("threshold", "accuracy", "true_specific_person", "correct", "n_domains")


def write_rgbd_report(evaluation: RgbdEvaluation, out: Path) -> dict[str, Path]:
    """Write metrics.json, frames.csv, persons.csv, domains.csv and the two curves (CSV + PNG)."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = evaluation.metrics()
    human = evaluation.human_curve()
    target = evaluation.target_curve()
    files = {
        "metrics": out / "metrics.json",
        "frames": out / "frames.csv",
        "persons": out / "persons.csv",
        "domains": out / "domains.csv",
        "human_curve_csv": out / "human_curve.csv",
        "human_curve_png": out / "human_curve.png",
        "target_curve_csv": out / "target_curve.csv",
        "target_curve_png": out / "target_curve.png",
    }
    _write_csv(files["frames"], frame_table(evaluation), FRAME_COLUMNS)
    _write_csv(files["persons"], [asdict(p) for p in evaluation.persons], PERSON_COLUMNS)
    _write_csv(files["domains"], [asdict(d) for d in evaluation.domains], DOMAIN_COLUMNS)
    _write_csv(files["human_curve_csv"], human, HUMAN_CURVE_COLUMNS)
    _write_csv(files["target_curve_csv"], target, TARGET_CURVE_COLUMNS)

    def col(rows: list[dict[str, Any]], key: str) -> np.ndarray:
        return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=np.float64)

    plot_curves(
        files["human_curve_png"],
        f"human detection, mode {evaluation.mode} ({metrics.n_domains} domains)",
        [
            (k.replace("_", " "), col(human, "threshold"), col(human, k))
            for k in ("accuracy", "true_human", "true_non_human")
        ],
        marker=evaluation.human_threshold,
        marker_label=f"model {evaluation.human_threshold:.2f}",
        message="" if human and metrics.n_domains else "n/a (no gated domain)",
    )
    plot_curves(
        files["target_curve_png"],
        f"specific person detection, mode {evaluation.mode}",
        [
            (k.replace("_", " "), col(target, "threshold"), col(target, k))
            for k in ("accuracy", "true_specific_person")
        ]
        if target
        else [],
        marker=evaluation.target_threshold,
        marker_label=""
        if evaluation.target_threshold is None
        else f"model {evaluation.target_threshold:.2f}",
        message="" if target else evaluation.target_note(),
    )
    best_human = _best(human)
    best_target = _best(target)
    doc = {
        "dataset": evaluation.dataset,
        "mode": evaluation.mode,
        "model": evaluation.model,
        "human_threshold": evaluation.human_threshold,
        "target_threshold": evaluation.target_threshold,
        "metrics": metrics.as_dict(),
        "persons": {
            "labelled": len(evaluation.persons),
            "stages": evaluation.stage_counts(),
            **evaluation.person_summary(),
        },
        "best_human_threshold": best_human,
        "best_target_threshold": best_target,
        "timing": evaluation.timing(),
        "notes": evaluation.notes,
        "definitions": "service/evaluation/metrics.py (paper §6.2): over gated domains, matched to "
        "labelled persons one to one by mask IoU >= 0.5, greedily by IoU",
    }
    files["metrics"].write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return files


def _per_frame(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def summary_lines(evaluation: RgbdEvaluation) -> list[str]:
    metrics = evaluation.metrics()
    frames = evaluation.frames
    persons = evaluation.persons
    stages = evaluation.stage_counts()
    missed = {s: n for s, n in stages.items() if s != DETECTED and n}
    with_people = sum(1 for f in frames if f.n_persons)
    with_colour_people = sum(1 for f in frames if f.n_persons and f.has_colour)
    lines = [
        f"data set {evaluation.dataset}: {len(frames)} frames ({with_people} with people, "
        f"{with_colour_people} of them with registered colour), {len(persons)} labelled persons",
        f"mode {evaluation.mode}: shape model {evaluation.model.get('shape')!r}, threshold "
        f"{evaluation.human_threshold:.2f}; target model "
        + ("none" if evaluation.target_threshold is None else f"threshold {evaluation.target_threshold:.2f}"),
        "",
        *format_metrics(metrics),
        "",
        f"persons: {stages[DETECTED]} of {len(evaluation.required_persons)} detected"
        + (
            f" ({len(persons) - len(evaluation.required_persons)} partial persons, don't care)"
            if len(persons) != len(evaluation.required_persons)
            else ""
        )
        + ("; missed: " + ", ".join(f"{s} {n}" for s, n in missed.items()) if missed else ""),
    ]
    summary = evaluation.person_summary()
    lines.append(
        f"false humans: {summary['false_humans_on_negative_frames']} on {summary['negative_frames']} frames "
        f"without people ({_per_frame(summary['false_humans_per_negative_frame'])} per frame), "
        f"{summary['false_humans_on_frames_with_people']} on {summary['frames_with_people']} frames "
        "with people"
    )
    best = _best(evaluation.human_curve())
    if best is not None:
        lines.append(
            f"best human threshold on this set: {best['threshold']:.2f} (accuracy {_pct(best['accuracy'])})"
        )
    t = evaluation.timing()
    lines.append(f"detect(): median {t['median_ms']:.2f} ms, mean {t['mean_ms']:.2f} ms per frame")
    lines += [f"note: {n}" for n in evaluation.notes]
    return lines


# --------------------------------------------------------------------------------------------
# silhouettes
# --------------------------------------------------------------------------------------------


def evaluate_silhouettes(
    silhouettes: SilhouetteSet,
    mode: str,
    out: Path,
    *,
    threshold: float,
    n_folds: int = 5,
    seed: int = 0,
    progress: bool = True,
) -> list[str]:
    """The shape detector alone on a silhouette set, cross-validated as ``fcm-people train``
    does (grouped folds, the mode's training method; in default mode the head-and-shoulder
    crops of the human silhouettes are extra training data, never test data).

    Writes ``metrics.json``, ``silhouettes.csv`` and ``human_curve.{csv,png}`` to ``out``;
    returns the summary lines.
    """
    from service.core.features import silhouette_shape_features
    from service.core.loading import config_for_mode
    from service.training import (
        DEFAULT_METHOD,
        HEAD_AND_SHOULDER_CROPS,
        Sample,
        TrainingMethod,
        cross_validate,
        head_and_shoulders,
    )

    config = config_for_mode(mode)  # type: ignore[arg-type]
    method = TrainingMethod.paper() if mode == "paper" else DEFAULT_METHOD
    crops = () if mode == "paper" else HEAD_AND_SHOULDER_CROPS
    samples: list[Sample] = []
    extra: list[Sample] = []
    skipped = 0
    bar = Progress(len(silhouettes), f"silhouettes {mode}", enabled=progress)
    for item in silhouettes.items:
        mask = read_mask(item.mask, what=item.source)
        try:
            features, _ = silhouette_shape_features(mask, config)
        except ValueError:
            skipped += 1
            bar.step(item.source)
            continue
        samples.append(Sample(features, item.is_human, item.source, item.group, "silhouette"))
        if item.is_human:
            for f in crops:
                try:
                    crop_features, _ = silhouette_shape_features(head_and_shoulders(mask, f), config)
                except ValueError:
                    continue
                extra.append(Sample(crop_features, True, f"{item.source}@top{f:g}", item.group, "silhouette"))
        bar.step(item.source)
    membership = cross_validate(samples, config, method, n_folds=n_folds, seed=seed, extra_training=extra)
    is_human = np.array([s.is_human for s in samples], dtype=bool)
    metrics = paper_metrics(is_human, membership >= threshold, target_note="n/a (silhouettes have no colour)")
    curve = human_curve(membership, is_human)
    out.mkdir(parents=True, exist_ok=True)
    _write_csv(
        out / "silhouettes.csv",
        [
            {
                "source": s.source,
                "group": s.group,
                "is_human": s.is_human,
                "human": float(m),
                "said_human": m >= threshold,
            }
            for s, m in zip(samples, membership, strict=True)
        ],
        ("source", "group", "is_human", "human", "said_human"),
    )
    _write_csv(out / "human_curve.csv", curve, HUMAN_CURVE_COLUMNS)
    plot_curves(
        out / "human_curve.png",
        f"shape detector on silhouettes, mode {mode}, {n_folds}-fold cross-validated",
        [
            (
                k.replace("_", " "),
                np.array([r["threshold"] for r in curve]),
                np.array([r[k] for r in curve], float),
            )
            for k in ("accuracy", "true_human", "true_non_human")
        ],
        marker=threshold,
        marker_label=f"model {threshold:.2f}",
    )
    best = _best(curve)
    doc = {
        "dataset": str(silhouettes.root),
        "mode": mode,
        "threshold": threshold,
        "cross_validation": {"folds": n_folds, "seed": seed, "method": asdict(method), "crops": list(crops)},
        "metrics": metrics.as_dict(),
        "skipped_without_contour": skipped,
        "best_threshold": best,
    }
    (out / "metrics.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    lines = [
        f"silhouette set {silhouettes.root}: {len(samples)} silhouettes ({int(is_human.sum())} human), "
        f"{skipped} without a contour skipped",
        f"mode {mode}: {n_folds}-fold grouped cross-validation (training's method), "
        f"threshold {threshold:.2f}",
        "",
        *format_metrics(metrics, unit="silhouettes"),
    ]
    if best is not None:
        lines.append(f"best threshold: {best['threshold']:.2f} (accuracy {_pct(best['accuracy'])})")
    return lines
