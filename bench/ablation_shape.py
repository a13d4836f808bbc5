"""Which change of the default shape detector buys what, and the variants tried beside it.

Cross-validated (5 grouped folds, the folds of ``fcm-people train --report-only``) true human /
true non-human at 0.51 and at the best threshold, on the real silhouettes and on the domains
segmented from the real depth frames.  Needs ../shared/data.  Prints Markdown tables; takes
several minutes.

    python bench/ablation_shape.py                      # drop-one rows, then the variants
    python bench/ablation_shape.py --placement-seeds 10 # default vs the best candidate, 10 seeds

The first table drops one change of the default at a time.  The second holds the variants tried
against it, within the paper's family (P-type descriptors, FCM memberships).  Variants
that a model file cannot hold (standardised features, nearest prototype per class) and
hard-negative weighting are fitted here through ``cross_validate(fit=...)``: measured, not
shipped.  ``--placement-seeds`` repeats the cross-validation of the default and of the best
candidate with the prototypes' random start shifted (folds unchanged), to tell a change from the
spread of FCM's initialisation.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from service.core.config import DetectorConfig
from service.core.fcm import FuzzyCMeans, class_membership, fcm_membership
from service.core.models import SHAPE_FORMAT, ClassifierModel, shape_feature_spec
from service.datasets import data_root
from service.training import (
    DEFAULT_METHOD,
    HEAD_AND_SHOULDER_CROPS,
    PAPER_THRESHOLD,
    Sample,
    Scores,
    TrainingMethod,
    best_threshold,
    cross_validate,
    depth_domain_samples,
    fit_shape_model,
    silhouette_samples,
)

# The best candidate: better on the silhouettes and not worse on the depth domains in
# cross-validation, but its shipped model calls a domain of a real negative frame human and
# finds one annotated person fewer (tests/test_detector.py), so it was not adopted.
CANDIDATE_METHOD = replace(DEFAULT_METHOD, human_prototypes=30, non_human_prototypes=90)
CANDIDATE_CROPS = (*HEAD_AND_SHOULDER_CROPS, 0.65)

Fit = Callable[..., Any]

_SAMPLES: dict[tuple[DetectorConfig, tuple[float, ...]], tuple[list[Sample], list[Sample]]] = {}


def _samples(config: DetectorConfig, crops: tuple[float, ...]) -> tuple[list[Sample], list[Sample]]:
    key = (config, crops)
    if key not in _SAMPLES:
        root = data_root()
        _SAMPLES[key] = (silhouette_samples(root, config, crops=crops), depth_domain_samples(root, config))
    return _SAMPLES[key]


def figures(
    config: DetectorConfig, method: TrainingMethod, crops: tuple[float, ...], fit: Fit = fit_shape_model
) -> list[Scores]:
    """Scores at 0.51 and at best on the silhouettes, then on the depth domains."""
    silhouettes, depth = _samples(config, crops)
    real = [s for s in silhouettes if "@top" not in s.source]
    crop_samples = [s for s in silhouettes if "@top" in s.source]
    scores = []
    for tested, extra in ((real, depth + crop_samples), (depth, silhouettes)):
        membership = cross_validate(tested, config, method, extra_training=extra, fit=fit)
        is_human = np.array([s.is_human for s in tested])
        scores += [
            Scores.at(membership, is_human, PAPER_THRESHOLD),
            Scores.at(membership, is_human, best_threshold(membership, is_human)),
        ]
    return scores


def _cells(scores: list[Scores]) -> list[str]:
    cells = []
    for at, best in (scores[:2], scores[2:]):
        cells += [
            f"{100 * at.true_human:.1f} / {100 * at.true_non_human:.1f}",
            f"{100 * best.true_human:.1f} / {100 * best.true_non_human:.1f} @ {best.threshold:.2f}",
        ]
    return [*cells, f"{scores[2].n_human}/{scores[2].n_non_human}"]


# --------------------------------------------------------------------------------------------
# variants a model file cannot hold, or that TrainingMethod does not offer
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Standardised:
    """A model trained on standardised features: new samples are standardised the same way."""

    model: ClassifierModel
    mean: np.ndarray
    scale: np.ndarray

    def membership(self, features: np.ndarray) -> np.ndarray:
        return self.model.membership((features - self.mean) / self.scale)


def _mean_and_scale(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    scale = X.std(axis=0)
    return X.mean(axis=0), np.where(scale > 0, scale, 1.0)


def fit_standardised(
    X: np.ndarray, y: np.ndarray, config: DetectorConfig, method: TrainingMethod, **kw: Any
) -> _Standardised:
    """Per-feature standardisation (training mean and standard deviation) before FCM."""
    mean, scale = _mean_and_scale(X)
    return _Standardised(fit_shape_model((X - mean) / scale, y, config, method, **kw), mean, scale)


def _per_class_prototypes(
    X: np.ndarray, y: np.ndarray, method: TrainingMethod, rng: np.random.Generator, weights: np.ndarray
) -> list[np.ndarray]:
    out = []
    for is_human, k in ((True, method.human_prototypes), (False, method.non_human_prototypes)):
        fcm = FuzzyCMeans(k, m=method.prototype_fuzziness, tol=1e-5, max_iter=1000, random_state=rng)
        out.append(fcm.fit(X[y == is_human], sample_weight=weights[y == is_human]).cluster_centers_)
    return out


def _model(centres: list[np.ndarray], config: DetectorConfig) -> ClassifierModel:
    return ClassifierModel(
        format=SHAPE_FORMAT,
        name="variant",
        feature=shape_feature_spec(config),
        fuzziness=config.shape_fuzziness,
        threshold=PAPER_THRESHOLD,
        classes=("human", "non-human"),
        cluster_classes=np.repeat([0, 1], [len(c) for c in centres]),
        centres=np.vstack(centres),
    )


def fit_standardised_placement(
    X: np.ndarray, y: np.ndarray, config: DetectorConfig, method: TrainingMethod, *, seed: int = 0, **kw: Any
) -> ClassifierModel:
    """Prototypes placed on standardised features, mapped back; eq 8 on the raw features."""
    rng = np.random.default_rng(seed)
    mean, scale = _mean_and_scale(X)
    centres = _per_class_prototypes((X - mean) / scale, y, method, rng, np.ones(len(X)))
    return _model([c * scale + mean for c in centres], config)


def hard_negatives(weight: float) -> Fit:
    """Prototypes placed twice: the second time each non-human sample weighs 1 + ``weight`` *
    (1 - its non-human membership under the first prototypes) in eq 7."""

    def fit(
        X: np.ndarray,
        y: np.ndarray,
        config: DetectorConfig,
        method: TrainingMethod,
        *,
        seed: int = 0,
        **kw: Any,
    ) -> ClassifierModel:
        first = fit_shape_model(X, y, config, method, seed=seed)
        per_cluster = fcm_membership(X, first.centres, first.fuzziness)
        non_human = class_membership(per_cluster, first.cluster_classes, 2)[:, 1]
        weights = np.where(y, 1.0, 1.0 + weight * (1.0 - non_human))
        rng = np.random.default_rng(seed + 1_000_003)
        return _model(_per_class_prototypes(X, y, method, rng, weights), config)

    return fit


@dataclass(frozen=True)
class _NearestPrototype:
    """Eq 8 between two distances: each class's nearest prototype (no sum over prototypes)."""

    model: ClassifierModel

    def membership(self, features: np.ndarray) -> np.ndarray:
        d2 = ((features[:, None, :] - self.model.centres[None]) ** 2).sum(axis=-1)
        classes = self.model.cluster_classes
        nearest = np.maximum(np.stack([d2[:, classes == c].min(axis=1) for c in (0, 1)], axis=1), 1e-300)
        ratio = (nearest[:, 0] / nearest[:, 1]) ** (1.0 / (self.model.fuzziness - 1.0))
        return 1.0 / (1.0 + ratio)


