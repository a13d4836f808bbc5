"""Training and cross-validated evaluation of the shape detector (paper §5.1, §6.2).

``fcm-people train`` builds the two shipped shape models from real data in ``../shared/data``:

- positives: PennFudan pedestrian masks (real silhouettes), and the person domains segmented
  from the real depth frames (PCL ``person.pcd``, UvA), matched to our person boxes;
- negatives: MPEG-7 non-human shapes, mOSD object masks, and every other gated domain
  segmented from the real depth frames (rooms, offices, tabletops).

``paper`` trains exactly as §5.1 says: 50 human and 50 non-human samples (Table 1), initial
memberships 0.8-1.0 / 0-0.2, eqs 7-8 until the centres converge, m = 1.6, threshold 0.51.
``default`` is the variant that measured best (see ``TrainingMethod`` and the README).

Everything is seeded, the data are read in sorted order and the model files carry no date,
so the documented command reproduces the files byte for byte.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from service.core.config import DetectorConfig
from service.core.detector import segment_frame
from service.core.fcm import FuzzyCMeans
from service.core.features import silhouette_shape_features
from service.core.loading import (
    MODES,
    Mode,
    config_for_mode,
    default_models_dir,
    shape_model_path,
    source_models_dir,
)
from service.core.models import SHAPE_FORMAT, ClassifierModel, save_model, shape_feature_spec

__all__ = [
    "Sample",
    "TrainingMethod",
    "cross_validate",
    "depth_domain_samples",
    "fit_shape_model",
    "silhouette_samples",
    "train_command",
]

Progress = Callable[[str, int, int], None]


class Classifier(Protocol):
    """What cross-validation needs of a fitted model (``ClassifierModel`` is one)."""

    def membership(self, features: np.ndarray) -> np.ndarray: ...


def _quiet(stage: str, done: int, total: int) -> None:
    return None


def print_progress(stage: str, done: int, total: int) -> None:
    """Progress on stderr, at most every 10 %."""
    step = max(total // 10, 1)
    if done == total or done % step == 0:
        print(f"[train] {stage}: {done}/{total}", file=sys.stderr, flush=True)


@dataclass(frozen=True)
class Sample:
    """Shape features of one silhouette or depth domain, with its label and where it came from."""

    features: np.ndarray
    is_human: bool
    source: str
    group: str
    kind: str  # "silhouette" or "depth"
    frame: str = ""  # depth: the scene it was segmented from
    person: int = -1  # depth: the labelled person it matches (IoU >= 0.5), -1 for none


@dataclass(frozen=True)
class DepthFrame:
    """A labelled depth frame as the person-level report counts it: how many persons a
    detector must find in it (the partial ones are don't care) and whether it shows nobody."""

    name: str
    group: str
    required_persons: tuple[int, ...]
    negative: bool


@dataclass(frozen=True)
class TrainingMethod:
    """How the FCM centres are learned from labelled features.

    ``per_class`` caps the samples of each class (the paper: 50 + 50).  With one prototype per
    class, the two centres come from FCM with c = 2 started from the paper's initial
    memberships: ``update`` ``converge`` runs eqs 7-8 until the centres converge, ``single``
    applies eq 7 once; ``balance`` weights both classes equally in eq 7.  With more prototypes,
    each class is clustered on its own by FCM with ``prototype_fuzziness`` (an m near 1: with
    m = 1.6 the prototypes of 80-dimensional data collapse onto the class mean, measured) and
    all centres classify together (a sample's human membership is the sum of its eq-8
    memberships to the human centres).  ``threshold`` is ``"paper"`` (0.51), ``"best"`` (the
    cross-validated optimum of balanced accuracy over all samples) or ``"persons"`` (the
    cross-validated optimum of :func:`best_person_threshold` over the depth frames).
    """

    name: str
    per_class: int | None = None
    update: str = "converge"
    balance: bool = False
    human_prototypes: int = 1
    non_human_prototypes: int = 1
    prototype_fuzziness: float = 1.1
    threshold: str = "paper"  # "paper" (0.51), "best" (domains) or "persons" (person level)

    @classmethod
    def paper(cls) -> TrainingMethod:
        return cls(name="paper", per_class=50, update="converge")


PAPER_THRESHOLD = DetectorConfig().human_threshold  # 0.51, §6.2


# --------------------------------------------------------------------------------------------
# samples
# --------------------------------------------------------------------------------------------


def head_and_shoulders(mask: np.ndarray, fraction: float) -> np.ndarray:
    """The top ``fraction`` of a silhouette's height: a person cut by the lower image border or
    seen close up (the paper's Fig. 9(c) failure)."""
    rows = np.flatnonzero(mask.any(axis=1))
    cut = rows[0] + round(fraction * (rows[-1] - rows[0] + 1))
    out = mask.copy()
    out[cut:] = False
    return out


def silhouette_samples(
    root: Path,
    config: DetectorConfig,
    *,
    crops: Sequence[float] = (),
    progress: Progress = _quiet,
) -> list[Sample]:
    """Features of the real silhouettes: PennFudan (human; plus head-and-shoulders crops at the
    given height fractions), MPEG-7 non-human classes and mOSD objects (non-human)."""
    from service.datasets import mosd_object_silhouettes, mpeg7_silhouettes, pennfudan_silhouettes

    silhouettes = pennfudan_silhouettes(root) + mpeg7_silhouettes(root) + mosd_object_silhouettes(root)
    samples: list[Sample] = []
    for n, silhouette in enumerate(silhouettes, 1):
        group = silhouette.source.split("#")[0]
        masks = [(silhouette.mask, silhouette.source)]
        if silhouette.is_human:
            masks += [
                (head_and_shoulders(silhouette.mask, f), f"{silhouette.source}@top{f:g}") for f in crops
            ]
        for mask, source in masks:
            try:
                features, _ = silhouette_shape_features(mask, config)
            except ValueError:
                continue  # a silhouette too small to have a contour
            samples.append(Sample(features, silhouette.is_human, source, group, "silhouette"))
        progress("silhouettes", n, len(silhouettes))
    return samples


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


def depth_domain_samples(root: Path, config: DetectorConfig, *, progress: Progress = _quiet) -> list[Sample]:
    """Features of every gated domain segmented from the real depth frames (see :func:`depth_set`)."""
    return depth_set(root, config, progress=progress)[0]


def depth_set(
    root: Path, config: DetectorConfig, *, progress: Progress = _quiet
) -> tuple[list[Sample], list[DepthFrame]]:
    """The gated domains of every labelled real depth frame (``labelled_depth_scenes``: PCL, UvA,
    uc3m, skeltrack, the negatives; not the rendered ones), segmented as the detector does
    (the floor fitted where none is given, person candidates, the size gate and the person
    checks of ``config``), and the frames themselves.

    A domain is human when its mask overlaps a labelled person with IoU >= 0.5 and non-human
    when it overlaps none; a domain on a partial person (``PersonBox.partial``: head and
    shoulders not both in depth) is left out.  Each sample's ``group`` is its scene's
    cross-validation group (the same people or scene share one: ``scene_group``).
    """
    from service.datasets import labelled_depth_scenes

    scenes = [s for s in labelled_depth_scenes(root) if not s.synthetic]
    samples: list[Sample] = []
    frames: list[DepthFrame] = []
    for n, scene in enumerate(scenes, 1):
        frame = scene.load()
        seg = segment_frame(frame, config)
        persons = scene.persons(frame.depth)
        frames.append(
            DepthFrame(
                scene.name,
                scene.group,
                tuple(k for k, p in enumerate(persons) if not p.partial),
                negative=not persons,
            )
        )
        for index in (int(i) for i in seg.gated):
            x0, y0, x1, y1 = seg.box(index)
            mask = seg.domain_mask(index)
            full = np.zeros(frame.shape, dtype=bool)
            full[y0 : y1 + 1, x0 : x1 + 1] = mask
            overlaps = [_iou(full, p.mask) for p in persons]
            best = int(np.argmax(overlaps)) if overlaps else -1
            is_human = best >= 0 and overlaps[best] >= 0.5
            if is_human and persons[best].partial:
                continue
            try:
                features, _ = seg.shape_features(index, mask, config)
            except ValueError:
                continue
            samples.append(
                Sample(
                    features,
                    is_human,
                    f"{scene.name}#{index}",
                    scene.group,
                    "depth",
                    frame=scene.name,
                    person=best if is_human else -1,
                )
            )
        progress("depth scenes", n, len(scenes))
    return samples, frames


# --------------------------------------------------------------------------------------------
# fitting
# --------------------------------------------------------------------------------------------


def _prototypes(X: np.ndarray, k: int, m: float, rng: np.random.Generator) -> np.ndarray:
    """``k`` FCM centres of one class's samples (the class mean when ``k`` is 1)."""
    if k == 1:
        return X.mean(axis=0, keepdims=True)
    if len(X) < k:
        raise ValueError(f"cannot learn {k} prototypes from {len(X)} samples")
    return FuzzyCMeans(k, m=m, tol=1e-5, max_iter=1000, random_state=rng).fit(X).cluster_centers_


def fit_shape_model(
    X: np.ndarray,
    y: np.ndarray,
    config: DetectorConfig,
    method: TrainingMethod,
    *,
    seed: int = 0,
    threshold: float = PAPER_THRESHOLD,
    name: str = "shape",
    provenance: dict[str, Any] | None = None,
) -> ClassifierModel:
    """FCM centres for human (class 0) and non-human (class 1) from features ``X`` and labels
    ``y`` (True = human), by ``method``."""
    rng = np.random.default_rng(seed)
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=bool)
    if y.all() or not y.any():
        raise ValueError("training needs both human and non-human samples")
    if method.per_class is not None:
        keep = np.sort(
            np.concatenate(
                [rng.permutation(np.flatnonzero(y == label))[: method.per_class] for label in (True, False)]
            )
        )
        X, y = X[keep], y[keep]
    labels = np.where(y, 0, 1)
    m = config.shape_fuzziness
    if method.human_prototypes == method.non_human_prototypes == 1:
        weights = None
        if method.balance:
            counts = np.bincount(labels, minlength=2).astype(np.float64)
            weights = (len(labels) / (2 * counts))[labels]
        fcm = FuzzyCMeans(2, m=m, max_iter=1000, update=method.update, random_state=rng)  # type: ignore[arg-type]
        fcm.fit(X, labels, sample_weight=weights)
        centres, cluster_classes = fcm.cluster_centers_, np.array([0, 1])
    else:
        per_class = [
            _prototypes(X[labels == c], k, method.prototype_fuzziness, rng)
            for c, k in ((0, method.human_prototypes), (1, method.non_human_prototypes))
        ]
        centres = np.vstack(per_class)
        cluster_classes = np.repeat([0, 1], [len(c) for c in per_class])
    return ClassifierModel(
        format=SHAPE_FORMAT,
        name=name,
        feature=shape_feature_spec(config),
        fuzziness=m,
        threshold=float(threshold),
        classes=("human", "non-human"),
        cluster_classes=cluster_classes,
        centres=centres,
        provenance=provenance or {},
    )


