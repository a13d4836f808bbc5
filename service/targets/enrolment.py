"""Enrolment from uploaded examples: choose each example's domain, collect the positive and
negative histograms, and train the target's FCM model (§5.1)."""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np

from service.core.config import DetectorConfig
from service.core.detector import Detector
from service.core.fcm import FuzzyCMeans
from service.core.frame import Frame
from service.core.loading import TARGET_NAME_PATTERN
from service.core.models import (
    TARGET_FORMAT,
    ClassifierModel,
    colour_feature_spec,
    parts_feature_spec,
)
from service.targets.negatives import GenericNegatives, generic_for

DEFAULT_THRESHOLD = DetectorConfig().target_threshold  # 0.65, §6.2, Fig. 8(b)
TARGET_FUZZINESS = DetectorConfig().target_fuzziness  # 2.0, §5.1: m for the colour feature
MAX_EXAMPLES = 32  # positives + negatives of one enrolment

Role = Literal["positive", "negative"]
Method = Literal["paper", "parts"]
METHODS: tuple[Method, ...] = ("paper", "parts")
CALIBRATION_MARGIN = 0.05  # above the best-scoring other person seen (parts method)
CALIBRATION_CAP = 0.9  # the calibrated threshold never exceeds this


class EnrolmentError(ValueError):
    """An enrolment refused: ``code`` (``bad_name``, ``bad_request``, ``bad_example``,
    ``unknown_frame``, ``not_found``, ``conflict``) and a message naming the example
    (``index``, 0-based among its role)."""

    def __init__(self, message: str, *, code: str = "bad_example", index: int | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.index = index


def check_name(name: str) -> str:
    """``name`` if it is a valid target name, else :class:`EnrolmentError` (``bad_name``)."""
    if not isinstance(name, str) or not TARGET_NAME_PATTERN.fullmatch(name):
        raise EnrolmentError(
            f"target name must be 1-64 characters of a-z, 0-9, '_' or '-' "
            f"({TARGET_NAME_PATTERN.pattern}), got {name!r}",
            code="bad_name",
        )
    return name



Update = Literal["single", "converge"]


def checked_examples(
    positives: np.ndarray, negatives: np.ndarray, generic_file: str
) -> tuple[np.ndarray, np.ndarray]:
    """``positives`` and ``negatives`` as float64 ``(n, features)`` arrays, each with at least one
    row, else :class:`EnrolmentError` (``generic_file``: the shipped negatives that would have
    supplied them)."""
    pos = np.asarray(positives, dtype=np.float64)
    neg = np.asarray(negatives, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[0] < 1:
        raise EnrolmentError("at least one positive example is needed")
    if neg.ndim != 2 or neg.shape[0] < 1:
        raise EnrolmentError(
            "no negatives: give negative examples, or positives in frames with other people, "
            f"or ship models/{generic_file}"
        )
    return pos, neg


def train_target(
    positives: np.ndarray,
    negatives: np.ndarray,
    *,
    name: str,
    threshold: float = DEFAULT_THRESHOLD,
    update: Update = "single",
    balance: bool = True,
    seed: int = 0,
    provenance: Mapping[str, Any] | None = None,
    method: Method = "paper",
    seen: int = 0,
) -> ClassifierModel:
    """FCM target model from positive and negative colour histograms (§5.1), or, with
    ``method="parts"``, the nearest-prototype model of :func:`train_parts` (``seen``: how many of
    the first negatives are people the service saw, not generic ones).

    c = 2 (cluster 0 = the target's clothes, 1 = other), m = 2, initial memberships as in §5.1
    (``paper_initial_membership``, seeded), then eq 7.

    Measurement (``python bench/measure_target_training.py``; the Penn persons are held out, the
    negatives are the 152 Fudan generic histograms).  *Bands*: for each of the 262 Penn persons,
    enrol on the mask rows ``y % 8 < 4`` (one positive), test on the rows ``y % 8 >= 4`` (must
    be target) and on that band of every other Penn person (must not be).  *Pairs*: enrol on one
    image, test on the same person in the next image and on the others there, for the 4 pairs
    labelled by looking (PennPed00069:1/00070:1, 00069:2/00070:2, 00013:1/00014:1,
    00013:3/00014:4).  Threshold 0.65:

    ========  ========  =====  =====  ==========  =====  ====================================
    update    balanced  TPR    TNR    bal. acc.   AUC    pairs: found, others rejected, first
    ========  ========  =====  =====  ==========  =====  ====================================
    single    yes       1.000  0.852  **0.926**   1.000  4/4, 7/8, 4/4
    single    no        0.702  0.893  0.798       0.935  4/4, 8/8, 4/4
    converge  yes       1.000  0.613  0.807       0.999  4/4, 5/8, 4/4
    converge  no        0.874  0.541  0.707       0.743  4/4, 4/8, 2/4
    ========  ========  =====  =====  ==========  =====  ====================================

    One balanced update is kept.  Iterating lets the two clusters drift to wherever the
    (mostly negative) data clusters, so the target centre widens and more strangers pass;
    unbalanced, one positive among 152 negatives pulls the "other" centre so little that the
    target's own held-out half often falls below 0.65.  Caveats: interleaved bands of one
    image are nearly identical histograms (AUC 1.0 is optimistic), and 4 pairs are few.

    Balancing weights each sample by ``n / (2 n_class)`` so that a handful of positives is not
    outweighed by hundreds of generic negatives in eq 7.
    """
    if method == "parts":
        return train_parts(
            positives, negatives, name=name, threshold=threshold, seen=seen, provenance=provenance
        )
    pos, neg = checked_examples(positives, negatives, "generic_negatives.json")
    X = np.vstack([pos, neg])
    y = np.r_[np.zeros(len(pos), np.int64), np.ones(len(neg), np.int64)]
    weight = None
    if balance:
        weight = np.where(y == 0, len(X) / (2.0 * len(pos)), len(X) / (2.0 * len(neg)))
    fcm = FuzzyCMeans(2, m=TARGET_FUZZINESS, update=update, random_state=seed, max_iter=100)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a non-converged run is still usable
        fcm.fit(X, y, sample_weight=weight)
    centres = fcm.cluster_centers_
    # "converge" is unsupervised after the seed: make sure cluster 0 still is the target's.
    u = fcm.membership_[:, 0]
    if u[y == 0].mean() < u[y == 1].mean():
        centres = centres[::-1]
    config = DetectorConfig()
    record = dict(provenance or {})
    record["training"] = {
        "method": "FCM c=2, paper initial memberships (section 5.1), m=2, eq 7 "
        + ("once" if update == "single" else "until the centres converge")
        + (", classes balanced" if balance else ""),
        "update": update,
        "balance": balance,
        "seed": seed,
        "n_iter": int(fcm.n_iter_),
    }
    return ClassifierModel(
        format=TARGET_FORMAT,
        name=name,
        feature=colour_feature_spec(config),
        fuzziness=TARGET_FUZZINESS,
        threshold=float(threshold),
        classes=("target", "other"),
        cluster_classes=np.array([0, 1]),
        centres=centres,
        provenance=record,
    )


def train_parts(
    positives: np.ndarray,
    negatives: np.ndarray,
    *,
    name: str,
    threshold: float = DEFAULT_THRESHOLD,
    seen: int = 0,
    provenance: Mapping[str, Any] | None = None,
) -> ClassifierModel:
    """The ``parts`` target model: every example a prototype, eq 8 between the nearest ones.

    ``positives`` and ``negatives`` are body-part features (``(n, 32)``: per part, the 13-bin
    histogram of §4.1 and the weighted mean L*a*b*, :func:`service.core.colour.part_features`).
    Every positive becomes a centre of class 0 (so a front and a back view are both kept, not
    averaged), every negative a centre of class 1, and a domain's membership is eq 8 with c = 2,
    m = 2 between its nearest target prototype and its nearest other person (rule
    ``"nearest"``, :class:`~service.core.models.ClassifierModel`).  Nothing is iterated, so
    training is a copy; the cost is at detection, one distance per centre (~0.02 ms per target).

    The threshold is set against the other people seen (the first ``seen`` negatives: the other
    humans of the examples' frames or the given negatives, not the generic ones): each is scored
    against the prototypes without itself, and the threshold becomes the best of those scores
    plus 0.05 when that is above ``threshold`` (at most 0.9).  The other people of the frames are
    the likeliest to be confused with the target, since they will be seen again, under the same
    light.  Provenance records both figures and each positive's leave-one-out score.
    """
    pos, neg = checked_examples(positives, negatives, "generic_negatives_parts.json")
    config = DetectorConfig()
    model = ClassifierModel(
        format=TARGET_FORMAT,
        name=name,
        feature=parts_feature_spec(config),
        fuzziness=TARGET_FUZZINESS,
        threshold=float(threshold),
        classes=("target", "other"),
        cluster_classes=np.r_[np.zeros(len(pos), np.int64), np.ones(len(neg), np.int64)],
        centres=np.vstack([pos, neg]),
        provenance=dict(provenance or {}),
        rule="nearest",
    )
    record: dict[str, Any] = {
        "method": "parts: every example a prototype (class 0 the target, 1 other people); eq 8, c=2, "
        "m=2, between the nearest prototype of each class",
        "update": "none",
        "n_prototypes": {"target": len(pos), "other": len(neg)},
        "threshold_requested": float(threshold),
    }
    seen = max(0, min(int(seen), len(neg)))
    chosen = float(threshold)
    if seen:
        others = _leave_one_out(model, neg, range(seen), own=False)
        best = float(others.max())
        record["seen_others_max_membership"] = round(best, 4)
        if best + CALIBRATION_MARGIN > chosen:
            chosen = min(CALIBRATION_CAP, best + CALIBRATION_MARGIN)
    if len(pos) > 1:
        own = _leave_one_out(model, pos, range(len(pos)), own=True)
        record["positives_leave_one_out"] = [round(float(v), 4) for v in own]
    record["threshold"] = round(chosen, 4)
    model.provenance["training"] = record
    if chosen != model.threshold:
        model = dataclasses.replace(model, threshold=chosen)
    return model


def _leave_one_out(model: ClassifierModel, samples: np.ndarray, which: range, *, own: bool) -> np.ndarray:
    """Memberships of ``samples[which]`` with each one's own centre left out (positives when
    ``own``, else negatives; positives sit first among the centres, negatives after them)."""
    n_pos = int((model.cluster_classes == 0).sum())
    out = []
    for j in which:
        drop = j if own else n_pos + j
        keep = np.ones(len(model.centres), bool)
        keep[drop] = False
        classes = model.cluster_classes[keep]
        if not (classes == 0).any() or not (classes != 0).any():
            continue
        reduced = dataclasses.replace(model, centres=model.centres[keep], cluster_classes=classes)
        out.append(float(reduced.membership(samples[j : j + 1])[0]))
    return np.asarray(out if out else [0.0])


# --------------------------------------------------------------------------------------------
# examples
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Example:
    """A frame with colour and the person in it: a mask (nonzero = the person, same H x W as the
    depth) or a domain id (as ``/v1/detect`` numbers the frame's domains)."""

    frame: Frame
    mask: np.ndarray | None = None
    domain_id: int | None = None
    role: Role = "positive"


@dataclass(frozen=True, eq=False)
class _Chosen:
    histogram: np.ndarray
    others: list[np.ndarray]  # histograms of the other human domains of the frame
    record: dict[str, Any]


def _choose(detector: Detector, example: Example, index: int, method: Method = "paper") -> _Chosen:
    what = f"{example.role} example {index}"
    frame = example.frame
    if frame.color is None:
        raise EnrolmentError(f"{what}: the frame has no colour image; enrolment learns colours", index=index)
    if (example.mask is None) == (example.domain_id is None):
        raise EnrolmentError(f"{what}: give either a mask or a domain id", index=index)
    mask = None
    if example.mask is not None:
        mask = np.asarray(example.mask)
        if mask.shape != frame.shape:
            raise EnrolmentError(
                f"{what}: mask is {mask.shape} (H, W), the frame {frame.shape}; it must be registered "
                "to the depth image",
                index=index,
            )
        mask = mask != 0
        if not mask.any():
            raise EnrolmentError(
                f"{what}: the mask is empty (no nonzero pixel marks the person)", index=index
            )
    analysis = detector.analyse(frame)
    domains = analysis.detection.domains
    overlap = 0
    if mask is not None:
        counts = [
            int(np.count_nonzero(mask[d.box[1] : d.box[3] + 1, d.box[0] : d.box[2] + 1] & m))
            for d, m in zip(domains, analysis.masks, strict=True)
        ]
        if not counts or max(counts) == 0:
            raise EnrolmentError(
                f"{what}: the mask ({int(mask.sum())} pixels) overlaps none of the frame's "
                f"{len(domains)} person-sized domains; mark the person where the depth image sees it",
                index=index,
            )
        chosen = int(np.argmax(counts))
        overlap = counts[chosen]
    else:
        chosen = int(example.domain_id)  # type: ignore[arg-type]
        if not 0 <= chosen < len(domains):
            raise EnrolmentError(
                f"{what}: domain {chosen} does not exist; the frame has {len(domains)} gated domains "
                f"(ids 0..{len(domains) - 1})"
                if domains
                else f"{what}: domain {chosen} does not exist; the frame has no gated domain",
                index=index,
            )
    features = analysis.part_features if method == "parts" else analysis.histograms
    histogram = features[chosen]
    assert histogram is not None  # the frame has colour
    domain = domains[chosen]
    others = [
        h for d, h in zip(domains, features, strict=True) if d.id != chosen and d.is_human and h is not None
    ]
    record: dict[str, Any] = {
        "role": example.role,
        "frame_id": frame.frame_id,
        "selected_by": "mask" if mask is not None else "domain_id",
        "domain_id": chosen,
        "domain_pixels": domain.pixel_count,
        "human": round(domain.human, 4),
        "is_human": domain.is_human,
    }
    if mask is not None:
        record["mask_pixels"] = int(mask.sum())
        record["overlap_pixels"] = overlap
    return _Chosen(histogram, others, record)


@dataclass(frozen=True, eq=False)
class EnrolmentResult:
    """A trained profile, the detector that includes it, and what happened (for the answer)."""

    model: ClassifierModel
    detector: Detector
    replaced: bool
    timings: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def enrol(
    detector: Detector,
    name: str,
    examples: Sequence[Example],
    *,
    generic: GenericNegatives | Sequence[GenericNegatives] | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    command: str = "service.targets.enrol",
    update: Update = "single",
    balance: bool = True,
    method: Method | None = None,
) -> EnrolmentResult:
    """Learn target ``name`` from ``examples`` and return it with ``detector`` extended by it
    (an existing target of that name is replaced in the new detector; nothing is written).
    ``method`` defaults to ``detector.config.target_method``; ``generic`` may hold the generic
    negatives of both methods (the one of the method's feature is used)."""
    check_name(name)
    method = check_method(detector, method)
    if not (isinstance(threshold, (int, float)) and 0.0 <= float(threshold) <= 1.0):
        raise EnrolmentError(f"threshold must lie in [0, 1], got {threshold!r}", code="bad_request")
    if not examples:
        raise EnrolmentError("no example: give at least one positive example")
    if len(examples) > MAX_EXAMPLES:
        raise EnrolmentError(f"{len(examples)} examples is more than the limit of {MAX_EXAMPLES}")
    start = time.perf_counter()
    positives: list[np.ndarray] = []
    given: list[np.ndarray] = []
    same_frame: list[np.ndarray] = []
    records: list[dict[str, Any]] = []
    warnings: list[str] = []
    counters = {"positive": 0, "negative": 0}
    for example in examples:
        index = counters[example.role]
        counters[example.role] += 1
        chosen = _choose(detector, example, index, method)
        records.append(chosen.record)
        if example.role == "positive":
            positives.append(chosen.histogram)
            same_frame.extend(chosen.others)
            if not chosen.record["is_human"]:
                warnings.append(
                    f"positive example {index}: domain {chosen.record['domain_id']} is not judged human "
                    f"(membership {chosen.record['human']}); the target is only searched among humans"
                )
        else:
            given.append(chosen.histogram)
    return train_collected(
        detector,
        name,
        CollectedExamples(positives, given, same_frame, records, warnings),
        generic=generic,
        threshold=threshold,
        command=command,
        update=update,
        balance=balance,
        start=start,
        method=method,
    )


def check_method(detector: Detector, method: str | None) -> Method:
    """``method``, or the detector's configured one; :class:`EnrolmentError` when unknown."""
    chosen = detector.config.target_method if method is None else method
    if chosen not in METHODS:
        raise EnrolmentError(
            f"method must be one of {', '.join(METHODS)}, got {chosen!r}", code="bad_request"
        )
    return chosen


@dataclass
class CollectedExamples:
    """The histograms and records an enrolment gathered from its examples."""

    positives: list[np.ndarray]
    given: list[np.ndarray]  # negatives given as examples
    same_frame: list[np.ndarray]  # the other human domains of the positives' frames
    records: list[dict[str, Any]]
    warnings: list[str]


def train_collected(
    detector: Detector,
    name: str,
    collected: CollectedExamples,
    *,
    generic: GenericNegatives | Sequence[GenericNegatives] | None,
    threshold: float,
    command: str,
    update: Update,
    balance: bool,
    start: float,
    method: Method = "paper",
) -> EnrolmentResult:
    """Train on what the examples gave and build the detector that includes the target."""
    generic = generic_for(generic, "fuzzy-colour-parts" if method == "parts" else "fuzzy-colour-histogram")
    positives, given, same_frame = collected.positives, collected.given, collected.same_frame
    records, warnings = collected.records, collected.warnings
    if not positives:
        raise EnrolmentError("no positive example: give at least one")
    analysed = time.perf_counter()
    negatives: list[np.ndarray]
    counts: dict[str, Any] = {"positives": len(positives)}
    if given:
        negatives = given
        seen = len(given)
        counts["negatives"] = {"given": len(given), "same_frame_humans": 0, "generic": 0}
    else:
        seen = len(same_frame)
        n_generic = 0 if generic is None else generic.histograms.shape[0]
        negatives = same_frame + ([] if generic is None else list(generic.histograms))
        counts["negatives"] = {"given": 0, "same_frame_humans": len(same_frame), "generic": n_generic}
    provenance: dict[str, Any] = {
        "data": f"enrolled from {len(records)} example(s) in "
        f"{len({r['frame_id'] for r in records})} frame id(s)",
        "counts": counts,
        "examples": records,
        "command": command,
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "pixels": "the whole gated domain the mask overlaps most (or the given domain id)",
    }
    if not given and generic is not None:
        provenance["generic_negatives"] = {"file": Path(generic.source).name, "sha256": generic.sha256}
    n_features = len(positives[0])
    model = train_target(
        np.asarray(positives),
        np.asarray(negatives) if negatives else np.zeros((0, n_features)),
        name=name,
        threshold=float(threshold),
        update=update,
        balance=balance,
        provenance=provenance,
        method=method,
        seen=seen,
    )
    trained = time.perf_counter()
    train_u = model.membership(np.asarray(positives))
    model.provenance["training"]["positives_membership_min"] = round(float(train_u.min()), 4)
    if float(train_u.min()) < model.threshold:
        warnings.append(
            f"{int((train_u < model.threshold).sum())} of {len(positives)} positive examples score below "
            f"the threshold {model.threshold} on the trained model; the examples may disagree"
        )
    targets = dict(detector.targets)
    replaced = name in targets
    targets[name] = model
    new_detector = detector.with_targets(targets)
    done = time.perf_counter()
    timings = {
        "examples_ms": (analysed - start) * 1000.0,
        "training_ms": (trained - analysed) * 1000.0,
        "total_ms": (done - start) * 1000.0,
    }
    return EnrolmentResult(model, new_detector, replaced, timings, tuple(warnings))

