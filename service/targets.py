"""Target profiles: learn a person's clothes from a few examples while the service runs.

A *target* is a named colour model (fuzzy colour histogram §4.1 + FCM §5.1, c = 2, m = 2,
threshold 0.65 by default) stored as ``<models>/targets/<name>.json``: a ``fcm-people/
target-model`` file (:mod:`service.core.models`, versioned JSON) whose ``provenance`` records
every example it was learned from (frame id, how the domain was chosen, pixel counts, its
human membership), the negative counts by source, the training method and the date.

Enrolment (:func:`enrol`)
-------------------------
An *example* is a frame with colour plus either a mask (nonzero pixels mark the person) or the
id of a domain (as ``/v1/detect`` numbers them for that frame).

- **Which pixels.**  The frame is run through the detector; the example's domain is the gated
  domain (size-gated, §2.1) that overlaps the mask most (ties: the lower id), and its
  histogram is taken over *all* the domain's pixels: exactly the pixels detection will
  histogram when it meets the person again.  The mask only chooses the domain, so a rough
  mask (a box, a scribble) works and background inside it does not leak into the colours.
  A mask overlapping no gated domain is refused.
- **Negatives.**  Negative examples, when given, are used alone.  Otherwise the negatives are
  the other domains judged human in the positive frames plus the shipped generic negatives
  (``models/generic_negatives.json``: PennFudan pedestrians, see
  :func:`build_generic_negatives`).
- **Training** (:func:`train_target`): FCM with c = 2 seeded by the paper's initial memberships
  (§5.1: own class 0.8-1.0, the other 0-0.2), m = 2, one eq 7 update with the two classes
  balanced (each class carries half the total weight); see the measurement there.

Enrolment by reference (:func:`enrol_by_reference`)
---------------------------------------------------
An example may also be a *reference* ``(robot, frame_id, domain_id)`` to a domain of a frame
the service detected recently (over Zenoh from ``robot``, or over HTTP as robot ``"http"``
when the detection was given a frame id): its histogram comes from what detection kept of the
frame (:class:`service.recent.RecentFrames`), so nothing is uploaded or detected again.  Only
human domains can be referred to; the default negatives are as above.

The running set (:class:`TargetRegistry`)
----------------------------------------
Enrolments and deletions are serialised by a lock.  Each builds a *new*
:class:`~service.core.detector.Detector` (``with_targets``: shape model and colour table
shared), writes or removes the profile file atomically, and only then publishes the new
detector to its listeners (the HTTP state and the Zenoh front end swap one reference).  A
detection that started before the swap finishes with the old detector; the next one sees the
new target.  Any failure before the swap leaves the previous profile and detector in place.

Rebuild the generic negatives::

    python -m service.targets build-negatives [--data ../shared/data] [--out models/generic_negatives.json]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np

from client.enrolment import ENROL_HEAD, ENROL_MAGIC, ENROL_VERSION
from service.core.colour import fuzzy_colour_histogram
from service.core.config import DetectorConfig
from service.core.detector import Detector, colour_lut
from service.core.fcm import FuzzyCMeans
from service.core.frame import Frame
from service.core.loading import TARGET_NAME_PATTERN, targets_dir
from service.core.models import (
    TARGET_FORMAT,
    ClassifierModel,
    ModelError,
    colour_feature_spec,
    save_model,
)
from service.recent import CachedDomain, CachedFrame, RecentFrames

__all__ = [
    "DEFAULT_THRESHOLD",
    "GENERIC_NEGATIVES_FORMAT",
    "MAX_EXAMPLES",
    "EnrolmentError",
    "EnrolmentResult",
    "Example",
    "FrameRef",
    "GenericNegatives",
    "TargetRegistry",
    "build_generic_negatives",
    "check_name",
    "decode_enrolment",
    "decode_mask",
    "enrol",
    "enrol_by_reference",
    "enrolment_to_dict",
    "load_generic_negatives",
    "parse_references",
    "profile_summary",
    "shipped_generic_negatives",
    "target_info",
    "train_target",
]

log = logging.getLogger(__name__)

DEFAULT_THRESHOLD = DetectorConfig().target_threshold  # 0.65, §6.2, Fig. 8(b)
TARGET_FUZZINESS = DetectorConfig().target_fuzziness  # 2.0, §5.1: m for the colour feature
MAX_EXAMPLES = 32  # positives + negatives of one enrolment
GENERIC_NEGATIVES_FORMAT = "fcm-people/colour-histograms"
GENERIC_NEGATIVES_FILE = "generic_negatives.json"
_REPO_MODELS = Path(__file__).resolve().parents[1] / "models"

Role = Literal["positive", "negative"]


class EnrolmentError(ValueError):
    """An enrolment refused: ``code`` (``bad_name``, ``bad_request``, ``bad_example``,
    ``unknown_frame``, ``not_found``, ``conflict``) and a message naming the example
    (``index``, 0-based among its role)."""

    def __init__(self, message: str, *, code: str = "bad_example", index: int | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.index = index


def check_name(name: str) -> str:
    """``name`` if it is a valid target name, else :class:`EnrolmentError` (``bad_name``)."""
    if not isinstance(name, str) or not TARGET_NAME_PATTERN.fullmatch(name):
        raise EnrolmentError(
            f"target name must be 1-64 characters of a-z, 0-9, '_' or '-' "
            f"({TARGET_NAME_PATTERN.pattern}), got {name!r}",
            code="bad_name",
        )
    return name


# --------------------------------------------------------------------------------------------
# generic negatives
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GenericNegatives:
    """Colour histograms of people who are nobody's target, ``(n, 13)``, with their ids."""

    histograms: np.ndarray
    ids: tuple[str, ...]
    source: str
    sha256: str = ""