# --------------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scores:
    """The paper's metrics (§6.2) at one threshold, with counts."""

    threshold: float
    accuracy: float
    true_human: float
    true_non_human: float
    n_human: int
    n_non_human: int

    @classmethod
    def at(cls, membership: np.ndarray, is_human: np.ndarray, threshold: float) -> Scores:
        said_human = membership >= threshold
        n_h, n_n = int(is_human.sum()), int((~is_human).sum())
        tp, tn = int((said_human & is_human).sum()), int((~said_human & ~is_human).sum())
        return cls(
            threshold=float(threshold),
            accuracy=(tp + tn) / max(n_h + n_n, 1),
            true_human=tp / n_h if n_h else float("nan"),
            true_non_human=tn / n_n if n_n else float("nan"),
            n_human=n_h,
            n_non_human=n_n,
        )


THRESHOLDS = np.round(np.arange(0.01, 1.0, 0.01), 2)


def best_threshold(membership: np.ndarray, is_human: np.ndarray) -> float:
    """The threshold of highest balanced accuracy ((TH + TNH) / 2), ties to the one nearest 0.51.

    Balanced rather than plain accuracy, because the real sets hold several times more
    non-human than human samples (§6.2's accuracy would reward calling everything non-human).
    """
    scores = [Scores.at(membership, is_human, t) for t in THRESHOLDS]
    balanced = np.array([(s.true_human + s.true_non_human) / 2 for s in scores])
    candidates = THRESHOLDS[balanced >= balanced.max() - 1e-12]
    return float(candidates[np.argmin(np.abs(candidates - PAPER_THRESHOLD))])


