"""The ``evaluate`` and ``dataset`` sub-commands (wired into ``fcm-people`` by ``service/cli.py``).

fcm-people evaluate DATASET [--pipeline default|paper] [--models DIR] [--target FILE] [--out DIR]
fcm-people dataset build OUT [--data DIR] [--set rgbd|silhouettes|all]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from service.cli_arguments import add_model_arguments

__all__ = ["add_dataset_parser", "add_evaluate_parser", "dataset_command", "evaluate_command"]


def add_evaluate_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``evaluate DATASET`` to a sub-parser set; the handler is ``args.handler``."""
    evaluate = subparsers.add_parser(
        "evaluate",
        help="the paper's metrics (§6.2) and Fig. 8 curves on a labelled data set",
        description="Evaluate on a labelled data set (a folder with dataset.json, see "
        "service/evaluation/layout.py): matches gated domains to labelled persons (mask IoU >= 0.5, "
        "greedy), prints accuracy, true human, true specific person and true non-human with counts, "
        "attributes each missed person to its stage, and writes metrics.json, frames.csv, persons.csv, "
        "domains.csv and the accuracy-threshold curves (CSV + PNG). On a silhouette set, the shape "
        "detector alone, cross-validated as 'fcm-people train' does.",
    )
    evaluate.add_argument("dataset", help="data set folder (holding dataset.json)")
    add_model_arguments(evaluate)
    evaluate.add_argument("--out", help="where to write the results (default: DATASET/evaluation/MODE)")
    evaluate.add_argument("--folds", type=int, default=5, help="cross-validation folds (silhouette sets)")
    evaluate.add_argument("--seed", type=int, default=0, help="cross-validation seed (silhouette sets)")
    evaluate.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    evaluate.set_defaults(handler=evaluate_command)
    return evaluate


def add_dataset_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``dataset build OUT``: labelled sets from ../shared/data into OUT (never the repository)."""
    dataset = subparsers.add_parser(
        "dataset",
        help="build labelled data sets from ../shared/data",
        description="Build labelled sets in the evaluation layout from the shared data: OUT/rgbd "
        "(real depth frames with person masks from service/person_boxes.json, negatives, mOSD scenes) "
        "and OUT/silhouettes (Penn-Fudan, MPEG-7, mOSD masks). OUT must lie outside the repository.",
    )
    actions = dataset.add_subparsers(dest="dataset_action", required=True)
    build = actions.add_parser("build", help="write OUT/rgbd and OUT/silhouettes")
    build.add_argument("out", help="output folder (outside the repository)")
    build.add_argument("--data", help="data directory (default: $FCM_PEOPLE_DATA or ../shared/data)")
    build.add_argument("--set", choices=["rgbd", "silhouettes", "all"], default="all", help="which set")
    build.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    build.set_defaults(handler=dataset_command)
    return dataset


def evaluate_command(args: argparse.Namespace) -> int:
    from service.core.loading import default_models_dir, load_detector, shape_model_path
    from service.core.models import SHAPE_FORMAT, load_model

    from .layout import RGBD_FORMAT, SILHOUETTE_FORMAT, dataset_format, read_rgbd_dataset, read_silhouette_set
    from .run import evaluate_rgbd, evaluate_silhouettes, summary_lines, write_rgbd_report

    root = Path(args.dataset)
    kind = dataset_format(root)
    out = Path(args.out) if args.out else root / "evaluation" / args.mode
    progress = not args.no_progress
    if kind == SILHOUETTE_FORMAT:
        models = Path(args.models) if args.models else default_models_dir()
        model = load_model(shape_model_path(models, args.mode), expected_format=SHAPE_FORMAT)
        lines = evaluate_silhouettes(
            read_silhouette_set(root),
            args.mode,
            out,
            threshold=model.threshold,
            n_folds=args.folds,
            seed=args.seed,
            progress=progress,
        )
    elif kind == RGBD_FORMAT:
        dataset = read_rgbd_dataset(root)
        detector = load_detector(args.models, mode=args.mode, target=args.target)
        evaluation = evaluate_rgbd(dataset, detector, mode=args.mode, progress=progress)
        write_rgbd_report(evaluation, out)
        lines = summary_lines(evaluation)
    else:
        raise ValueError(
            f"{root}: unknown data set format {kind!r} (expected {RGBD_FORMAT!r} or {SILHOUETTE_FORMAT!r})"
        )
    print("\n".join(lines))
    print(f"wrote {out}/", file=sys.stderr)
    return 0


def dataset_command(args: argparse.Namespace) -> int:
    from service.datasets import data_root

    from .build import build_rgbd_set, build_silhouette_set, check_outside_repo

    root = data_root(args.data)
    out = check_outside_repo(Path(args.out))
    if args.set in ("rgbd", "all"):
        print(build_rgbd_set(root, out / "rgbd", progress=not args.no_progress))
    if args.set in ("silhouettes", "all"):
        print(build_silhouette_set(root, out / "silhouettes"))
    return 0
