"""Which FCM training separates a target's clothes best: "converge" or one update, balanced or not.

Held out: every Penn person of PennFudan (the shipped generic negatives are the Fudan persons,
``models/generic_negatives.json``).  Two protocols, threshold 0.65 (§6.2):

- **bands**: for each Penn person, enrol on the mask rows ``y % 8 < 4`` (one positive, the
  generic negatives), test on the rows ``y % 8 >= 4`` (must be target) and on the second band of
  every other Penn person (must not be).  Interleaved bands keep shirt and trousers in both.
- **pairs**: the same person in two consecutive images, labelled by looking at the crops
  (PennPed00069:1 = 00070:1 navy polo + khaki shorts; 00069:2 = 00070:2 grey T-shirt + white
  shorts; 00013:1 = 00014:1 grey top + navy shorts; 00013:3 = 00014:4 navy jacket): enrol on the
  first image (negatives: the other persons of that image + generic), test on the second image's
  persons.

Run: ``python bench/measure_target_training.py [--data ../shared/data]``; prints a table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from service.core.colour import fuzzy_colour_histogram
from service.core.detector import colour_lut
from service.datasets import data_root
from service.targets import (
    load_generic_negatives,
    shipped_generic_negatives,
    train_target,
)

PAIRS = [
    ("PennPed00069:1", "PennPed00070:1"),
    ("PennPed00069:2", "PennPed00070:2"),
    ("PennPed00013:1", "PennPed00014:1"),
    ("PennPed00013:3", "PennPed00014:4"),
]
MODES = [("single", True), ("single", False), ("converge", True), ("converge", False)]
THRESHOLD = 0.65


def penn_persons(root: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """person id -> (whole, band A, band B) histograms (pixels as in the generic negatives)."""
    lut = colour_lut(2.0)
    folder = root / "pennfudanped"
    out = {}
    kernel = np.ones((3, 3), np.uint8)
    for path in sorted((folder / "PNGImages").glob("PennPed*.png")):
        rgb = np.ascontiguousarray(cv2.imread(str(path))[:, :, ::-1])
        labels = cv2.imread(str(folder / "PedMasks" / f"{path.stem}_mask.png"), cv2.IMREAD_UNCHANGED)
        rows = np.arange(labels.shape[0])[:, None] % 8 < 4
        for k in (int(v) for v in np.unique(labels) if v > 0):
            mask = cv2.erode((labels == k).astype(np.uint8), kernel, iterations=2) > 0
            if mask.sum() < 500:
                continue
            hist = [fuzzy_colour_histogram(rgb[m], lut=lut) for m in (mask, mask & rows, mask & ~rows)]
            out[f"{path.stem}:{k}"] = (hist[0], hist[1], hist[2])
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data")
    args = parser.parse_args()
    persons = penn_persons(data_root(args.data))
    generic = load_generic_negatives(shipped_generic_negatives()).histograms
    ids = list(persons)
    same = {a: b for a, b in PAIRS} | {b: a for a, b in PAIRS}
    print(f"{len(ids)} held-out Penn persons, {len(generic)} generic negatives, threshold {THRESHOLD}")
    print(
        "| update | balanced | bands TPR | bands TNR | bands bal. acc. | bands AUC | pairs: target found, "
        "others rejected, target ranked first |"
    )
    print("|---|---|---|---|---|---|---|")
    for update, balance in MODES:
        tp, tn, auc = [], [], []
        for t in ids:
            model = train_target(persons[t][1][None], generic, name="t", update=update, balance=balance)
            others = [o for o in ids if o != t and o != same.get(t)]
            u_t = float(model.membership(persons[t][2][None])[0])
            u_o = model.membership(np.array([persons[o][2] for o in others]))
            tp.append(u_t >= THRESHOLD)
            tn.append(float(np.mean(u_o < THRESHOLD)))
            auc.append(float(np.mean(u_o < u_t)))
        found = rejected = first = n_rejected = 0
        for a, b in PAIRS:
            image_a, image_b = a.split(":")[0], b.split(":")[0]
            frame_others = [persons[o][0] for o in ids if o.startswith(image_a + ":") and o != a]
            negatives = np.vstack([np.array(frame_others).reshape(-1, 13), generic])
            model = train_target(persons[a][0][None], negatives, name="t", update=update, balance=balance)
            in_b = [o for o in ids if o.startswith(image_b + ":")]
            u = dict(zip(in_b, model.membership(np.array([persons[o][0] for o in in_b])), strict=True))
            found += u[b] >= THRESHOLD
            rejected += sum(u[o] < THRESHOLD for o in in_b if o != b)
            n_rejected += len(in_b) - 1
            first += max(u, key=lambda o: u[o]) == b
        bal = (np.mean(tp) + np.mean(tn)) / 2
        print(
            f"| {update} | {'yes' if balance else 'no'} | {np.mean(tp):.3f} | {np.mean(tn):.3f} "
            f"| {bal:.3f} | "
            f"{np.mean(auc):.3f} | {found}/{len(PAIRS)}, {rejected}/{n_rejected}, {first}/{len(PAIRS)} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
