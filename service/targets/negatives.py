"""Generic negatives: colour histograms of people who are nobody's target (PennFudan), used
when an enrolment gives no negatives of its own."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from service.core.colour import fuzzy_colour_histogram
from service.core.config import DetectorConfig
from service.core.detector import colour_lut
from service.core.loading import default_models_dir
from service.core.models import (
    ModelError,
    colour_feature_spec,
    parts_feature_spec,
    target_feature_spec,
)

GENERIC_NEGATIVES_FORMAT = "fcm-people/colour-histograms"
GENERIC_NEGATIVES_FILE = "generic_negatives.json"
GENERIC_PARTS_FILE = "generic_negatives_parts.json"  # the body-part features of the same persons



@dataclass(frozen=True, eq=False)
class GenericNegatives:
    """Colour histograms of people who are nobody's target, ``(n, 13)``, with their ids."""

    histograms: np.ndarray
    ids: tuple[str, ...]
    source: str
    sha256: str = ""
    kind: str = "fuzzy-colour-histogram"  # or "fuzzy-colour-parts": then ``histograms`` are (n, 32)


def generic_for(
    generic: GenericNegatives | Sequence[GenericNegatives] | None, kind: str
) -> GenericNegatives | None:
    """The generic negatives of feature ``kind`` among ``generic`` (one or several), or None."""
    if generic is None:
        return None
    for candidate in [generic] if isinstance(generic, GenericNegatives) else generic:
        if candidate.kind == kind:
            return candidate
    return None


def _check_spec(spec: Any, config: DetectorConfig, source: str) -> None:
    if not isinstance(spec, dict):
        raise ModelError(f"{source}: 'feature' must be a JSON object")
    expected = target_feature_spec(str(spec.get("kind")), config)
    mismatches = [
        f"{k}: file has {spec.get(k)!r}, extractor uses {v!r}"
        for k, v in expected.items()
        if spec.get(k) != v
    ]
    if mismatches:
        raise ModelError(f"{source} does not match the colour feature extractor: " + "; ".join(mismatches))


