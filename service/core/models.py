"""Model files: trained FCM centres as versioned, human-readable JSON (never pickle).

A model file holds what classification needs and where it came from::

    {
      "format": "fcm-people/shape-model",      # or "fcm-people/target-model"
      "version": 1,
      "name": "default",
      "feature": {...},                          # the feature spec the centres were trained on
      "fuzziness": 1.6,                          # m of eq 8
      "threshold": 0.51,                         # decision threshold on the positive class
      "classes": ["human", "non-human"],         # class 0 is the positive class
      "cluster_classes": [0, 1],                 # class of each centre (several per class allowed)
      "centres": [[...], [...]],
      "provenance": {"data": ..., "counts": ..., "command": ..., "seed": ..., "date": ...}
    }

``ClassifierModel.membership`` is eq 8 against the centres (``fcm.fcm_membership``), summed
over the centres of the positive class (``"rule": "fcm"``, every version-1 file).

Version 2 adds ``"rule": "nearest"`` (target profiles of the ``parts`` method, feature kind
``fuzzy-colour-parts``): every centre is a prototype (an example of the target, class 0, or of
another person, class 1) and the membership is eq 8 with c = 2 between the *nearest* prototype
of each class, ``1 / (1 + (d_target / d_other) ** (2 / (m - 1)))``; ``part_memberships`` is
the same on each body part's features alone.  Version-1 files are read as they always were,
and written as version 1.  ``check_feature_spec`` refuses a file whose feature
spec differs from the extractor's, naming each mismatch.
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import DetectorConfig
from .fcm import class_membership, fcm_membership

__all__ = [
    "SHAPE_FORMAT",
    "TARGET_FORMAT",
    "ClassifierModel",
    "ModelError",
    "colour_feature_spec",
    "load_model",
    "parts_feature_spec",
    "save_model",
    "shape_feature_spec",
    "target_feature_spec",
]

SHAPE_FORMAT = "fcm-people/shape-model"
TARGET_FORMAT = "fcm-people/target-model"
VERSION = 1
VERSIONS = (1, 2)  # read; 2 only for rule "nearest"
RULES = ("fcm", "nearest")


class ModelError(ValueError):
    """A model file is unreadable, malformed, or does not match the feature extractor."""


def shape_feature_spec(config: DetectorConfig) -> dict[str, Any]:
    """The parts of the configuration that define the shape features."""
    return {
        "kind": "p-type-fourier",
        "order": config.fourier_order,
        "n_features": 4 * config.fourier_order,
        "contour": config.contour,
        "resample_step_px": config.resample_step_px,
        "resample_points": config.resample_points,
        "order_weight_power": config.order_weight_power,
        "dilation_px": config.dilation_px,
        "normalised_rows": config.normalised_rows,
        "upper_half": "above metric mid-height",
    }


def colour_feature_spec(config: DetectorConfig) -> dict[str, Any]:
    """The parts of the configuration that define the colour features."""
    from .colour import CATEGORICAL_COLOUR_NAMES

    return {
        "kind": "fuzzy-colour-histogram",
        "colours": list(CATEGORICAL_COLOUR_NAMES),
        "colour_values": "CSS named colours, sRGB, D65",
        "difference": "CIEDE2000",
        "fuzziness": config.colour_fuzziness,
        "n_features": len(CATEGORICAL_COLOUR_NAMES),
    }


def parts_feature_spec(config: DetectorConfig) -> dict[str, Any]:
    """The parts of the configuration that define the body-part colour features."""
    from .colour import CATEGORICAL_COLOUR_NAMES, PART_FEATURES, PART_NAMES

    return {
        "kind": "fuzzy-colour-parts",
        "colours": list(CATEGORICAL_COLOUR_NAMES),
        "colour_values": "CSS named colours, sRGB, D65",
        "difference": "CIEDE2000",
        "fuzziness": config.colour_fuzziness,
        "parts": list(PART_NAMES),
        "part_bounds": [float(v) for v in config.target_parts],
        "heights": "above the floor as a fraction of the domain's top (of its own extent without a floor)",
        "per_part": "13 bins, then mean L*, a*, b* / 100 times lab_weight",
        "lab_weight": config.target_lab_weight,
        "part_features": PART_FEATURES,
        "n_features": PART_FEATURES * len(PART_NAMES),
    }


def target_feature_spec(kind: str, config: DetectorConfig) -> dict[str, Any]:
    """The feature spec of a target model of feature ``kind`` (as its file names it)."""
    if kind == "fuzzy-colour-parts":
        return parts_feature_spec(config)
    return colour_feature_spec(config)


@dataclass(frozen=True, eq=False)
class ClassifierModel:
    """FCM centres with their feature spec, threshold and provenance."""

    format: str
    name: str
    feature: dict[str, Any]
    fuzziness: float
    threshold: float
    classes: tuple[str, ...]
    cluster_classes: np.ndarray
    centres: np.ndarray
    provenance: dict[str, Any] = field(default_factory=dict)
    rule: str = "fcm"

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise ModelError(f"unknown rule {self.rule!r}; expected one of {list(RULES)}")
        if self.format not in (SHAPE_FORMAT, TARGET_FORMAT):
            raise ModelError(
                f"unknown model format {self.format!r}; expected {SHAPE_FORMAT!r} or {TARGET_FORMAT!r}"
            )
        centres = np.asarray(self.centres, dtype=np.float64)
        if centres.ndim != 2 or centres.shape[0] < 2:
            raise ModelError(f"centres must be a list of at least 2 vectors, got shape {centres.shape}")
        if not np.isfinite(centres).all():
            raise ModelError("centres contain NaN or infinite values")
        n_features = int(self.feature.get("n_features", -1))
        if centres.shape[1] != n_features:
            raise ModelError(f"centres have {centres.shape[1]} features, the feature spec says {n_features}")
        cluster_classes = np.asarray(self.cluster_classes, dtype=np.int64)
        if cluster_classes.shape != (centres.shape[0],):
            raise ModelError(
                f"cluster_classes needs one class per centre ({centres.shape[0]}), "
                f"got shape {cluster_classes.shape}"
            )
        if len(self.classes) < 2 or cluster_classes.min() < 0 or cluster_classes.max() >= len(self.classes):
            raise ModelError(
                f"cluster_classes must index classes {list(self.classes)}, got {cluster_classes.tolist()}"
            )
        if not (
            isinstance(self.fuzziness, (int, float)) and self.fuzziness > 1 and math.isfinite(self.fuzziness)
        ):
            raise ModelError(f"fuzziness m must be a finite number > 1, got {self.fuzziness!r}")
        if not (isinstance(self.threshold, (int, float)) and 0 <= self.threshold <= 1):
            raise ModelError(f"threshold must lie in [0, 1], got {self.threshold!r}")
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "cluster_classes", cluster_classes)
        object.__setattr__(self, "classes", tuple(self.classes))

    @property
    def n_features(self) -> int:
        return int(self.centres.shape[1])

    def membership(self, features: np.ndarray) -> np.ndarray:
        """Membership of each sample ``(n, n_features)`` to the positive class (class 0), eq 8."""
        x = np.asarray(features, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ModelError(
                f"model {self.name!r} expects {self.n_features} features per sample, got shape {x.shape}"
            )
        if self.rule == "nearest":
            return self._nearest(x, self.centres)
        per_cluster = fcm_membership(x, self.centres, self.fuzziness)
        return class_membership(per_cluster, self.cluster_classes, len(self.classes))[:, 0]

    @property
    def part_names(self) -> tuple[str, ...]:
        """The body parts of a ``fuzzy-colour-parts`` model, else ``()``."""
        return tuple(self.feature.get("parts", ())) if self.rule == "nearest" else ()

    def part_memberships(self, features: np.ndarray) -> np.ndarray:
        """``(n, n_parts)``: the nearest-prototype membership on each part's features alone."""
        return self.memberships(features)[1]

    def memberships(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`membership` and :meth:`part_memberships` from one pass over the centres."""
        x = np.atleast_2d(np.asarray(features, dtype=np.float64))
        names = self.part_names
        if not names:
            return self.membership(x), np.zeros((x.shape[0], 0))
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ModelError(
                f"model {self.name!r} expects {self.n_features} features per sample, got shape {x.shape}"
            )
        diff = x[:, None, :] - self.centres[None, :, :]
        d2_parts = (diff * diff).reshape(x.shape[0], len(self.centres), len(names), -1).sum(axis=3)
        own = self.cluster_classes == 0
        whole = self._from_sq(d2_parts.sum(axis=2), own)
        parts = np.stack([self._from_sq(d2_parts[:, :, p], own) for p in range(len(names))], axis=1)
        return whole, parts

    def _nearest(self, x: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """Eq 8 with c = 2 between the nearest centre of class 0 and the nearest of the others."""
        diff = x[:, None, :] - centres[None, :, :]
        return self._from_sq((diff * diff).sum(axis=2), self.cluster_classes == 0)

    def _from_sq(self, d2: np.ndarray, own: np.ndarray) -> np.ndarray:
        """``u = d_o^p / (d_o^p + d_t^p)``, ``p = 1 / (m - 1)``, from squared distances ``d2``
        (n, centres): 1 on a target prototype, 0 on another person's (and where both are)."""
        p = 1.0 / (self.fuzziness - 1.0)
        a = np.min(d2, axis=1, where=~own[None, :], initial=np.inf) ** p
        b = np.min(d2, axis=1, where=own[None, :], initial=np.inf) ** p
        total = a + b
        out = np.zeros(len(d2))
        np.divide(a, total, out=out, where=total > 0)
        return out

    def check_feature_spec(self, expected: dict[str, Any]) -> None:
        """Raise ``ModelError`` naming every field where the file's spec differs from ``expected``."""
        mismatches = [
            f"{key}: model has {self.feature.get(key)!r}, extractor uses {value!r}"
            for key, value in expected.items()
            if self.feature.get(key) != value
        ]
        if mismatches:
            raise ModelError(
                f"model {self.name!r} does not match the feature extractor: " + "; ".join(mismatches)
            )

    def to_json(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "version": VERSION if self.rule == "fcm" else 2,
            "name": self.name,
            "feature": self.feature,
            "fuzziness": self.fuzziness,
            "threshold": self.threshold,
            "classes": list(self.classes),
            "cluster_classes": self.cluster_classes.tolist(),
            "centres": [[float(f"{v:.10g}") for v in row] for row in self.centres],
            "provenance": self.provenance,
        } | ({} if self.rule == "fcm" else {"rule": self.rule})

    @classmethod
    def from_json(cls, data: Any, *, source: str = "model") -> ClassifierModel:
        if not isinstance(data, dict):
            raise ModelError(f"{source}: expected a JSON object, got {type(data).__name__}")
        if data.get("version") not in VERSIONS:
            raise ModelError(
                f"{source}: unsupported model version {data.get('version')!r}; this build reads "
                + ", ".join(str(v) for v in VERSIONS)
            )
        rule = data.get("rule", "fcm")
        if data["version"] == 1 and rule != "fcm":
            raise ModelError(f"{source}: rule {rule!r} needs version 2")
        required = (
            "format",
            "name",
            "feature",
            "fuzziness",
            "threshold",
            "classes",
            "cluster_classes",
            "centres",
        )
        missing = [key for key in required if key not in data]
        if missing:
            raise ModelError(f"{source}: missing fields {missing}")
        if not isinstance(data["feature"], dict):
            raise ModelError(f"{source}: 'feature' must be a JSON object")
        try:
            return cls(
                format=data["format"],
                name=str(data["name"]),
                feature=dict(data["feature"]),
                fuzziness=float(data["fuzziness"]),
                threshold=float(data["threshold"]),
                classes=tuple(str(c) for c in data["classes"]),
                cluster_classes=np.asarray(data["cluster_classes"]),
                centres=np.asarray(data["centres"], dtype=np.float64),
                provenance=dict(data.get("provenance") or {}),
                rule=str(rule),
            )
        except ModelError as exc:
            raise ModelError(f"{source}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{source}: malformed model: {exc}") from None


def load_model(path: str | Path, *, expected_format: str | None = None) -> ClassifierModel:
    """Read a model file, checking its format."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelError(f"model file not found: {path}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"{path}: not a readable JSON model file ({exc})") from None
    model = ClassifierModel.from_json(data, source=str(path))
    if expected_format is not None and model.format != expected_format:
        raise ModelError(f"{path}: expected a {expected_format!r} file, got {model.format!r}")
    return model


_NUMBER_LIST = re.compile(r"\[\s+([-+0-9.eE,\s]+?)\s+\]")


def _one_row_per_line(text: str) -> str:
    """Put every innermost list of numbers (a centre, a class list) on one line."""
    return _NUMBER_LIST.sub(lambda match: "[" + " ".join(match.group(1).split()) + "]", text)


def save_model(model: ClassifierModel, path: str | Path) -> None:
    """Write a model file atomically (a reader never sees a half-written file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = _one_row_per_line(json.dumps(model.to_json(), indent=1)) + "\n"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
