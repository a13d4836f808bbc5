"""Finding and loading the model files a detector runs with.

A model directory holds ``shape-<mode>.json`` (one per pipeline variant), optionally
``target-default.json`` (a single target colour model, the one-target layout) and
``targets/<name>.json``: the named target profiles enrolled at run time (``service.targets``),
every one of which is loaded.  A profile whose file name is not a valid target name, whose
``name`` differs from its file name, or which does not match the colour feature extractor stops
the start-up with a message naming the file.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Literal

from .config import DetectorConfig
from .detector import Detector
from .models import SHAPE_FORMAT, TARGET_FORMAT, ClassifierModel, ModelError, load_model

__all__ = [
    "MODES",
    "TARGETS_DIR",
    "TARGET_NAME_PATTERN",
    "Mode",
    "default_models_dir",
    "load_detector",
    "load_target_profiles",
    "shape_model_path",
    "targets_dir",
]

TARGETS_DIR = "targets"
TARGET_NAME_PATTERN = re.compile(r"[a-z0-9_-]{1,64}")
"""A target's name: 1-64 lower-case letters, digits, ``_`` or ``-`` (it is also the file name)."""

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


def targets_dir(models_dir: Path) -> Path:
    return models_dir / TARGETS_DIR


def load_target_profiles(models_dir: str | Path) -> dict[str, ClassifierModel]:
    """Every ``targets/<name>.json`` of ``models_dir``, by name (none when the folder is absent)."""
    folder = targets_dir(Path(models_dir))
    profiles: dict[str, ClassifierModel] = {}
    if not folder.is_dir():
        return profiles
    for path in sorted(folder.glob("*.json")):
        name = path.stem
        if not TARGET_NAME_PATTERN.fullmatch(name):
            raise ModelError(f"{path}: {name!r} is not a target name ({TARGET_NAME_PATTERN.pattern})")
        model = load_model(path, expected_format=TARGET_FORMAT)
        if model.name != name:
            raise ModelError(f"{path}: the profile is named {model.name!r}, its file {name!r}")
        profiles[name] = model
    return profiles


def load_detector(
    models_dir: str | Path | None = None,
    *,
    mode: Mode = "default",
    target: str | Path | None = None,
) -> Detector:
    """A detector with the shape model of ``mode`` from ``models_dir``, an optional target model
    file (``target-default.json`` in ``models_dir`` is used when present and ``target`` is None)
    and every target profile of ``models_dir/targets/``."""
    directory = Path(models_dir) if models_dir is not None else default_models_dir()
    if target is None and (directory / "target-default.json").is_file():
        target = directory / "target-default.json"
    shape = load_model(shape_model_path(directory, mode), expected_format=SHAPE_FORMAT)
    targets: dict[str, ClassifierModel] = {}
    if target is not None:
        fixed = load_model(target, expected_format=TARGET_FORMAT)
        targets[fixed.name] = fixed
    for name, profile in load_target_profiles(directory).items():
        if name in targets:
            raise ModelError(
                f"target {name!r} is both the fixed target file {target} and a profile in "
                f"{targets_dir(directory)}; rename or remove one"
            )
        targets[name] = profile
    return Detector(shape, targets=targets, config=config_for_mode(mode))
