"""The target data set: enrol a person from k frames, find them in their other frames, and no one else.

Data: ``uc3m_people_rgbd`` (registered RGB-D, NiTE person masks; the same people in the same
clothes across frames) and PennFudan's Penn persons as extra negatives (colour only: their
body parts are split by mask rows; the Fudan persons are the shipped generic negatives, so the
Penn ones are held out).  Every frame goes through the shipped detector once
(``Detector.analyse``); a *detection* of a person is a domain judged human that overlaps their
mask most.  People (by looking at the frames, see ``service/person_boxes_uc3m_skeltrack.json``):

- ``woman``: ``breast/*``, light grey T-shirt, blue jeans, front, side and back, bending (19 of
  22 frames detected);
- ``alberto`` (dark grey jumper, jeans; 2 frames), ``alvaro`` (black jacket, grey trousers; 2),
  ``david_front`` (navy T-shirt, jeans; 2 of 3 detected), ``david_back`` (white T-shirt, dark
  shorts; 2 of 3), ``juggler`` (green T-shirt, black trousers; 3; a small arm fragment of
  juggling2 is a second detection of him);
- ``not a person``: two domains of ``empty_lab`` judged human (a robot, a coat on a stand).

Protocol, per target person and k: every k-subset of their detected frames (at most 20 drawn,
seeded) is enrolled through the service's own training (``train_collected``: the positives,
the other human domains of those frames and the generic negatives, threshold 0.65 before any
calibration); the target's other detected frames must be called the target (a frame counts when
any of the person's domains is: *true specific person*), and every other person's detection in
uc3m, the two non-person domains and the 262 Penn persons must not (*false target rate*, per
detection).  k goes up to the number of the person's frames minus one, so k = 3, 5, 10 are the
woman alone.  Fig. 8(b) of the paper: the accuracy of detecting the target, (targets called
target + others not called target) / all scored domains, against the threshold, pooled over
the k = 1 and k = 3 trials.

Run: ``python bench/target_dataset.py [--data ../shared/data] [--draws 20]``; prints Markdown.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from service.core.loading import load_detector  # noqa: E402
from service.datasets import data_root, uc3m_scenes  # noqa: E402
from service.targets import (  # noqa: E402
    load_generic_negatives,
    pennfudan_person_parts,
    shipped_generic_negatives,
)
from service.targets.enrolment import CollectedExamples, train_collected  # noqa: E402
from service.targets.negatives import GENERIC_PARTS_FILE  # noqa: E402

METHODS = ("paper", "parts")
KS = (1, 3, 5, 10)
THRESHOLDS = np.round(np.arange(0.05, 1.0, 0.05), 2)
_SINGLE = {"alberto": "alberto", "alvaro": "alvaro", "juggling": "juggler"}


def _who(scene: str, j: int) -> str:
    base = scene.split("/")[-1].rstrip("0123456789")
    if scene.startswith("uc3m:breast/"):
        return "woman" if j == 0 else "seated"
    if base == "david_arnaud":
        return ("david_front", "david_back")[j]
    return _SINGLE.get(base, base)


def collect(root: Path, detector: Any) -> list[dict[str, Any]]:
    """One record per human domain of the uc3m frames: scene, person, features of both methods."""
    records = []
    for scene in uc3m_scenes(root):
        frame = scene.load()
        if frame.color is None:
            continue
        analysis = detector.analyse(frame)
        persons = scene.persons(frame.depth)
        for i, (domain, mask) in enumerate(zip(analysis.detection.domains, analysis.masks, strict=True)):
            if not domain.is_human:
                continue
            x0, y0, x1, y1 = domain.box
            overlap = [int((p.mask[y0 : y1 + 1, x0 : x1 + 1] & mask).sum()) for p in persons]
            who = (
                "not a person"
                if not overlap or max(overlap) == 0
                else _who(scene.name, int(np.argmax(overlap)))
            )
            records.append(
                {
                    "scene": scene.name,
                    "who": who,
                    "paper": analysis.histograms[i],
                    "parts": analysis.part_features[i],
                    "pixels": domain.pixel_count,
                }
            )
    return records


def penn_features(root: Path, detector: Any) -> dict[str, np.ndarray]:
    persons = pennfudan_person_parts(
        root, [p.stem for p in sorted((root / "pennfudanped" / "PNGImages").glob("PennPed*.png"))]
    )
    return {
        "paper": np.array([detector.colour_histogram(px) for _, px, _ in persons]),
        "parts": np.array([detector.pixels_part_features(px, t) for _, px, t in persons]),
    }


def trials(records: list[dict[str, Any]], k: int, draws: int, rng: np.random.Generator):
    """``(person, enrolment scenes)`` for every person with more than k detected frames."""
    people = sorted({r["who"] for r in records if r["who"] not in ("not a person", "seated")})
    for who in people:
        scenes = sorted({r["scene"] for r in records if r["who"] == who})
        if len(scenes) <= k:
            continue
        subsets = list(itertools.combinations(scenes, k))
        if len(subsets) > draws:
            subsets = [subsets[i] for i in rng.choice(len(subsets), draws, replace=False)]
        for subset in subsets:
            yield who, set(subset)


def run(records, penn, detector, generic, method: str, k: int, draws: int) -> dict[str, Any]:
    rng = np.random.default_rng(k)
    out: dict[str, Any] = defaultdict(list)
    for who, enrolled in trials(records, k, draws, rng):
        pos = [r for r in records if r["who"] == who and r["scene"] in enrolled]
        # one positive per frame: the person's largest domain there
        best: dict[str, dict[str, Any]] = {}
        for r in pos:
            if r["scene"] not in best or r["pixels"] > best[r["scene"]]["pixels"]:
                best[r["scene"]] = r
        same = [r[method] for r in records if r["scene"] in enrolled and r["who"] != who]
        collected = CollectedExamples(
            [r[method] for r in best.values()], [], same, [{"frame_id": s} for s in best], []
        )
        start = time.perf_counter()
        result = train_collected(
            detector,
            "t",
            collected,
            generic=generic,
            threshold=0.65,
            command="bench",
            update="single",
            balance=True,
            start=start,
            method=method,  # type: ignore[arg-type]
        )
        out["enrol_ms"].append((time.perf_counter() - start) * 1000.0)
        model = result.model
        own = [r for r in records if r["who"] == who and r["scene"] not in enrolled]
        others = [r for r in records if r["who"] != who]
        u_own = model.membership(np.array([r[method] for r in own]))
        frames = sorted({r["scene"] for r in own})
        hit = [max(u for u, r in zip(u_own, own, strict=True) if r["scene"] == s) for s in frames]
        u_uc3m = model.membership(np.array([r[method] for r in others]))
        u_penn = model.membership(penn[method])
        out["who"].append(who)
        out["threshold"].append(model.threshold)
        out["tsp"].append(float(np.mean(np.array(hit) >= model.threshold)))
        out["frames"].append(len(frames))
        out["false_uc3m"].append(int((u_uc3m >= model.threshold).sum()))
        out["n_uc3m"].append(len(others))
        out["false_penn"].append(int((u_penn >= model.threshold).sum()))
        out["n_penn"].append(len(u_penn))
        out["curve_pos"].append(np.array(hit))
        out["curve_neg"].append(np.r_[u_uc3m, u_penn])
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", help="data directory (default: $FCM_PEOPLE_DATA or ../shared/data)")
    parser.add_argument("--draws", type=int, default=20, help="at most this many k-subsets per person")
    args = parser.parse_args()
    root = data_root(args.data)
    detector = load_detector(REPO / "models")
    generic = [
        load_generic_negatives(shipped_generic_negatives()),  # type: ignore[arg-type]
        load_generic_negatives(shipped_generic_negatives(name=GENERIC_PARTS_FILE)),  # type: ignore[arg-type]
    ]
    records = collect(root, detector)
    penn = penn_features(root, detector)
    counts = defaultdict(int)
    for r in records:
        counts[r["who"]] += 1
    print(
        "human detections: "
        + ", ".join(f"{w} {n}" for w, n in sorted(counts.items()))
        + f"; Penn persons {len(penn['paper'])}\n"
    )
    print(
        "| method | k | trials (people) | true specific person | false target, uc3m others | "
        "false target, Penn | false target, all | threshold (mean) | enrol ms (median) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    curves: dict[str, tuple[list, list]] = {m: ([], []) for m in METHODS}
    per_person: dict[tuple[str, int], dict[str, list[float]]] = {}
    for method in METHODS:
        for k in KS:
            out = run(records, penn, detector, generic, method, k, args.draws)
            if not out["tsp"]:
                continue
            fu, nu = sum(out["false_uc3m"]), sum(out["n_uc3m"])
            fp, npn = sum(out["false_penn"]), sum(out["n_penn"])
            people = len(set(out["who"]))
            print(
                f"| {method} | {k} | {len(out['tsp'])} ({people}) | {np.mean(out['tsp']):.3f} | "
                f"{fu / nu:.4f} ({fu}/{nu}) | {fp / npn:.4f} ({fp}/{npn}) | {(fu + fp) / (nu + npn):.4f} | "
                f"{np.mean(out['threshold']):.3f} | {np.median(out['enrol_ms']):.2f} |"
            )
            for who in sorted(set(out["who"])):
                sel = [i for i, w in enumerate(out["who"]) if w == who]
                per_person.setdefault((method, k), {})[who] = [
                    float(np.mean([out["tsp"][i] for i in sel])),
                    sum(out["false_uc3m"][i] + out["false_penn"][i] for i in sel)
                    / sum(out["n_uc3m"][i] + out["n_penn"][i] for i in sel),
                ]
            if k in (1, 3):
                curves[method][0].extend(out["curve_pos"])
                curves[method][1].extend(out["curve_neg"])
    print("\nper person (true specific person / false target, all):\n")
    print("| method | k | " + " | ".join(sorted({w for d in per_person.values() for w in d})) + " |")
    names = sorted({w for d in per_person.values() for w in d})
    print("|---|---|" + "---|" * len(names))
    for (method, k), d in per_person.items():
        cells = [f"{d[w][0]:.2f} / {d[w][1]:.3f}" if w in d else "" for w in names]
        print(f"| {method} | {k} | " + " | ".join(cells) + " |")
    print("\nFig. 8(b): accuracy of detecting the target against the threshold (k = 1 and 3 pooled):\n")
    print(
        "| threshold | " + " | ".join(f"{m}: accuracy / true specific / false target" for m in METHODS) + " |"
    )
    print("|---|" + "---|" * len(METHODS))
    for t in THRESHOLDS:
        cells = []
        for m in METHODS:
            pos = np.concatenate(curves[m][0])
            neg = np.concatenate(curves[m][1])
            acc = ((pos >= t).sum() + (neg < t).sum()) / (len(pos) + len(neg))
            cells.append(f"{acc:.4f} / {(pos >= t).mean():.3f} / {(neg >= t).mean():.4f}")
        print(f"| {t:.2f} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