@dataclass(frozen=True)
class PersonScores:
    """The person-level figures at one threshold: required persons detected (a human sample
    matching them said human) and false humans (non-human samples said human), on the frames
    without people and on the others."""

    threshold: float
    detected: int
    required: int
    false_on_negative: int
    negative_frames: int
    false_on_positive: int
    positive_frames: int

    @property
    def true_human(self) -> float:
        return self.detected / self.required if self.required else float("nan")

    @property
    def false_per_negative_frame(self) -> float:
        return self.false_on_negative / self.negative_frames if self.negative_frames else float("nan")

    @classmethod
    def at(
        cls,
        membership: np.ndarray,
        samples: Sequence[Sample],
        frames: Sequence[DepthFrame],
        threshold: float,
        *,
        family: str | None = None,
    ) -> PersonScores:
        """The figures at ``threshold``; with ``family``, over that data family's frames only."""
        if family is not None:
            from service.datasets import scene_family

            frames = [f for f in frames if scene_family(f.name) == family]
            names = {f.name for f in frames}
            keep = np.array([s.frame in names for s in samples], dtype=bool)
            samples = [s for s, k in zip(samples, keep, strict=True) if k]
            membership = membership[keep]
        said = membership >= threshold
        negative = {f.name for f in frames if f.negative}
        required = {(f.name, k) for f in frames for k in f.required_persons}
        detected = {(s.frame, s.person) for s, h in zip(samples, said, strict=True) if h and s.is_human}
        false = [s.frame for s, h in zip(samples, said, strict=True) if h and not s.is_human]
        return cls(
            threshold=float(threshold),
            detected=len(detected & required),
            required=len(required),
            false_on_negative=sum(f in negative for f in false),
            negative_frames=len(negative),
            false_on_positive=sum(f not in negative for f in false),
            positive_frames=len(frames) - len(negative),
        )


