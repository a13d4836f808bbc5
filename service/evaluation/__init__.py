"""Evaluation the paper's way (§6.2, Table 3, Fig. 8) on labelled data sets.

- :mod:`~service.evaluation.layout`: the on-disk layout of labelled RGB-D frames and silhouettes;
- :mod:`~service.evaluation.build`: adapters building such sets from ``../shared/data``;
- :mod:`~service.evaluation.metrics`: IoU matching, the four metrics, the curves, stage attribution;
- :mod:`~service.evaluation.run`: running a detector over a set and writing the report;
- :mod:`~service.evaluation.cli`: ``fcm-people evaluate`` and ``fcm-people dataset build``.
"""

from .cli import add_dataset_parser, add_evaluate_parser, dataset_command, evaluate_command
from .layout import DatasetError, read_rgbd_dataset, read_silhouette_set, write_rgbd_dataset
from .metrics import PaperMetrics, attribute_person, greedy_match, paper_metrics
from .run import evaluate_frame, evaluate_rgbd, write_rgbd_report

__all__ = [
    "DatasetError",
    "PaperMetrics",
    "add_dataset_parser",
    "add_evaluate_parser",
    "attribute_person",
    "dataset_command",
    "evaluate_command",
    "evaluate_frame",
    "evaluate_rgbd",
    "greedy_match",
    "paper_metrics",
    "read_rgbd_dataset",
    "read_silhouette_set",
    "write_rgbd_dataset",
    "write_rgbd_report",
]