def fit_nearest_prototype(
    X: np.ndarray, y: np.ndarray, config: DetectorConfig, method: TrainingMethod, **kw: Any
) -> _NearestPrototype:
    return _NearestPrototype(fit_shape_model(X, y, config, method, **kw))


def shifted_placement(offset: int) -> Fit:
    """``fit_shape_model`` with the prototypes' random start shifted by ``offset`` (folds unchanged)."""

    def fit(*args: Any, seed: int = 0, **kw: Any) -> ClassifierModel:
        return fit_shape_model(*args, seed=seed + offset, **kw)

    return fit


# --------------------------------------------------------------------------------------------
# the tables
# --------------------------------------------------------------------------------------------

Row = tuple[str, DetectorConfig, TrainingMethod, tuple[float, ...], Fit]


def drop_one_rows() -> list[Row]:
    default, paper, f = DetectorConfig(), DetectorConfig.paper(), fit_shape_model
    crops, single = HEAD_AND_SHOULDER_CROPS, TrainingMethod("single", update="single", balance=True)
    return [
        ("default", default, DEFAULT_METHOD, crops, f),
        ("- head-and-shoulder crops", default, DEFAULT_METHOD, (), f),
        ("- 20+60 prototypes (balanced single update)", default, single, crops, f),
        ("- order weighting 1/abs(k)", replace(default, order_weight_power=0.0), DEFAULT_METHOD, crops, f),
        ("- scale normalisation", replace(default, normalised_rows=0), DEFAULT_METHOD, crops, f),
        ("- closed outline (open instead)", replace(default, contour="open"), DEFAULT_METHOD, crops, f),
        (
            "- relaxed gate for domains cut by the border",
            replace(default, min_height_when_cut_m=None, min_width_when_cut_m=None),
            DEFAULT_METHOD,
            crops,
            f,
        ),
        ("paper", paper, TrainingMethod.paper(), (), f),
        ("paper, all data, converge", paper, TrainingMethod("all"), (), f),
    ]