def best_person_threshold(
    membership: np.ndarray, samples: Sequence[Sample], frames: Sequence[DepthFrame]
) -> float:
    """The threshold of highest true human minus false humans per negative frame (persons found,
    both rates in [0, 1] for a detector making at most one false human a frame), ties to the one
    nearest 0.51."""
    scores = [PersonScores.at(membership, samples, frames, t) for t in THRESHOLDS]
    value = np.array([s.true_human - s.false_per_negative_frame for s in scores])
    candidates = THRESHOLDS[value >= np.nanmax(value) - 1e-12]
    return float(candidates[np.argmin(np.abs(candidates - PAPER_THRESHOLD))])


def _folds(groups: Sequence[str], n_folds: int, seed: int) -> np.ndarray:
    """Fold index of every sample; samples of one group (image or scene) share a fold."""
    unique = sorted(set(groups))
    order = np.random.default_rng(seed).permutation(len(unique))
    fold_of_group = {unique[g]: i % n_folds for i, g in enumerate(order)}
    return np.array([fold_of_group[g] for g in groups])


def cross_validate(
    samples: Sequence[Sample],
    config: DetectorConfig,
    method: TrainingMethod,
    *,
    n_folds: int = 5,
    seed: int = 0,
    extra_training: Sequence[Sample] = (),
    fit: Callable[..., Classifier] | None = None,
) -> np.ndarray:
    """Out-of-fold human memberships of ``samples`` (grouped folds); each fold's model also
    learns from ``extra_training``.  ``fit`` (the signature of ``fit_shape_model``, which is
    the default) lets ``bench/ablation_shape.py`` measure classifiers the model files cannot
    hold, under the same folds."""
    fit = fit or fit_shape_model
    X = np.array([s.features for s in samples])
    y = np.array([s.is_human for s in samples])
    folds = _folds([s.group for s in samples], n_folds, seed)
    X_extra = np.array([s.features for s in extra_training]).reshape(len(extra_training), X.shape[1])
    y_extra = np.array([s.is_human for s in extra_training], dtype=bool)
    membership = np.zeros(len(samples))
    for fold in range(n_folds):
        test = folds == fold
        if not test.any():
            continue
        model = fit(
            np.vstack([X[~test], X_extra]),
            np.concatenate([y[~test], y_extra]),
            config,
            method,
            seed=seed + fold,
        )
        membership[test] = model.membership(X[test])
    return membership


