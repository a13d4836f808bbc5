"""Target enrolment and multi-target detection cost (prints figures, asserts nothing).

1. Enrolment from 10 frames (``service.targets.enrol``): the depth of ``tests/fixtures/person.pcd``
   (640 x 480) with the person painted with real clothing pixels of PennFudan persons (when
   ../shared/data is present; random colours otherwise), one mask per frame, generic negatives.
   Split into the examples (one detector pass per frame: segmentation, shape, histograms) and
   the training (FCM), and the training alone from 10 histograms + 152 generic negatives.
   Target: <= 50 ms.
2. Detection with 0, 1, 2, 5 and 10 targets loaded on the same frame: total and colour stage.

Run: ``python bench/bench_targets.py [--repeat 15]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from service.core.io import frame_from_pcd  # noqa: E402
from service.core.loading import load_detector  # noqa: E402
from service.datasets import data_root  # noqa: E402
from service.targets import (  # noqa: E402
    Example,
    enrol,
    load_generic_negatives,
    pennfudan_person_pixels,
    shipped_generic_negatives,
    train_target,
)


def _median_ms(fn, repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(times), min(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    detector = load_detector(REPO / "models")
    detector.colour_lut  # noqa: B018  built once per process, not part of an enrolment
    base = frame_from_pcd(REPO / "tests" / "fixtures" / "person.pcd", frame_id="person.pcd")
    analysis = detector.analyse(base)
    human = next(d for d in analysis.detection.domains if d.is_human)
    x0, y0, x1, y1 = human.box
    mask = np.zeros(base.shape, bool)
    mask[y0 : y1 + 1, x0 : x1 + 1] = analysis.masks[human.id]
    rng = np.random.default_rng(0)
    try:
        stems = [f"PennPed000{i}" for i in range(60, 72)]
        pools = [px for _, px in pennfudan_person_pixels(data_root(None), stems)]
        source = f"PennFudan pixels of {len(pools)} persons"
    except FileNotFoundError:
        pools = [rng.integers(0, 256, (5000, 3), dtype=np.uint8) for _ in range(10)]
        source = "random colours (no ../shared/data)"

    def painted(i: int):
        colour = np.full((*base.shape, 3), 60, np.uint8)
        pool = pools[i % len(pools)]
        colour[mask] = pool[rng.integers(0, len(pool), int(mask.sum()))]
        return replace(base, color=colour, frame_id=f"f{i}")

    frames = [painted(i) for i in range(10)]
    generic = load_generic_negatives(shipped_generic_negatives())
    examples = [Example(f, mask) for f in frames]
    print(f"frames: 10 x {base.shape[1]}x{base.shape[0]} person.pcd depth, person painted with {source}")
    print(f"{len(generic.ids)} generic negatives; median (min) of {args.repeat} runs; target <= 50 ms\n")

    parts: dict[str, list[float]] = {"examples_ms": [], "training_ms": [], "total_ms": []}
    for _ in range(args.repeat):
        result = enrol(detector, "bench", examples, generic=generic)
        for key in parts:
            parts[key].append(result.timings[key])
    print("| enrolment from 10 frames | median ms | min ms |")
    print("|---|---|---|")
    for key, values in parts.items():
        print(f"| {key} | {statistics.median(values):.1f} | {min(values):.1f} |")
    histograms = np.array([detector.analyse(f).histograms[human.id] for f in frames])
    med, low = _median_ms(lambda: train_target(histograms, generic.histograms, name="bench"), args.repeat)
    print(f"| training only (10 histograms + {len(generic.ids)} negatives) | {med:.2f} | {low:.2f} |")
    med, low = _median_ms(lambda: detector.analyse(frames[0]), args.repeat)
    print(f"| one frame's detector pass (analyse) | {med:.1f} | {low:.1f} |")

    print("\n| targets loaded | detect median ms | colour stage median ms | per extra target ms |")
    print("|---|---|---|---|")
    model = result.model
    baseline = None
    for n in (0, 1, 2, 5, 10):
        det = detector.with_targets({f"t{i}": replace(model, name=f"t{i}") for i in range(n)})
        totals, colour = [], []
        for _ in range(args.repeat * 2):
            timings = det.detect(frames[1]).timings
            totals.append(timings["total_ms"])
            colour.append(timings["colour_ms"])
        c = statistics.median(colour)
        if n == 1:
            baseline = c
        extra = "" if n < 2 or baseline is None else f"{(c - baseline) / (n - 1):.3f}"
        print(f"| {n} | {statistics.median(totals):.1f} | {c:.3f} | {extra} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
