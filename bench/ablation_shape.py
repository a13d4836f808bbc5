"""Which change of the default shape detector buys what: each row drops one change.

Cross-validated (5 grouped folds) true human / true non-human at 0.51 and at the best
threshold, on the real silhouettes and on the domains segmented from the real depth frames.
Needs ../shared/data.  Prints a Markdown table; takes a few minutes.

    python bench/ablation_shape.py
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import replace

import numpy as np

from service.core.config import DetectorConfig
from service.datasets import data_root
from service.training import (
    DEFAULT_METHOD,
    HEAD_AND_SHOULDER_CROPS,
    PAPER_THRESHOLD,
    Scores,
    TrainingMethod,
    best_threshold,
    cross_validate,
    depth_domain_samples,
    silhouette_samples,
)


def evaluate(config: DetectorConfig, method: TrainingMethod, crops: tuple[float, ...]) -> list[str]:
    root = data_root()
    silhouettes = silhouette_samples(root, config, crops=crops)
    depth = depth_domain_samples(root, config)
    real = [s for s in silhouettes if "@top" not in s.source]
    crop_samples = [s for s in silhouettes if "@top" in s.source]
    cells = []
    for tested, extra in ((real, depth + crop_samples), (depth, silhouettes)):
        membership = cross_validate(tested, config, method, extra_training=extra)
        is_human = np.array([s.is_human for s in tested])
        at = Scores.at(membership, is_human, PAPER_THRESHOLD)
        best = Scores.at(membership, is_human, best_threshold(membership, is_human))
        cells += [
            f"{100 * at.true_human:.1f} / {100 * at.true_non_human:.1f}",
            f"{100 * best.true_human:.1f} / {100 * best.true_non_human:.1f} @ {best.threshold:.2f}",
            f"{at.n_human}/{at.n_non_human}",
        ]
    return cells


def main() -> None:
    warnings.simplefilter("ignore", RuntimeWarning)
    default = DetectorConfig()
    paper = DetectorConfig.paper()
    single = TrainingMethod("single", update="single", balance=True)
    rows = [
        ("default", default, DEFAULT_METHOD, HEAD_AND_SHOULDER_CROPS),
        ("- head-and-shoulder crops", default, DEFAULT_METHOD, ()),
        ("- 20+60 prototypes (balanced single update)", default, single, HEAD_AND_SHOULDER_CROPS),
        (
            "- order weighting 1/abs(k)",
            replace(default, order_weight_power=0.0),
            DEFAULT_METHOD,
            HEAD_AND_SHOULDER_CROPS,
        ),
        (
            "- scale normalisation",
            replace(default, normalised_rows=0),
            DEFAULT_METHOD,
            HEAD_AND_SHOULDER_CROPS,
        ),
        (
            "- closed outline (open instead)",
            replace(default, contour="open"),
            DEFAULT_METHOD,
            HEAD_AND_SHOULDER_CROPS,
        ),
        (
            "- relaxed gate for domains cut by the border",
            replace(default, min_height_when_cut_m=None, min_width_when_cut_m=None),
            DEFAULT_METHOD,
            HEAD_AND_SHOULDER_CROPS,
        ),
        ("paper", paper, TrainingMethod.paper(), ()),
        ("paper, all data, converge", paper, TrainingMethod("all"), ()),
    ]
    print(
        "| variant | silhouettes TH / TNH at 0.51 | at best | n "
        "| depth domains TH / TNH at 0.51 | at best | n |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, config, method, crops in rows:
        print(f"| {name} | " + " | ".join(evaluate(config, method, crops)) + " |", flush=True)
        print(f"[ablation] {name} done", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