# --------------------------------------------------------------------------------------------
# the command
# --------------------------------------------------------------------------------------------

# 20 + 20 prototypes and the person-level threshold: measured against 20 + 60, 40 + 40, 30 + 30
# (depth samples weighted 3) and 10 + 10 with the person checks in the gate, cross-validated by
# scene and person (docs/quality.md).  With the checks, few non-human domains reach the
# classifier, and 20 + 60 prototypes' prior towards non-human cost a third of the people.
DEFAULT_METHOD = TrainingMethod(
    name="default", human_prototypes=20, non_human_prototypes=20, threshold="persons"
)
HEAD_AND_SHOULDER_CROPS = (0.35, 0.5)


@dataclass
class ModeReport:
    mode: str
    method: dict[str, Any]
    rows: dict[str, dict[str, Any]] = field(default_factory=dict)
    persons: dict[str, dict[str, Any]] = field(default_factory=dict)
    families: dict[str, dict[str, Any]] = field(default_factory=dict)  # person level, model's threshold


def _data_provenance(root: Path) -> list[str]:
    return [
        "pennfudanped (PennFudan pedestrian masks, research use)",
        "mpeg7_shape1_partB (MPEG-7 CE-Shape-1 non-human classes, research use)",
        "pcl_data_repo_samples (person.pcd, room negatives, mOSD object masks, BSD-3)",
        "pcl_kinect_scenes (BSD-3), open3d_rgbd_samples (real frames only), uva_cv2_3dframes_head",
        "uc3m_people_rgbd (NiTE person masks, LGPL-3.0), skeltrack_depth (LGPL-3.0)",
        "person boxes: service/person_boxes.json, service/person_boxes_uc3m_skeltrack.json",
    ]


def evaluate_and_train(
    root: Path,
    mode: Mode,
    *,
    seed: int,
    n_folds: int,
    progress: Progress,
) -> tuple[ClassifierModel, ModeReport]:
    """Cross-validate ``mode`` on the silhouettes and on the depth domains (folds grouped by
    scene and person), then train its model."""
    config = config_for_mode(mode)
    method = TrainingMethod.paper() if mode == "paper" else DEFAULT_METHOD
    crops = () if mode == "paper" else HEAD_AND_SHOULDER_CROPS
    silhouettes = silhouette_samples(root, config, crops=crops, progress=progress)
    depth, frames = depth_set(root, config, progress=progress)
    report = ModeReport(mode=mode, method=asdict(method))
    # The crops of a silhouette are training data, never test data.
    real_silhouettes = [s for s in silhouettes if "@top" not in s.source]
    crops_only = [s for s in silhouettes if "@top" in s.source]
    sets = {
        "silhouettes": (real_silhouettes, list(depth) + crops_only),
        "depth domains": (depth, silhouettes),
    }
    depth_membership = np.zeros(0)
    for set_name, (tested, extra) in sets.items():
        membership = cross_validate(tested, config, method, n_folds=n_folds, seed=seed, extra_training=extra)
        is_human = np.array([s.is_human for s in tested])
        best = best_threshold(membership, is_human)
        report.rows[set_name] = {
            "at_0.51": asdict(Scores.at(membership, is_human, PAPER_THRESHOLD)),
            "at_best": asdict(Scores.at(membership, is_human, best)),
        }
        if set_name == "depth domains":
            depth_membership = membership
        progress(f"cross-validated {set_name}", 1, 1)
    person_best = best_person_threshold(depth_membership, depth, frames)
    everything = list(silhouettes) + list(depth)
    X = np.array([s.features for s in everything])
    y = np.array([s.is_human for s in everything])
    if method.threshold == "best":
        pooled = cross_validate(everything, config, method, n_folds=n_folds, seed=seed)
        threshold = best_threshold(pooled, y)
    elif method.threshold == "persons":
        threshold = person_best
    else:
        threshold = PAPER_THRESHOLD
    report.persons = {
        f"at_{t:.2f}": asdict(PersonScores.at(depth_membership, depth, frames, t))
        for t in sorted({PAPER_THRESHOLD, person_best, threshold})
    }
    from service.datasets import scene_family

    report.families = {
        family: asdict(PersonScores.at(depth_membership, depth, frames, threshold, family=family))
        for family in sorted({scene_family(f.name) for f in frames})
    }
    provenance = {
        "data": _data_provenance(root),
        "counts": {
            "human": int(y.sum()),
            "non_human": int((~y).sum()),
            "silhouettes": len(silhouettes),
            "depth_domains": len(depth),
            "depth_frames": len(frames),
            "used_per_class": method.per_class,
        },
        "method": asdict(method),
        "head_and_shoulder_crops": list(crops),
        "threshold": {
            "paper": "0.51 (paper §6.2)",
            "best": "best cross-validated balanced accuracy",
            "persons": "best cross-validated true human minus false humans per negative frame",
        }[method.threshold],
        "command": f"fcm-people train --seed {seed} --folds {n_folds}",
        "seed": seed,
    }
    model = fit_shape_model(
        X, y, config, method, seed=seed, threshold=threshold, name=mode, provenance=provenance
    )
    return model, report


