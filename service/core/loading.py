"""Finding and loading the model files a detector runs with."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from .config import DetectorConfig
from .detector import Detector

__all__ = ["MODES", "Mode", "default_models_dir", "load_detector", "shape_model_path"]

Mode = Literal["default", "paper"]
MODES: tuple[Mode, ...] = ("default", "paper")


def default_models_dir() -> Path:
    """``$FCM_PEOPLE_MODELS``, else the repository's ``models/`` beside the ``service`` package."""
    env = os.environ.get("FCM_PEOPLE_MODELS")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "models"


def config_for_mode(mode: Mode) -> DetectorConfig:
    if mode == "paper":
        return DetectorConfig.paper()
    if mode == "default":
        return DetectorConfig()
    raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def shape_model_path(models_dir: Path, mode: Mode) -> Path:
    return models_dir / f"shape-{mode}.json"


def load_detector(
    models_dir: str | Path | None = None,
    *,
    mode: Mode = "default",
    target: str | Path | None = None,
) -> Detector:
    """A detector with the shape model of ``mode`` from ``models_dir`` and an optional target
    model file (``target-default.json`` in ``models_dir`` is used when present and ``target``
    is None)."""
    directory = Path(models_dir) if models_dir is not None else default_models_dir()
    if target is None and (directory / "target-default.json").is_file():
        target = directory / "target-default.json"
    return Detector.from_files(shape_model_path(directory, mode), target, config=config_for_mode(mode))
