"""Finding and loading the model files a detector runs with.

Two places, kept apart:

- The **model directory** (read only) holds ``shape-<mode>.json`` (one per pipeline variant),
  ``generic_negatives.json`` and optionally ``target-default.json`` (a single fixed target colour
  model).  The shipped one is package data (:func:`default_models_dir`): ``service/models/`` in
  an installed wheel, the repository's ``models/`` in a source checkout or editable install.
- The **state directory** (written at run time, :func:`default_state_dir`) holds
  ``targets/<name>.json``: the target profiles enrolled while the service runs
  (``service.targets``), every one of which is loaded.  Nothing is ever written into the
  model directory or the source tree.

A profile whose file name is not a valid target name, whose ``name`` differs from its file name,
or which does not match the colour feature extractor stops the start-up with a message naming
the file.
"""

from __future__ import annotations

import logging
import os
import re
import sys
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
    "default_state_dir",
    "load_detector",
    "load_target_profiles",
    "shape_model_path",
    "source_models_dir",
    "targets_dir",
]

TARGETS_DIR = "targets"
TARGET_NAME_PATTERN = re.compile(r"[a-z0-9_-]{1,64}")
"""A target's name: 1-64 lower-case letters, digits, ``_`` or ``-`` (it is also the file name)."""

Mode = Literal["default", "paper"]
MODES: tuple[Mode, ...] = ("default", "paper")


log = logging.getLogger(__name__)

_PACKAGE_MODELS = Path(__file__).resolve().parents[1] / "models"  # service/models/ in a wheel
_CHECKOUT_MODELS = Path(__file__).resolve().parents[2] / "models"  # the repository's models/


def source_models_dir() -> Path | None:
    """The repository's ``models/`` when running from a source checkout (or an editable
    install), else None."""
    return _CHECKOUT_MODELS if (_CHECKOUT_MODELS / "shape-default.json").is_file() else None


def default_models_dir() -> Path:
    """The shipped models: ``$FCM_PEOPLE_MODELS`` if set, else the package data
    (``service/models/`` of an installed wheel), else the repository's ``models/``."""
    env = os.environ.get("FCM_PEOPLE_MODELS")
    if env:
        return Path(env)
    if (_PACKAGE_MODELS / "shape-default.json").is_file():
        return _PACKAGE_MODELS
    return source_models_dir() or _PACKAGE_MODELS


def default_state_dir() -> Path:
    """Where the service keeps what it learns: ``$FCM_PEOPLE_STATE_DIR`` if set, else the
    platform's per-user state folder: ``$XDG_STATE_HOME/fcm-people`` (``~/.local/state/fcm-people``)
    on Linux and other Unix, ``~/Library/Application Support/fcm-people`` on macOS,
    ``%LOCALAPPDATA%\\fcm-people`` on Windows.  The Docker image sets ``/var/lib/fcm-people``."""
    env = os.environ.get("FCM_PEOPLE_STATE_DIR")
    if env:
        return Path(env)
    home = Path.home()
    if sys.platform == "win32":
        return Path(os.environ.get("LOCALAPPDATA") or home / "AppData" / "Local") / "fcm-people"
    if sys.platform == "darwin":
        return home / "Library" / "Application Support" / "fcm-people"
    return Path(os.environ.get("XDG_STATE_HOME") or home / ".local" / "state") / "fcm-people"


def config_for_mode(mode: Mode) -> DetectorConfig:
    if mode == "paper":
        return DetectorConfig.paper()
    if mode == "default":
        return DetectorConfig()
    raise ValueError(f"mode must be one of {MODES}, got {mode!r}")


def shape_model_path(models_dir: Path, mode: Mode) -> Path:
    return models_dir / f"shape-{mode}.json"


def targets_dir(state_dir: Path) -> Path:
    """The folder of the enrolled target profiles in ``state_dir``."""
    return state_dir / TARGETS_DIR


def load_target_profiles(state_dir: str | Path) -> dict[str, ClassifierModel]:
    """Every ``targets/<name>.json`` of ``state_dir``, by name (none when the folder is absent)."""
    folder = targets_dir(Path(state_dir))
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
    state_dir: str | Path | None = None,
) -> Detector:
    """A detector with the shape model of ``mode`` from ``models_dir``, an optional target model
    file (``target-default.json`` in ``models_dir`` is used when present and ``target`` is None)
    and, when ``state_dir`` is given, every target profile of ``state_dir/targets/``."""
    directory = Path(models_dir) if models_dir is not None else default_models_dir()
    stray = targets_dir(directory)
    if stray.is_dir() and any(stray.glob("*.json")) and (state_dir is None or Path(state_dir) != directory):
        log.warning(
            "%s holds target profiles that are not read: enrolled targets live in the state "
            "directory's targets/ (%s); move them there",
            stray,
            "not used here" if state_dir is None else targets_dir(Path(state_dir)),
        )
    if target is None and (directory / "target-default.json").is_file():
        target = directory / "target-default.json"
    shape = load_model(shape_model_path(directory, mode), expected_format=SHAPE_FORMAT)
    targets: dict[str, ClassifierModel] = {}
    if target is not None:
        fixed = load_model(target, expected_format=TARGET_FORMAT)
        targets[fixed.name] = fixed
    profiles = {} if state_dir is None else load_target_profiles(state_dir)
    for name, profile in profiles.items():
        if name in targets:
            raise ModelError(
                f"target {name!r} is both the fixed target file {target} and a profile in "
                f"{targets_dir(Path(state_dir or '.'))}; rename or remove one"
            )
        targets[name] = profile
    return Detector(shape, targets=targets, config=config_for_mode(mode))