def variant_rows() -> list[Row]:
    d, p, c, f = DetectorConfig(), DEFAULT_METHOD, HEAD_AND_SHOULDER_CROPS, fit_shape_model

    def k(h: int, n: int) -> TrainingMethod:
        return replace(p, human_prototypes=h, non_human_prototypes=n)

    return [
        ("10+30 prototypes", d, k(10, 30), c, f),
        ("30+90 prototypes", d, k(30, 90), c, f),
        ("40+120 prototypes", d, k(40, 120), c, f),
        ("60+180 prototypes", d, k(60, 180), c, f),
        ("20+20 prototypes", d, k(20, 20), c, f),
        ("20+100 prototypes", d, k(20, 100), c, f),
        ("prototype m 1.05", d, replace(p, prototype_fuzziness=1.05), c, f),
        ("prototype m 1.2", d, replace(p, prototype_fuzziness=1.2), c, f),
        ("prototype m 1.3", d, replace(p, prototype_fuzziness=1.3), c, f),
        ("prototype m 1.5", d, replace(p, prototype_fuzziness=1.5), c, f),
        ("classifier m 1.4 (eq 8)", replace(d, shape_fuzziness=1.4), p, c, f),
        ("classifier m 1.8 (eq 8)", replace(d, shape_fuzziness=1.8), p, c, f),
        ("N = 10", replace(d, fourier_order=10), p, c, f),
        ("N = 15", replace(d, fourier_order=15), p, c, f),
        ("N = 30", replace(d, fourier_order=30), p, c, f),
        ("c(k) / abs(k)^0.5", replace(d, order_weight_power=0.5), p, c, f),
        ("c(k) / abs(k)^1.5", replace(d, order_weight_power=1.5), p, c, f),
        ("per-feature standardisation", d, p, c, fit_standardised),
        ("standardised prototype placement only", d, p, c, fit_standardised_placement),
        ("hard-negative weighting 1", d, p, c, hard_negatives(1.0)),
        ("hard-negative weighting 3", d, p, c, hard_negatives(3.0)),
        ("nearest prototype per class", d, p, c, fit_nearest_prototype),
        ("crop 35 % only", d, p, (0.35,), f),
        ("crops 35, 50 and 65 %", d, p, CANDIDATE_CROPS, f),
        ("30+90 and crops 35, 50 and 65 % (best candidate)", d, CANDIDATE_METHOD, CANDIDATE_CROPS, f),
    ]


def print_table(rows: list[Row]) -> None:
    print(
        "| variant | silhouettes TH / TNH at 0.51 | at best "
        "| depth domains TH / TNH at 0.51 | at best | depth humans / non-humans |"
    )
    print("|---|---|---|---|---|---|")
    for name, config, method, crops, fit in rows:
        print(f"| {name} | " + " | ".join(_cells(figures(config, method, crops, fit))) + " |", flush=True)
        print(f"[ablation] {name} done", file=sys.stderr, flush=True)


def print_placement_seeds(n_seeds: int) -> None:
    """Mean and standard deviation over shifted prototype starts, and how often the candidate wins."""
    d = DetectorConfig()
    offsets = [101 * i for i in range(n_seeds)]
    runs = {
        "best candidate": (CANDIDATE_METHOD, CANDIDATE_CROPS),
        "default": (DEFAULT_METHOD, HEAD_AND_SHOULDER_CROPS),
    }
    table = {}
    for name, (method, crops) in runs.items():
        rows = []
        for offset in offsets:
            s = figures(d, method, crops, shifted_placement(offset))
            rows.append(
                [
                    50 * (s[0].true_human + s[0].true_non_human),
                    50 * (s[1].true_human + s[1].true_non_human),
                    100 * s[2].true_human,
                    100 * s[2].true_non_human,
                ]
            )
            print(f"[ablation] {name} seed +{offset} done", file=sys.stderr, flush=True)
        table[name] = np.array(rows)
    print(
        "| over shifted prototype starts | silhouettes balanced at 0.51 | at best "
        "| depth TH at 0.51 | depth TNH at 0.51 |"
    )
    print("|---|---|---|---|---|")
    for name, a in table.items():
        mean, sd = a.mean(axis=0), a.std(axis=0, ddof=1)
        print(
            f"| {name} (mean ± sd) | "
            + " | ".join(f"{m:.2f} ± {s:.2f}" for m, s in zip(mean, sd, strict=True))
            + " |"
        )
    diff = table["best candidate"] - table["default"]
    print(
        f"| candidate better / equal, of {n_seeds} | "
        + " | ".join(f"{int((col > 0).sum())} / {int((col == 0).sum())}" for col in diff.T)
        + " |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--placement-seeds", type=int, default=0, help="only the seed-spread table")
    args = parser.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    if args.placement_seeds:
        print_placement_seeds(args.placement_seeds)
        return
    print_table(drop_one_rows())
    print()
    print_table(variant_rows())


if __name__ == "__main__":
    main()