def format_report(reports: Iterable[ModeReport]) -> str:
    lines = [
        "| mode | evaluated on | threshold | accuracy | true human | true non-human | humans | non-humans |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for report in reports:
        for set_name, row in report.rows.items():
            for key in ("at_0.51", "at_best"):
                s = row[key]
                lines.append(
                    f"| {report.mode} | {set_name} | {s['threshold']:.2f} | {100 * s['accuracy']:.1f} % | "
                    f"{100 * s['true_human']:.1f} % | {100 * s['true_non_human']:.1f} % | "
                    f"{s['n_human']} | {s['n_non_human']} |"
                )
    lines += [
        "",
        "| mode | threshold | persons detected | true human | false humans on frames without people "
        "| per such frame | false humans on frames with people |",
        "|---|---|---|---|---|---|---|",
    ]
    for report in reports:
        for p in report.persons.values():
            lines.append(
                f"| {report.mode} | {p['threshold']:.2f} | {p['detected']} of {p['required']} | "
                f"{100 * p['detected'] / max(p['required'], 1):.1f} % | {p['false_on_negative']} in "
                f"{p['negative_frames']} | {p['false_on_negative'] / max(p['negative_frames'], 1):.3f} | "
                f"{p['false_on_positive']} in {p['positive_frames']} |"
            )
    lines += [
        "",
        "| mode | data family | threshold | persons detected | false humans on frames without people "
        "| false humans on frames with people |",
        "|---|---|---|---|---|---|",
    ]
    for report in reports:
        for family, p in report.families.items():
            lines.append(
                f"| {report.mode} | {family} | {p['threshold']:.2f} | {p['detected']} of {p['required']} | "
                f"{p['false_on_negative']} in {p['negative_frames']} | "
                f"{p['false_on_positive']} in {p['positive_frames']} |"
            )
    return "\n".join(lines)


def train_command(args: argparse.Namespace) -> int:
    from service.datasets import data_root

    root = data_root(args.data)
    checkout = source_models_dir()
    if args.out is None and checkout is None and not getattr(args, "report_only", False):
        raise ValueError(
            "--out DIR is required outside a source checkout (the installed models are read only)"
        )
    out = Path(args.out) if args.out else (checkout or default_models_dir())
    reports = []
    for mode in MODES:
        model, report = evaluate_and_train(
            root, mode, seed=args.seed, n_folds=args.folds, progress=print_progress
        )
        reports.append(report)
        if not args.report_only:
            save_model(model, shape_model_path(out, mode))
            print(
                f"[train] wrote {shape_model_path(out, mode)} (threshold {model.threshold:.2f})",
                file=sys.stderr,
            )
    print(format_report(reports))
    if not args.report_only:
        (out / "shape-report.json").write_text(json.dumps([asdict(r) for r in reports], indent=1) + "\n")
    return 0