def _check_spec(spec: Any, config: DetectorConfig, source: str) -> None:
    expected = colour_feature_spec(config)
    if not isinstance(spec, dict):
        raise ModelError(f"{source}: 'feature' must be a JSON object")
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
    n_features = colour_feature_spec(config)["n_features"]
    if histograms.ndim != 2 or histograms.shape[1] != n_features or len(ids) != histograms.shape[0]:
        raise ModelError(f"{path}: expected {n_features} values per histogram and one id each")
    if not np.isfinite(histograms).all():
        raise ModelError(f"{path}: histograms contain NaN or infinite values")
    return GenericNegatives(histograms, ids, str(path), hashlib.sha256(raw).hexdigest())


def shipped_generic_negatives(models_dir: Path | None = None) -> Path | None:
    """``<models_dir>/generic_negatives.json``, else the repository's ``models/`` one, else None."""
    for folder in (models_dir, _REPO_MODELS):
        if folder is not None and (folder / GENERIC_NEGATIVES_FILE).is_file():
            return folder / GENERIC_NEGATIVES_FILE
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
    import cv2

    root = Path(data_root) / "pennfudanped"
    if not (root / "PNGImages").is_dir():
        raise FileNotFoundError(f"PennFudan not found: {root}/PNGImages")
    names = sorted(p.stem for p in (root / "PNGImages").glob("*.png")) if stems is None else list(stems)
    kernel = np.ones((3, 3), np.uint8)
    out: list[tuple[str, np.ndarray]] = []
    for stem in names:
        bgr = cv2.imread(str(root / "PNGImages" / f"{stem}.png"), cv2.IMREAD_COLOR)
        labels = cv2.imread(str(root / "PedMasks" / f"{stem}_mask.png"), cv2.IMREAD_UNCHANGED)
        if bgr is None or labels is None:
            raise FileNotFoundError(f"PennFudan image or mask missing for {stem}")
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
        for k in (int(v) for v in np.unique(labels) if v > 0):
            mask = cv2.erode((labels == k).astype(np.uint8), kernel, iterations=2) > 0
            if int(mask.sum()) >= 500:
                out.append((f"{stem}:{k}", rgb[mask]))
    return out


def build_generic_negatives(
    data_root: Path, *, prefix: str = "FudanPed", config: DetectorConfig | None = None
) -> dict[str, Any]:
    """The JSON of the generic negatives: one histogram per PennFudan person of the images whose
    name starts with ``prefix``.

    The default ships the Fudan images' persons only and keeps every Penn person out, so that
    the Penn persons stay held out for measuring the training (:func:`train_target`) and for
    the tests, which enrol Penn persons as targets.
    """
    config = config or DetectorConfig()
    lut = colour_lut(config.colour_fuzziness)
    root = Path(data_root) / "pennfudanped"
    stems = sorted(p.stem for p in (root / "PNGImages").glob(f"{prefix}*.png"))
    persons = pennfudan_person_pixels(Path(data_root), stems)
    histograms = [fuzzy_colour_histogram(p, m=config.colour_fuzziness, lut=lut) for _, p in persons]
    return {
        "format": GENERIC_NEGATIVES_FORMAT,
        "version": 1,
        "name": f"pennfudan-{prefix.removesuffix('Ped').lower()}",
        "description": "fuzzy colour histograms of pedestrians, used as generic non-target examples "
        "when an enrolment gives no negatives; numbers computed here, no image is shipped",
        "feature": colour_feature_spec(config),
        "source": {
            "data": "Penn-Fudan pedestrian database (Wang, Shi, Song, Shen, ACCV 2007), research use; "
            "../shared/data/pennfudanped",
            "images": f"{len(stems)} images named {prefix}*",
            "pixels": PENNFUDAN_PIXELS,
            "histogram": "service.core.colour.fuzzy_colour_histogram with the 64^3 lookup table, "
            "as detection computes it",
        },
        "command": f"python -m service.targets build-negatives --prefix {prefix}",
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "ids": [pid for pid, _ in persons],
        "histograms": [[float(f"{v:.6g}") for v in h] for h in histograms],
    }