def load_generic_negatives(path: str | Path, config: DetectorConfig | None = None) -> GenericNegatives:
    """Read a ``fcm-people/colour-histograms`` file, checking its feature spec."""
    path = Path(path)
    config = config or DetectorConfig()
    try:
        raw = path.read_bytes()
        data = json.loads(raw)
    except FileNotFoundError:
        raise ModelError(f"generic negatives file not found: {path}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != GENERIC_NEGATIVES_FORMAT:
        raise ModelError(f"{path}: expected format {GENERIC_NEGATIVES_FORMAT!r}")
    if data.get("version") != 1:
        raise ModelError(f"{path}: unsupported version {data.get('version')!r}; this build reads 1")
    _check_spec(data.get("feature"), config, str(path))
    histograms = np.asarray(data.get("histograms"), dtype=np.float64)
    ids = tuple(str(i) for i in data.get("ids", ()))
    kind = str(data["feature"].get("kind"))
    n_features = target_feature_spec(kind, config)["n_features"]
    if histograms.ndim != 2 or histograms.shape[1] != n_features or len(ids) != histograms.shape[0]:
        raise ModelError(f"{path}: expected {n_features} values per histogram and one id each")
    if not np.isfinite(histograms).all():
        raise ModelError(f"{path}: histograms contain NaN or infinite values")
    return GenericNegatives(histograms, ids, str(path), hashlib.sha256(raw).hexdigest(), kind)


def shipped_generic_negatives(
    models_dir: Path | None = None, *, name: str = GENERIC_NEGATIVES_FILE
) -> Path | None:
    """``<models_dir>/<name>``, else the shipped one, else None (``name``:
    :data:`GENERIC_NEGATIVES_FILE` for the paper's method, :data:`GENERIC_PARTS_FILE` for parts)."""
    for folder in (models_dir, default_models_dir()):
        if folder is not None and (folder / name).is_file():
            return folder / name
    return None


PENNFUDAN_PIXELS = (
    "every pixel of the person's instance mask (PedMasks, value k) after a 5x5 erosion (two 3x3 "
    "passes), so that the anti-aliased / misaligned boundary, which is mostly background colour, "
    "is left out; persons with fewer than 500 pixels left are skipped.  The whole person is used "
    "(head, skin, clothes, bag), as detection histograms a whole depth domain."
)


def pennfudan_person_pixels(
    data_root: Path, stems: Sequence[str] | None = None
) -> list[tuple[str, np.ndarray]]:
    """``("<image>:<k>", (n, 3) uint8 RGB)`` for every PennFudan person (see :data:`PENNFUDAN_PIXELS`)."""
    return [(pid, pixels) for pid, pixels, _ in pennfudan_person_parts(data_root, stems)]


def pennfudan_person_parts(
    data_root: Path, stems: Sequence[str] | None = None
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """As :func:`pennfudan_person_pixels`, with each pixel's height fraction ``(n,)`` for the body
    parts: PennFudan has no depth, so the person's mask rows stand in for heights (1 at the top
    row of the eroded mask, 0 at its bottom row: the pedestrians stand and are seen whole)."""
    import cv2

    root = Path(data_root) / "pennfudanped"
    if not (root / "PNGImages").is_dir():
        raise FileNotFoundError(f"PennFudan not found: {root}/PNGImages")
    names = sorted(p.stem for p in (root / "PNGImages").glob("*.png")) if stems is None else list(stems)
    kernel = np.ones((3, 3), np.uint8)
    out: list[tuple[str, np.ndarray, np.ndarray]] = []
    for stem in names:
        bgr = cv2.imread(str(root / "PNGImages" / f"{stem}.png"), cv2.IMREAD_COLOR)
        labels = cv2.imread(str(root / "PedMasks" / f"{stem}_mask.png"), cv2.IMREAD_UNCHANGED)
        if bgr is None or labels is None:
            raise FileNotFoundError(f"PennFudan image or mask missing for {stem}")
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        for k in (int(v) for v in np.unique(labels) if v > 0):
            mask = cv2.erode((labels == k).astype(np.uint8), kernel, iterations=2) > 0
            if int(mask.sum()) >= 500:
                rows = np.nonzero(mask)[0]
                fraction = 1.0 - (rows - rows.min()) / max(1, int(rows.max() - rows.min()))
                out.append((f"{stem}:{k}", rgb[mask], fraction))
    return out


def build_generic_negatives(
    data_root: Path, *, prefix: str = "FudanPed", config: DetectorConfig | None = None, method: str = "paper"
) -> dict[str, Any]:
    """The JSON of the generic negatives: one histogram (``method="paper"``) or one body-part
    feature vector (``"parts"``, heights from the mask rows, :func:`pennfudan_person_parts`) per
    PennFudan person of the images whose name starts with ``prefix``.

    The default ships the Fudan images' persons only and keeps every Penn person out, so that
    the Penn persons stay held out for measuring the training (:func:`train_target`) and for
    the tests, which enrol Penn persons as targets.
    """
    config = config or DetectorConfig()
    lut = colour_lut(config.colour_fuzziness)
    root = Path(data_root) / "pennfudanped"
    stems = sorted(p.stem for p in (root / "PNGImages").glob(f"{prefix}*.png"))
    persons = pennfudan_person_parts(Path(data_root), stems)
    if method == "parts":
        from service.core.colour import pixels_part_features
        from service.core.detector import part_table

        table = part_table(config.colour_fuzziness, config.target_lab_weight)
        histograms = [pixels_part_features(p, t, table, config.target_parts) for _, p, t in persons]
        spec = parts_feature_spec(config)
    else:
        histograms = [fuzzy_colour_histogram(p, m=config.colour_fuzziness, lut=lut) for _, p, _ in persons]
        spec = colour_feature_spec(config)
    return {
        "format": GENERIC_NEGATIVES_FORMAT,
        "version": 1,
        "name": f"pennfudan-{prefix.removesuffix('Ped').lower()}",
        "description": "fuzzy colour histograms of pedestrians, used as generic non-target examples "
        "when an enrolment gives no negatives; numbers computed here, no image is shipped",
        "feature": spec,
        "source": {
            "data": "Penn-Fudan pedestrian database (Wang, Shi, Song, Shen, ACCV 2007), research use; "
            "../shared/data/pennfudanped",
            "images": f"{len(stems)} images named {prefix}*",
            "pixels": PENNFUDAN_PIXELS
            + ("  Parts: heights from the mask rows (pennfudan_person_parts)." if method == "parts" else ""),
            "histogram": "service.core.colour.fuzzy_colour_histogram with the 64^3 lookup table, "
            "as detection computes it",
        },
        "command": f"python -m service.targets build-negatives --prefix {prefix}"
        + (" --method parts" if method == "parts" else ""),
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "ids": [pid for pid, _, _ in persons],
        "histograms": [[float(f"{v:.6g}") for v in h] for h in histograms],
    }
