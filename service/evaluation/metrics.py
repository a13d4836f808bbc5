"""The paper's evaluation (§6.2, Table 3, Fig. 8), as pure functions over arrays.

Definitions (over *domains*, as §6.2: "among 93 domains"):

- a gated domain is **human** when it matches a labelled person: domains and persons are paired
  greedily by descending mask IoU, one to one, and a pair counts when IoU >= 0.5
  (:func:`greedy_match`); it is a **target domain** when that person is a target;
- **accuracy** = (correctly detected persons + correctly detected non-persons) / all domains;
- **true human** = correctly detected persons / human domains ("detected" = membership >= the
  shape model's threshold);
- **true specific person** = target domains detected as human *and* as target (target membership
  >= the target model's threshold, the target detector runs on domains judged human, §5.2) /
  target domains; only over frames that have registered colour;
- **true non-human** = non-human domains not detected as human / non-human domains;
- the target curve of Fig. 8(b): (correctly detected targets + correctly detected non-targets) /
  all domains of the frames with colour, against the target threshold.

The paper counts only the domains segmentation and gating produce, so a person who never becomes
a gated domain is not in its figures.  :func:`attribute_person` says for every labelled person
where the pipeline lost it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "IOU_THRESHOLD",
    "MERGED_SHARE",
    "STAGES",
    "PaperMetrics",
    "PersonOutcome",
    "attribute_person",
    "box_iou",
    "box_iou_matrix",
    "greedy_match",
    "human_curve",
    "mask_box",
    "mask_iou",
    "overlaps_with_domains",
    "paper_metrics",
    "target_curve",
]

IOU_THRESHOLD = 0.5
# A person whose best domain holds at least this share of the person's pixels, yet matches it
# with IoU < 0.5, lies in a domain that also covers much else: segmentation merged it.
MERGED_SHARE = 0.5

DETECTED = "detected"
MERGED = "segmentation merged"
SPLIT = "segmentation split"
GATING = "gating dropped"
REJECTED = "classifier rejected"
STAGES = (DETECTED, MERGED, SPLIT, GATING, REJECTED)

THRESHOLDS = np.round(np.arange(0.0, 1.0001, 0.01), 2)


# --------------------------------------------------------------------------------------------
# overlap and matching
# --------------------------------------------------------------------------------------------


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of one shape (0 when both are empty)."""
    if a.shape != b.shape:
        raise ValueError(f"masks must have one shape, got {a.shape} and {b.shape}")
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """``(x0, y0, x1, y1)`` inclusive bounding box of a non-empty bool mask."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        raise ValueError("mask is empty: no bounding box")
    return int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """IoU of two ``(x0, y0, x1, y1)`` boxes in inclusive pixel coordinates."""
    return float(box_iou_matrix(np.asarray([a], float), np.asarray([b], float))[0, 0])


def box_iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` ``(n, 4)`` with every box of ``b`` ``(m, 4)``, inclusive pixels."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ix = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]) + 1
    iy = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]) + 1
    inter = np.clip(ix, 0, None) * np.clip(iy, 0, None)
    area_a = (a[:, 2] - a[:, 0] + 1) * (a[:, 3] - a[:, 1] + 1)
    area_b = (b[:, 2] - b[:, 0] + 1) * (b[:, 3] - b[:, 1] + 1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def greedy_match(iou: np.ndarray, threshold: float = IOU_THRESHOLD) -> list[tuple[int, int, float]]:
    """One-to-one pairs ``(row, column, iou)`` of an IoU matrix, greedily by descending IoU,
    keeping pairs with IoU >= ``threshold``; ties go to the lower row, then column."""
    iou = np.asarray(iou, dtype=np.float64)
    if iou.ndim != 2:
        raise ValueError(f"iou must be a 2-D matrix, got shape {iou.shape}")
    rows, cols = np.nonzero(iou >= threshold)
    order = np.lexsort((cols, rows, -iou[rows, cols]))
    used_r: set[int] = set()
    used_c: set[int] = set()
    pairs = []
    for r, c in zip(rows[order].tolist(), cols[order].tolist(), strict=True):
        if r in used_r or c in used_c:
            continue
        used_r.add(r)
        used_c.add(c)
        pairs.append((r, c, float(iou[r, c])))
    return pairs


def overlaps_with_domains(labels: np.ndarray, n_domains: int, person: np.ndarray) -> np.ndarray:
    """Pixels of ``person`` (bool ``(H, W)``) in each domain of the label image ``labels``
    (int ``(H, W)``, -1 = no domain), shape ``(n_domains,)``."""
    if labels.shape != person.shape:
        raise ValueError(f"person mask has shape {person.shape}, the label image {labels.shape}")
    inside = labels[person]
    return np.bincount(inside[inside >= 0], minlength=n_domains).astype(np.int64)


# --------------------------------------------------------------------------------------------
# where a person was lost
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PersonOutcome:
    """What became of one labelled person: ``stage`` is one of :data:`STAGES`.

    ``best_domain`` is the domain with the highest IoU, ``best_iou`` that IoU, ``share`` the
    fraction of the person's pixels inside the domain that holds most of them, ``pieces`` the
    number of domains holding at least 10 % of the person.
    """

    stage: str
    best_domain: int
    best_iou: float
    share: float
    pieces: int


def attribute_person(
    overlap: np.ndarray,
    person_pixels: int,
    domain_pixels: np.ndarray,
    gated: np.ndarray,
    said_human: np.ndarray,
    matched: int | None,
    *,
    threshold: float = IOU_THRESHOLD,
    merged_share: float = MERGED_SHARE,
) -> PersonOutcome:
    """The stage that lost a person (or ``"detected"``).

    Parameters
    ----------
    overlap : ndarray of int, shape (n_domains,)
        The person's pixels in every domain of the frame, gated or not.
    person_pixels : int
        The person's pixels in total (those without a depth reading or removed with the floor
        belong to no domain).
    domain_pixels : ndarray of int, shape (n_domains,)
        Every domain's pixel count.
    gated : ndarray of bool, shape (n_domains,)
        Whether each domain passed the size gate.
    said_human : ndarray of bool, shape (n_domains,)
        Whether each domain was judged human (False where not gated).
    matched : int or None
        The gated domain paired with this person by :func:`greedy_match`, if any.

    Notes
    -----
    In order: matched to a gated domain -> ``detected`` or ``classifier rejected``; some domain
    with IoU >= ``threshold`` exists but was not gated -> ``gating dropped``; otherwise the
    domain holding most of the person holds at least ``merged_share`` of it (so it must also
    cover much else) -> ``segmentation merged``; else the person is spread over several domains
    (or has no domain) -> ``segmentation split``.  A gated domain with IoU >= 0.5 that was paired
    with another person (two people in one domain) ends up ``segmentation merged``.
    """
    overlap = np.asarray(overlap, dtype=np.int64)
    domain_pixels = np.asarray(domain_pixels, dtype=np.int64)
    if person_pixels <= 0:
        return PersonOutcome(SPLIT, -1, 0.0, 0.0, 0)
    union = person_pixels + domain_pixels - overlap
    iou = np.where(union > 0, overlap / np.maximum(union, 1), 0.0)
    best = int(np.argmax(iou)) if len(iou) else -1
    best_iou = float(iou[best]) if best >= 0 else 0.0
    most = int(np.argmax(overlap)) if len(overlap) else -1
    share = float(overlap[most]) / person_pixels if most >= 0 else 0.0
    pieces = int(np.count_nonzero(overlap >= 0.1 * person_pixels))
    if matched is not None:
        stage = DETECTED if bool(said_human[matched]) else REJECTED
        m_iou = float(iou[matched])
        return PersonOutcome(stage, int(matched), m_iou, share, pieces)
    not_gated = ~np.asarray(gated, dtype=bool)
    if best >= 0 and best_iou >= threshold and not_gated[best]:
        return PersonOutcome(GATING, best, best_iou, share, pieces)
    if share >= merged_share:
        return PersonOutcome(MERGED, most, float(iou[most]), share, pieces)
    return PersonOutcome(SPLIT, best, best_iou, share, pieces)


# --------------------------------------------------------------------------------------------
# the four metrics
# --------------------------------------------------------------------------------------------


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


@dataclass(frozen=True)
class PaperMetrics:
    """§6.2's four metrics with their counts; a ratio is None where its denominator is 0.

    ``target_note`` says why true specific person is None ("" when it is a number).
    """

    n_domains: int
    n_human: int
    n_non_human: int
    n_target: int
    correct: int
    correct_human: int
    correct_non_human: int
    correct_target: int
    accuracy: float | None
    true_human: float | None
    true_specific_person: float | None
    true_non_human: float | None
    target_note: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def paper_metrics(
    is_human: np.ndarray,
    said_human: np.ndarray,
    is_target: np.ndarray | None = None,
    said_target: np.ndarray | None = None,
    target_scored: np.ndarray | None = None,
    *,
    target_note: str = "",
) -> PaperMetrics:
    """The four metrics over domains.

    Parameters
    ----------
    is_human, said_human : ndarray of bool, shape (n,)
        Ground truth and decision of the human detector for every domain.
    is_target, said_target : ndarray of bool, shape (n,), optional
        Ground truth (a target person) and decision of the target detector (False where it did
        not run); ``said_target`` counts only together with ``said_human``.
    target_scored : ndarray of bool, shape (n,), optional
        Domains whose frame has registered colour and a target model (default: none), the only
        ones true specific person is computed over.
    target_note : str
        Why true specific person is unavailable, reported when it is None.
    """
    is_human = np.asarray(is_human, dtype=bool)
    said_human = np.asarray(said_human, dtype=bool)
    if is_human.shape != said_human.shape or is_human.ndim != 1:
        raise ValueError(
            f"is_human and said_human must be 1-D of one length, got {is_human.shape}, {said_human.shape}"
        )
    n = len(is_human)
    zeros = np.zeros(n, dtype=bool)
    is_target = zeros if is_target is None else np.asarray(is_target, dtype=bool)
    said_target = zeros if said_target is None else np.asarray(said_target, dtype=bool)
    scored = zeros if target_scored is None else np.asarray(target_scored, dtype=bool)
    if not (is_target.shape == said_target.shape == scored.shape == (n,)):
        raise ValueError("target arrays must have the shape of is_human")
    if (is_target & ~is_human).any():
        raise ValueError("a target domain must be a human domain")
    correct_human = int(np.count_nonzero(is_human & said_human))
    correct_non_human = int(np.count_nonzero(~is_human & ~said_human))
    targets = is_target & scored
    n_target = int(np.count_nonzero(targets))
    correct_target = int(np.count_nonzero(targets & said_human & said_target))
    true_specific = _ratio(correct_target, n_target)
    note = ""
    if true_specific is None:
        note = target_note or "n/a (no target domain in a frame with colour)"
    return PaperMetrics(
        n_domains=n,
        n_human=int(np.count_nonzero(is_human)),
        n_non_human=int(np.count_nonzero(~is_human)),
        n_target=n_target,
        correct=correct_human + correct_non_human,
        correct_human=correct_human,
        correct_non_human=correct_non_human,
        correct_target=correct_target,
        accuracy=_ratio(correct_human + correct_non_human, n),
        true_human=_ratio(correct_human, int(np.count_nonzero(is_human))),
        true_specific_person=true_specific,
        true_non_human=_ratio(correct_non_human, int(np.count_nonzero(~is_human))),
        target_note=note,
    )


def human_curve(
    membership: np.ndarray, is_human: np.ndarray, thresholds: np.ndarray = THRESHOLDS
) -> list[dict[str, float | int | None]]:
    """Fig. 8(a): accuracy, true human and true non-human at every threshold (human if
    membership >= threshold)."""
    membership = np.asarray(membership, dtype=np.float64)
    is_human = np.asarray(is_human, dtype=bool)
    rows: list[dict[str, float | int | None]] = []
    for t in thresholds:
        m = paper_metrics(is_human, membership >= t)
        rows.append(
            {
                "threshold": float(t),
                "accuracy": m.accuracy,
                "true_human": m.true_human,
                "true_non_human": m.true_non_human,
                "correct": m.correct,
                "n_domains": m.n_domains,
            }
        )
    return rows


def target_curve(
    target: np.ndarray,
    said_human: np.ndarray,
    is_target: np.ndarray,
    thresholds: np.ndarray = THRESHOLDS,
) -> list[dict[str, float | int | None]]:
    """Fig. 8(b): accuracy of detecting target = (correct targets + correct non-targets) / all
    domains, against the target threshold, over the domains of frames with colour.

    ``target`` holds the target membership (NaN where the target detector did not run, i.e. the
    domain was not judged human); a domain is declared target when judged human and its
    membership >= the threshold.
    """
    target = np.asarray(target, dtype=np.float64)
    said_human = np.asarray(said_human, dtype=bool)
    is_target = np.asarray(is_target, dtype=bool)
    n = len(target)
    rows: list[dict[str, float | int | None]] = []
    for t in thresholds:
        said = said_human & (np.nan_to_num(target, nan=-1.0) >= t)
        correct_t = int(np.count_nonzero(said & is_target))
        correct_n = int(np.count_nonzero(~said & ~is_target))
        rows.append(
            {
                "threshold": float(t),
                "accuracy": _ratio(correct_t + correct_n, n),
                "true_specific_person": _ratio(correct_t, int(np.count_nonzero(is_target))),
                "correct": correct_t + correct_n,
                "n_domains": n,
            }
        )
    return rows