def _write_json_atomic(data: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(json.dumps(data, indent=1) + "\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --------------------------------------------------------------------------------------------
# training
# --------------------------------------------------------------------------------------------

Update = Literal["single", "converge"]


def train_target(
    positives: np.ndarray,
    negatives: np.ndarray,
    *,
    name: str,
    threshold: float = DEFAULT_THRESHOLD,
    update: Update = "single",
    balance: bool = True,
    seed: int = 0,
    provenance: Mapping[str, Any] | None = None,
) -> ClassifierModel:
    """FCM target model from positive and negative colour histograms (§5.1).

    c = 2 (cluster 0 = the target's clothes, 1 = other), m = 2, initial memberships as in §5.1
    (``paper_initial_membership``, seeded), then eq 7.

    Measurement (``python bench/measure_target_training.py``; the Penn persons are held out, the
    negatives are the 152 Fudan generic histograms).  *Bands*: for each of the 262 Penn persons,
    enrol on the mask rows ``y % 8 < 4`` (one positive), test on the rows ``y % 8 >= 4`` (must
    be target) and on that band of every other Penn person (must not be).  *Pairs*: enrol on one
    image, test on the same person in the next image and on the others there, for the 4 pairs
    labelled by looking (PennPed00069:1/00070:1, 00069:2/00070:2, 00013:1/00014:1,
    00013:3/00014:4).  Threshold 0.65:

    ========  ========  =====  =====  ==========  =====  ====================================
    update    balanced  TPR    TNR    bal. acc.   AUC    pairs: found, others rejected, first
    ========  ========  =====  =====  ==========  =====  ====================================
    single    yes       1.000  0.852  **0.926**   1.000  4/4, 7/8, 4/4
    single    no        0.702  0.893  0.798       0.935  4/4, 8/8, 4/4
    converge  yes       1.000  0.613  0.807       0.999  4/4, 5/8, 4/4
    converge  no        0.874  0.541  0.707       0.743  4/4, 4/8, 2/4
    ========  ========  =====  =====  ==========  =====  ====================================

    One balanced update is kept.  Iterating lets the two clusters drift to wherever the
    (mostly negative) data clusters, so the target centre widens and more strangers pass;
    unbalanced, one positive among 152 negatives pulls the "other" centre so little that the
    target's own held-out half often falls below 0.65.  Caveats: interleaved bands of one
    image are nearly identical histograms (AUC 1.0 is optimistic), and 4 pairs are few.

    Balancing weights each sample by ``n / (2 n_class)`` so that a handful of positives is not
    outweighed by hundreds of generic negatives in eq 7.
    """
    pos = np.asarray(positives, dtype=np.float64)
    neg = np.asarray(negatives, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[0] < 1:
        raise EnrolmentError("at least one positive example is needed")
    if neg.ndim != 2 or neg.shape[0] < 1:
        raise EnrolmentError(
            "no negatives: give negative examples, or positives in frames with other people, "
            "or ship models/generic_negatives.json"
        )
    X = np.vstack([pos, neg])
    y = np.r_[np.zeros(len(pos), np.int64), np.ones(len(neg), np.int64)]
    weight = None
    if balance:
        weight = np.where(y == 0, len(X) / (2.0 * len(pos)), len(X) / (2.0 * len(neg)))
    fcm = FuzzyCMeans(2, m=TARGET_FUZZINESS, update=update, random_state=seed, max_iter=100)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a non-converged run is still usable
        fcm.fit(X, y, sample_weight=weight)
    centres = fcm.cluster_centers_
    # "converge" is unsupervised after the seed: make sure cluster 0 still is the target's.
    u = fcm.membership_[:, 0]
    if u[y == 0].mean() < u[y == 1].mean():
        centres = centres[::-1]
    config = DetectorConfig()
    record = dict(provenance or {})
    record["training"] = {
        "method": "FCM c=2, paper initial memberships (section 5.1), m=2, eq 7 "
        + ("once" if update == "single" else "until the centres converge")
        + (", classes balanced" if balance else ""),
        "update": update,
        "balance": balance,
        "seed": seed,
        "n_iter": int(fcm.n_iter_),
    }
    return ClassifierModel(
        format=TARGET_FORMAT,
        name=name,
        feature=colour_feature_spec(config),
        fuzziness=TARGET_FUZZINESS,
        threshold=float(threshold),
        classes=("target", "other"),
        cluster_classes=np.array([0, 1]),
        centres=centres,
        provenance=record,
    )


# --------------------------------------------------------------------------------------------
# examples
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Example:
    """A frame with colour and the person in it: a mask (nonzero = the person, same H x W as the
    depth) or a domain id (as ``/v1/detect`` numbers the frame's domains)."""

    frame: Frame
    mask: np.ndarray | None = None
    domain_id: int | None = None
    role: Role = "positive"


@dataclass(frozen=True, eq=False)
class _Chosen:
    histogram: np.ndarray
    others: list[np.ndarray]  # histograms of the other human domains of the frame
    record: dict[str, Any]


def _choose(detector: Detector, example: Example, index: int) -> _Chosen:
    what = f"{example.role} example {index}"
    frame = example.frame
    if frame.color is None:
        raise EnrolmentError(f"{what}: the frame has no colour image; enrolment learns colours", index=index)
    if (example.mask is None) == (example.domain_id is None):
        raise EnrolmentError(f"{what}: give either a mask or a domain id", index=index)
    mask = None
    if example.mask is not None:
        mask = np.asarray(example.mask)
        if mask.shape != frame.shape:
            raise EnrolmentError(
                f"{what}: mask is {mask.shape} (H, W), the frame {frame.shape}; it must be registered "
                "to the depth image",
                index=index,
            )
        mask = mask != 0
        if not mask.any():
            raise EnrolmentError(
                f"{what}: the mask is empty (no nonzero pixel marks the person)", index=index
            )
    analysis = detector.analyse(frame)
    domains = analysis.detection.domains
    overlap = 0
    if mask is not None:
        counts = [
            int(np.count_nonzero(mask[d.box[1] : d.box[3] + 1, d.box[0] : d.box[2] + 1] & m))
            for d, m in zip(domains, analysis.masks, strict=True)
        ]
        if not counts or max(counts) == 0:
            raise EnrolmentError(
                f"{what}: the mask ({int(mask.sum())} pixels) overlaps none of the frame's "
                f"{len(domains)} person-sized domains; mark the person where the depth image sees it",
                index=index,
            )
        chosen = int(np.argmax(counts))
        overlap = counts[chosen]
    else:
        chosen = int(example.domain_id)  # type: ignore[arg-type]
        if not 0 <= chosen < len(domains):
            raise EnrolmentError(
                f"{what}: domain {chosen} does not exist; the frame has {len(domains)} gated domains "
                f"(ids 0..{len(domains) - 1})"
                if domains
                else f"{what}: domain {chosen} does not exist; the frame has no gated domain",
                index=index,
            )
    histogram = analysis.histograms[chosen]
    assert histogram is not None  # the frame has colour
    domain = domains[chosen]
    others = [
        h
        for d, h in zip(domains, analysis.histograms, strict=True)
        if d.id != chosen and d.is_human and h is not None
    ]
    record: dict[str, Any] = {
        "role": example.role,
        "frame_id": frame.frame_id,
        "selected_by": "mask" if mask is not None else "domain_id",
        "domain_id": chosen,
        "domain_pixels": domain.pixel_count,
        "human": round(domain.human, 4),
        "is_human": domain.is_human,
    }
    if mask is not None:
        record["mask_pixels"] = int(mask.sum())
        record["overlap_pixels"] = overlap
    return _Chosen(histogram, others, record)


@dataclass(frozen=True, eq=False)
class EnrolmentResult:
    """A trained profile, the detector that includes it, and what happened (for the answer)."""

    model: ClassifierModel
    detector: Detector
    replaced: bool
    timings: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def enrol(
    detector: Detector,
    name: str,
    examples: Sequence[Example],
    *,
    generic: GenericNegatives | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    command: str = "service.targets.enrol",
    update: Update = "single",
    balance: bool = True,
) -> EnrolmentResult:
    """Learn target ``name`` from ``examples`` and return it with ``detector`` extended by it
    (an existing target of that name is replaced in the new detector; nothing is written)."""
    check_name(name)
    if not (isinstance(threshold, (int, float)) and 0.0 <= float(threshold) <= 1.0):
        raise EnrolmentError(f"threshold must lie in [0, 1], got {threshold!r}", code="bad_request")
    if not examples:
        raise EnrolmentError("no example: give at least one positive example")
    if len(examples) > MAX_EXAMPLES:
        raise EnrolmentError(f"{len(examples)} examples is more than the limit of {MAX_EXAMPLES}")
    start = time.perf_counter()
    positives: list[np.ndarray] = []
    given: list[np.ndarray] = []
    same_frame: list[np.ndarray] = []
    records: list[dict[str, Any]] = []
    warnings: list[str] = []
    counters = {"positive": 0, "negative": 0}
    for example in examples:
        index = counters[example.role]
        counters[example.role] += 1
        chosen = _choose(detector, example, index)
        records.append(chosen.record)
        if example.role == "positive":
            positives.append(chosen.histogram)
            same_frame.extend(chosen.others)
            if not chosen.record["is_human"]:
                warnings.append(
                    f"positive example {index}: domain {chosen.record['domain_id']} is not judged human "
                    f"(membership {chosen.record['human']}); the target is only searched among humans"
                )
        else:
            given.append(chosen.histogram)
    return _train(
        detector,
        name,
        _Collected(positives, given, same_frame, records, warnings),
        generic=generic,
        threshold=threshold,
        command=command,
        update=update,
        balance=balance,
        start=start,
    )


@dataclass
class _Collected:
    """The histograms and records an enrolment gathered from its examples."""

    positives: list[np.ndarray]
    given: list[np.ndarray]  # negatives given as examples
    same_frame: list[np.ndarray]  # the other human domains of the positives' frames
    records: list[dict[str, Any]]
    warnings: list[str]


def _train(
    detector: Detector,
    name: str,
    collected: _Collected,
    *,
    generic: GenericNegatives | None,
    threshold: float,
    command: str,
    update: Update,
    balance: bool,
    start: float,
) -> EnrolmentResult:
    """Train on what the examples gave and build the detector that includes the target."""
    positives, given, same_frame = collected.positives, collected.given, collected.same_frame
    records, warnings = collected.records, collected.warnings
    if not positives:
        raise EnrolmentError("no positive example: give at least one")
    analysed = time.perf_counter()
    negatives: list[np.ndarray]
    counts: dict[str, Any] = {"positives": len(positives)}
    if given:
        negatives = given
        counts["negatives"] = {"given": len(given), "same_frame_humans": 0, "generic": 0}
    else:
        n_generic = 0 if generic is None else generic.histograms.shape[0]
        negatives = same_frame + ([] if generic is None else list(generic.histograms))
        counts["negatives"] = {"given": 0, "same_frame_humans": len(same_frame), "generic": n_generic}
    provenance: dict[str, Any] = {
        "data": f"enrolled from {len(records)} example(s) in "
        f"{len({r['frame_id'] for r in records})} frame id(s)",
        "counts": counts,
        "examples": records,
        "command": command,
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "pixels": "the whole gated domain the mask overlaps most (or the given domain id)",
    }
    if not given and generic is not None:
        provenance["generic_negatives"] = {"file": Path(generic.source).name, "sha256": generic.sha256}
    model = train_target(
        np.asarray(positives),
        np.asarray(negatives) if negatives else np.zeros((0, 13)),
        name=name,
        threshold=float(threshold),
        update=update,
        balance=balance,
        provenance=provenance,
    )
    trained = time.perf_counter()
    train_u = model.membership(np.asarray(positives))
    model.provenance["training"]["positives_membership_min"] = round(float(train_u.min()), 4)
    if float(train_u.min()) < model.threshold:
        warnings.append(
            f"{int((train_u < model.threshold).sum())} of {len(positives)} positive examples score below "
            f"the threshold {model.threshold} on the trained model; the examples may disagree"
        )
    targets = dict(detector.targets)
    replaced = name in targets
    targets[name] = model
    new_detector = detector.with_targets(targets)
    done = time.perf_counter()
    timings = {
        "examples_ms": (analysed - start) * 1000.0,
        "training_ms": (trained - analysed) * 1000.0,
        "total_ms": (done - start) * 1000.0,
    }
    return EnrolmentResult(model, new_detector, replaced, timings, tuple(warnings))


# --------------------------------------------------------------------------------------------
# enrolment by reference: domains of recently detected frames
# --------------------------------------------------------------------------------------------

REFERENCE_KEYS = frozenset({"robot", "frame_id", "domain_id"})
BODY_KEYS = frozenset({"examples", "negatives", "threshold"})


@dataclass(frozen=True)
class FrameRef:
    """A domain of a frame the service detected recently: ``robot`` (``"http"`` for HTTP
    detections), the frame's ``frame_id`` and the ``domain_id`` its result reported."""

    robot: str
    frame_id: str
    domain_id: int
    role: Role = "positive"


def parse_references(data: Any) -> tuple[list[FrameRef], float | None]:
    """The JSON enrolment by reference, ``{"examples": [{"robot", "frame_id", "domain_id"}, ...],
    "negatives": [...] (optional), "threshold": t (optional)}``, as references (positives first)
    and the threshold; :class:`EnrolmentError` ``bad_request`` when malformed."""

    def bad(message: str) -> EnrolmentError:
        return EnrolmentError(f"enrolment by reference: {message}", code="bad_request")

    if not isinstance(data, dict):
        raise bad('expected a JSON object {"examples": [{"robot", "frame_id", "domain_id"}, ...]}')
    unknown = sorted(set(data) - BODY_KEYS)
    if unknown:
        raise bad(f"unknown key(s) {', '.join(unknown)}; expected {', '.join(sorted(BODY_KEYS))}")
    threshold = data.get("threshold")
    if threshold is not None and (isinstance(threshold, bool) or not isinstance(threshold, (int, float))):
        raise bad(f"threshold must be a number in [0, 1] or null, got {threshold!r}")
    refs: list[FrameRef] = []
    for key, role in (("examples", "positive"), ("negatives", "negative")):
        entries = data.get(key, [] if key == "negatives" else None)
        if entries is None and key == "negatives":
            entries = []
        if not isinstance(entries, list) or (role == "positive" and not entries):
            raise bad(
                f"{key!r} must be a list of {{robot, frame_id, domain_id}}"
                + (" with at least one entry" if role == "positive" else "")
            )
        for i, entry in enumerate(entries):
            what = f"{key}[{i}]"
            if not isinstance(entry, dict) or set(entry) != REFERENCE_KEYS:
                raise bad(f"{what}: expected exactly the keys robot, frame_id and domain_id, got {entry!r}")
            robot, frame_id, domain_id = entry["robot"], entry["frame_id"], entry["domain_id"]
            if not (isinstance(robot, str) and robot and isinstance(frame_id, str) and frame_id):
                raise bad(f"{what}: robot and frame_id must be non-empty strings")
            if isinstance(domain_id, bool) or not isinstance(domain_id, int):
                raise bad(f"{what}: domain_id must be an integer, got {domain_id!r}")
            refs.append(FrameRef(robot, frame_id, domain_id, role))  # type: ignore[arg-type]
    if len(refs) > MAX_EXAMPLES:
        raise bad(f"{len(refs)} examples is more than the limit of {MAX_EXAMPLES}")
    seen: dict[tuple[str, str, int], str] = {}
    for ref in refs:
        key3 = (ref.robot, ref.frame_id, ref.domain_id)
        if seen.get(key3, ref.role) != ref.role:
            raise bad(
                f"domain {ref.domain_id} of {ref.robot}/{ref.frame_id} is both a positive and a negative"
            )
        seen[key3] = ref.role
    return refs, None if threshold is None else float(threshold)


def _cached_histogram(detector: Detector, domain: CachedDomain) -> np.ndarray:
    if domain.histogram is not None:
        return domain.histogram
    assert domain.crop is not None and domain.mask is not None
    return detector.colour_histogram(domain.crop[domain.mask])


def enrol_by_reference(
    detector: Detector,
    name: str,
    refs: Sequence[FrameRef],
    recent: RecentFrames,
    *,
    generic: GenericNegatives | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    command: str = "service.targets.enrol_by_reference",
    update: Update = "single",
    balance: bool = True,
) -> EnrolmentResult:
    """Learn ``name`` from domains of recently detected frames (``recent``), as :func:`enrol`
    does from uploaded examples: the referenced domain's histogram is the one detection took;
    without negatives, the other human domains of the positives' frames plus ``generic``.

    Errors (:class:`EnrolmentError`): ``unknown_frame`` for a frame not (or no longer) cached;
    ``bad_example`` for a frame kept without colour, a domain id the frame did not report, or
    a domain not judged human (only human domains' colours are kept).
    """
    check_name(name)
    if not (isinstance(threshold, (int, float)) and 0.0 <= float(threshold) <= 1.0):
        raise EnrolmentError(f"threshold must lie in [0, 1], got {threshold!r}", code="bad_request")
    if not any(r.role == "positive" for r in refs):
        raise EnrolmentError("no positive example: give at least one")
    if len(refs) > MAX_EXAMPLES:
        raise EnrolmentError(f"{len(refs)} examples is more than the limit of {MAX_EXAMPLES}")
    start = time.perf_counter()
    collected = _Collected([], [], [], [], [])
    counters = {"positive": 0, "negative": 0}
    frames: dict[tuple[str, str], CachedFrame] = {}
    for ref in refs:  # resolve every reference before using any (one snapshot of each frame)
        index = counters[ref.role]
        counters[ref.role] += 1
        what = f"{ref.role} example {index} ({ref.robot}/{ref.frame_id} domain {ref.domain_id})"
        entry = frames.get((ref.robot, ref.frame_id)) or recent.get(ref.robot, ref.frame_id)
        if entry is None:
            raise EnrolmentError(
                f"{what}: frame {ref.frame_id!r} of robot {ref.robot!r} is not among the recently detected "
                f"frames ({recent.describe()}): it was evicted, or never detected with that frame id; "
                "refer to a newer frame, or upload the frame with a mask",
                code="unknown_frame",
                index=index,
            )
        frames[(ref.robot, ref.frame_id)] = entry
        if not entry.has_colour:
            raise EnrolmentError(
                f"{what}: the frame was detected without a colour image; enrolment learns colours",
                index=index,
            )
        n = len(entry.domains)
        if not 0 <= ref.domain_id < n:
            raise EnrolmentError(
                f"{what}: domain {ref.domain_id} does not exist; the frame has {n} gated domains "
                + (f"(ids 0..{n - 1})" if n else "(none)"),
                index=index,
            )
        domain = entry.domains[ref.domain_id]
        if not domain.is_human:
            raise EnrolmentError(
                f"{what}: domain {ref.domain_id} is not judged human (membership {domain.human:.3f}); "
                "targets are searched among humans only, and only their colours are kept",
                index=index,
            )
        histogram = _cached_histogram(detector, domain)
        (collected.positives if ref.role == "positive" else collected.given).append(histogram)
        collected.records.append(
            {
                "role": ref.role,
                "robot": ref.robot,
                "frame_id": ref.frame_id,
                "selected_by": "reference",
                "domain_id": ref.domain_id,
                "domain_pixels": domain.pixel_count,
                "human": round(domain.human, 4),
                "is_human": domain.is_human,
            }
        )
    if not collected.given:  # the other humans of the positives' frames, each once
        chosen = {(r.robot, r.frame_id, r.domain_id) for r in refs if r.role == "positive"}
        for (robot, frame_id), entry in frames.items():
            if not any(r.role == "positive" and (r.robot, r.frame_id) == (robot, frame_id) for r in refs):
                continue
            for i, domain in enumerate(entry.domains):
                if domain.is_human and (robot, frame_id, i) not in chosen:
                    collected.same_frame.append(_cached_histogram(detector, domain))
    return _train(
        detector,
        name,
        collected,
        generic=generic,
        threshold=threshold,
        command=command,
        update=update,
        balance=balance,
        start=start,
    )


def decode_mask(data: bytes, name: str = "mask") -> np.ndarray:
    """A mask image (PNG or TIFF, 8 or 16 bit, grey or colour) -> bool H x W, True where nonzero
    (colour: where any of R, G, B is; an alpha channel is ignored, as the client's reader drops it,
    so an opaque RGBA mask is not the whole image)."""
    import cv2

    from service.core.frame import FrameError

    image = None
    if data:
        try:
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:
            raise FrameError(f"{name}: not a decodable image ({exc})") from None
    if image is None:
        raise FrameError(f"{name}: not a decodable image; expected a PNG (nonzero pixels mark the person)")
    if image.ndim == 3:  # colour: any of B, G, R nonzero; alpha is not part of the drawing
        return np.asarray(image[:, :, :3].any(axis=2))
    return np.asarray(image != 0)


def profile_summary(model: ClassifierModel) -> dict[str, Any]:
    """What a listing shows of a profile: counts and date, from its provenance."""
    counts = model.provenance.get("counts") or {}
    negatives = counts.get("negatives")
    if not isinstance(negatives, dict):
        negatives = {}
    return {
        "n_positives": counts.get("positives"),
        "negatives": {k: int(v) for k, v in negatives.items() if isinstance(v, int)},
        "date": model.provenance.get("date"),
    }


def target_info(model: ClassifierModel, fixed: bool) -> dict[str, Any]:
    """The JSON description of a loaded target (``GET /v1/targets`` entries)."""
    return {
        "name": model.name,
        "threshold": model.threshold,
        "fuzziness": model.fuzziness,
        "fixed": fixed,
        **profile_summary(model),
        "provenance": model.provenance,
    }


def enrolment_to_dict(result: EnrolmentResult) -> dict[str, Any]:
    """The JSON answer to an enrolment (HTTP and Zenoh): ``{"target", "replaced", "warnings", "timings"}``."""
    return {
        "target": target_info(result.model, False),
        "replaced": result.replaced,
        "warnings": list(result.warnings),
        "timings": {k: round(v, 3) for k, v in result.timings.items()},
    }


# --------------------------------------------------------------------------------------------
# the running set
# --------------------------------------------------------------------------------------------


class TargetRegistry:
    """The service's current detector and its enrolled targets (``<models>/targets/*.json``).

    ``listeners`` are called with each new detector, after its profile file is written (or
    removed), under the registry's lock, so they see the detectors in order.  Targets that did
    not come from ``targets/`` (a ``--target`` file, ``target-default.json``) are *fixed*:
    they cannot be replaced or deleted at run time (``conflict``).
    """

    def __init__(
        self,
        detector: Detector,
        models_dir: Path,
        *,
        generic: GenericNegatives | None = None,
        listeners: Sequence[Callable[[Detector], None]] = (),
        recent: RecentFrames | None = None,
    ) -> None:
        self._detector = detector
        self.recent = recent  # the recently detected frames, for enrolment by reference
        self.directory = targets_dir(Path(models_dir))
        self.generic = generic
        self._listeners = list(listeners)
        self._lock = threading.Lock()
        self.fixed = frozenset(n for n in detector.targets if not self.path(n).is_file())

    @classmethod
    def for_models_dir(
        cls, detector: Detector, models_dir: Path, *, recent: RecentFrames | None = None
    ) -> TargetRegistry:
        """A registry with the generic negatives found for ``models_dir``
        (:func:`shipped_generic_negatives`)."""
        path = shipped_generic_negatives(models_dir)
        generic = None if path is None else load_generic_negatives(path, detector.config)
        return cls(detector, models_dir, generic=generic, recent=recent)

    @property
    def detector(self) -> Detector:
        return self._detector

    def add_listener(self, listener: Callable[[Detector], None]) -> None:
        with self._lock:
            self._listeners.append(listener)

    def path(self, name: str) -> Path:
        return self.directory / f"{name}.json"

    def profiles(self) -> list[tuple[ClassifierModel, bool]]:
        """``(model, fixed)`` for every loaded target, by name."""
        detector = self._detector
        return [(detector.targets[n], n in self.fixed) for n in sorted(detector.targets)]

    def get(self, name: str) -> ClassifierModel:
        model = self._detector.targets.get(name)
        if model is None:
            raise EnrolmentError(f"no target named {name!r}", code="not_found")
        return model

    def _publish(self, detector: Detector) -> None:
        self._detector = detector
        for listener in self._listeners:
            listener(detector)

    def enrol(
        self,
        name: str,
        examples: Sequence[Example],
        *,
        threshold: float = DEFAULT_THRESHOLD,
        command: str = "service.targets",
    ) -> EnrolmentResult:
        """Learn ``name``, write its profile, then publish the detector that includes it."""
        return self._learn(
            name,
            lambda detector: enrol(
                detector, name, examples, generic=self.generic, threshold=threshold, command=command
            ),
            f"{len(examples)} example(s)",
        )

    def enrol_references(
        self,
        name: str,
        refs: Sequence[FrameRef],
        *,
        threshold: float = DEFAULT_THRESHOLD,
        command: str = "service.targets",
    ) -> EnrolmentResult:
        """As :meth:`enrol`, from domains of recently detected frames (:func:`enrol_by_reference`)."""
        check_name(name)
        if self.recent is None:
            raise EnrolmentError(
                "enrolment by reference is off: the service keeps no recent frames (enrol_cache_frames=0); "
                "upload the frames instead",
                code="unknown_frame",
            )
        recent = self.recent
        return self._learn(
            name,
            lambda detector: enrol_by_reference(
                detector, name, refs, recent, generic=self.generic, threshold=threshold, command=command
            ),
            f"{len(refs)} reference(s)",
        )

    def _learn(self, name: str, train: Callable[[Detector], EnrolmentResult], what: str) -> EnrolmentResult:
        """Train under the lock, write the profile atomically, then publish the new detector; a
        failure anywhere before the swap leaves the old profile and detector in place."""
        check_name(name)
        with self._lock:
            self._check_not_fixed(name)
            result = train(self._detector)
            save_model(result.model, self.path(name))
            self._publish(result.detector)
        log.info(
            "target %s %s from %s in %.1f ms",
            name,
            "replaced" if result.replaced else "enrolled",
            what,
            result.timings["total_ms"],
            extra={"target": name},
        )
        return result

    def _check_not_fixed(self, name: str) -> None:
        if name in self.fixed:
            raise EnrolmentError(
                f"target {name!r} is loaded from a fixed model file, not enrolled; it cannot be replaced "
                "at run time",
                code="conflict",
            )

    def delete(self, name: str) -> None:
        """Remove ``name``'s profile file, then publish the detector without it."""
        check_name(name)
        with self._lock:
            if name in self.fixed:
                raise EnrolmentError(
                    f"target {name!r} is loaded from a fixed model file, not enrolled; restart without it",
                    code="conflict",
                )
            if name not in self._detector.targets:
                raise EnrolmentError(f"no target named {name!r}", code="not_found")
            remaining = {n: m for n, m in self._detector.targets.items() if n != name}
            detector = self._detector.with_targets(remaining)
            self.path(name).unlink(missing_ok=True)
            self._publish(detector)
        log.info("target %s deleted", name, extra={"target": name})


# --------------------------------------------------------------------------------------------
# the Zenoh enrolment payload
# --------------------------------------------------------------------------------------------

# The layout and the encoder are the client's (client/enrolment.py), as the wire frame's are in
# client/wire.py: one codec for both sides.


def decode_enrolment(
    data: bytes, frame_from_wire: Callable[[bytes], Frame]
) -> tuple[list[Example], float | None]:
    """Parse :func:`client.enrolment.encode_enrolment` bytes; frames go through
    ``frame_from_wire`` (which enforces the service's limits).  Raises :class:`EnrolmentError`
    (``bad_request``) on malformed bytes and whatever ``frame_from_wire`` raises on a bad frame."""

    def bad(message: str) -> EnrolmentError:
        return EnrolmentError(f"enrolment payload: {message}", code="bad_request")

    if len(data) < ENROL_HEAD.size:
        raise bad(f"{len(data)} bytes is shorter than the {ENROL_HEAD.size}-byte preamble")
    magic, version, _, n_header = ENROL_HEAD.unpack_from(data)
    if magic != ENROL_MAGIC:
        raise bad(f"expected magic {ENROL_MAGIC!r}, got {magic!r}")
    if version != ENROL_VERSION:
        raise bad(f"unsupported version {version}; this build reads {ENROL_VERSION}")
    offset = ENROL_HEAD.size
    try:
        header = json.loads(data[offset : offset + n_header])
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise bad(f"header is not JSON ({exc})") from None
    offset += n_header
    if not isinstance(header, dict) or not isinstance(header.get("examples"), list):
        raise bad('header must be {"examples": [...], "threshold": ...}')
    threshold = header.get("threshold")
    if threshold is not None and not isinstance(threshold, (int, float)):
        raise bad(f"threshold must be a number or null, got {threshold!r}")
    if len(header["examples"]) > MAX_EXAMPLES:
        raise bad(f"{len(header['examples'])} examples is more than the limit of {MAX_EXAMPLES}")
    examples: list[Example] = []
    for i, entry in enumerate(header["examples"]):
        if not isinstance(entry, dict):
            raise bad(f"example {i}: expected an object")
        role, n_frame, n_mask, domain_id = (entry.get(k) for k in ("role", "frame", "mask", "domain_id"))
        if role not in ("positive", "negative"):
            raise bad(f"example {i}: role must be 'positive' or 'negative', got {role!r}")
        if not (isinstance(n_frame, int) and isinstance(n_mask, int) and n_frame > 0 and n_mask >= 0):
            raise bad(f"example {i}: 'frame' and 'mask' must be byte counts")
        if domain_id is not None and (isinstance(domain_id, bool) or not isinstance(domain_id, int)):
            raise bad(f"example {i}: domain_id must be an integer or null")
        if offset + n_frame + n_mask > len(data):
            raise bad(f"example {i}: the payload ends before its {n_frame + n_mask} bytes")
        frame = frame_from_wire(data[offset : offset + n_frame])
        offset += n_frame
        mask = None
        if n_mask:
            if n_mask != frame.depth.size:
                raise bad(f"example {i}: mask of {n_mask} bytes, the frame has {frame.depth.size} pixels")
            mask = np.frombuffer(data, np.uint8, n_mask, offset).reshape(frame.shape)
            offset += n_mask
        examples.append(Example(frame, mask, domain_id, role))
    if offset != len(data):
        raise bad(f"{len(data) - offset} bytes after the last example")
    return examples, None if threshold is None else float(threshold)


# --------------------------------------------------------------------------------------------
# command line: python -m service.targets build-negatives
# --------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m service.targets",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser(
        "build-negatives", help="rebuild models/generic_negatives.json from PennFudan"
    )
    build.add_argument("--data", help="data directory (default: $FCM_PEOPLE_DATA or ../shared/data)")
    build.add_argument("--prefix", default="FudanPed", help="image name prefix to take persons from")
    build.add_argument("--out", default=str(_REPO_MODELS / GENERIC_NEGATIVES_FILE))
    args = parser.parse_args(argv)
    from service.datasets import data_root

    data = data_root(args.data)
    negatives = build_generic_negatives(data, prefix=args.prefix)
    _write_json_atomic(negatives, Path(args.out))
    print(f"wrote {len(negatives['ids'])} histograms to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
