"""Target enrolment and multi-target detection cost (prints figures, asserts nothing).

1. Enrolment from 10 frames (``service.targets.enrol``): the depth of ``tests/fixtures/person.pcd``
   (640 x 480) with the person painted with real clothing pixels of PennFudan persons (when
   ../shared/data is present; random colours otherwise), one mask per frame, generic negatives.
   Split into the examples (one detector pass per frame: segmentation, shape, histograms) and
   the training (FCM), and the training alone from 10 histograms + 152 generic negatives.
   Target: <= 50 ms.
2. Detection with 0, 1, 2, 5 and 10 targets loaded on the same frame: total and colour stage,
   for targets of the ``parts`` method (the default) and of the paper's, and the cost per
   target per frame (the colour stage's growth per extra target; the first target of a method
   also pays for its features, the histogram or the body parts of each human domain).
3. Enrolment *by reference* from 10 recently detected frames (``service.recent.RecentFrames``
   filled as the service fills it, then ``service.targets.enrol_by_reference``; and through
   ``TargetRegistry.enrol_references``, which also writes the profile), with no target loaded
   (the cache keeps each person's colour box; histograms computed at enrolment) and with one
   loaded (the cache keeps detection's histograms).  Target: <= 50 ms.
4. What the cache adds to every detection (``detect_kept`` + ``RecentFrames.keep`` against
   ``detect``), its bytes per frame and the bound (32 frames x 8 robots into 64 MiB), and the
   two alternatives it was chosen between: every human histogram computed eagerly, or the whole
   colour image + gated label image kept.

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
from service.recent import RecentFrames  # noqa: E402
from service.targets import (  # noqa: E402
    Example,
    FrameRef,
    TargetRegistry,
    enrol,
    enrol_by_reference,
    load_generic_negatives,
    pennfudan_person_pixels,
    shipped_generic_negatives,
    train_target,
)
from service.targets.negatives import GENERIC_PARTS_FILE  # noqa: E402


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
    detector.part_table  # noqa: B018  likewise (the body-part table of the parts method)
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
    generic = [
        load_generic_negatives(shipped_generic_negatives()),  # type: ignore[arg-type]
        load_generic_negatives(shipped_generic_negatives(name=GENERIC_PARTS_FILE)),  # type: ignore[arg-type]
    ]
    examples = [Example(f, mask) for f in frames]
    print(f"frames: 10 x {base.shape[1]}x{base.shape[0]} person.pcd depth, person painted with {source}")
    print(f"{len(generic[0].ids)} generic negatives; median (min) of {args.repeat} runs; target <= 50 ms\n")

    print("| enrolment from 10 frames | method | median ms | min ms |")
    print("|---|---|---|---|")
    models = {}
    for method in ("parts", "paper"):
        parts: dict[str, list[float]] = {"examples_ms": [], "training_ms": [], "total_ms": []}
        for _ in range(args.repeat):
            result = enrol(detector, "bench", examples, generic=generic, method=method)  # type: ignore[arg-type]
            for key in parts:
                parts[key].append(result.timings[key])
        models[method] = result.model
        for key, values in parts.items():
            print(f"| {key} | {method} | {statistics.median(values):.1f} | {min(values):.1f} |")
    histograms = np.array([detector.analyse(f).histograms[human.id] for f in frames])
    n_generic = len(generic[0].ids)
    med, low = _median_ms(lambda: train_target(histograms, generic[0].histograms, name="bench"), args.repeat)
    print(f"| training only (10 histograms + {n_generic} negatives) | paper | {med:.2f} | {low:.2f} |")
    features = np.array([detector.analyse(f).part_features[human.id] for f in frames])
    med, low = _median_ms(
        lambda: train_target(features, generic[1].histograms, name="bench", method="parts"), args.repeat
    )
    print(f"| training only (10 examples + {n_generic} negatives) | parts | {med:.2f} | {low:.2f} |")
    med, low = _median_ms(lambda: detector.analyse(frames[0]), args.repeat)
    print(f"| one frame's detector pass (analyse) | {med:.1f} | {low:.1f} |")

    print(
        "\n| method | targets loaded | detect median ms | colour stage median ms | per extra target "
        "per frame ms |"
    )
    print("|---|---|---|---|---|")
    for method, model in models.items():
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
            print(f"| {method} | {n} | {statistics.median(totals):.1f} | {c:.3f} | {extra} |")
        stacked = np.repeat(features if method == "parts" else histograms, 1, axis=0)[:1]
        med, _ = _median_ms(lambda: model.memberships(stacked), 200)  # noqa: B023
        print(f"| {method} | membership of one domain for one target, alone | | {med:.4f} | |")
    model = models["parts"]

    with_target = detector.with_targets({"t0": replace(model, name="t0")})
    _by_reference(
        args.repeat, frames, generic, {"no target loaded": detector, "one target loaded": with_target}
    )
    _cache_cost(args.repeat, frames, {"no target loaded": detector, "one target loaded": with_target})
    return 0


def _by_reference(repeat: int, frames, generic, detectors) -> None:
    import shutil
    import tempfile

    print(
        "\n| enrolment by reference from 10 recent frames | examples ms | training ms | total ms | "
        "via registry (+ file write) ms |"
    )
    print("|---|---|---|---|---|")
    for label, det in detectors.items():
        recent = RecentFrames(32)
        for f in frames:
            recent.keep("r1", f, det.detect_kept(f))
        refs = [FrameRef("r1", f.frame_id, 0) for f in frames]
        parts: dict[str, list[float]] = {"examples_ms": [], "training_ms": [], "total_ms": []}
        for _ in range(repeat):
            result = enrol_by_reference(det, "bench", refs, recent, generic=generic)
            for key in parts:
                parts[key].append(result.timings[key])
        folder = Path(tempfile.mkdtemp())
        try:
            registry = TargetRegistry(det, folder, generic=generic, recent=recent)
            med, _ = _median_ms(lambda: registry.enrol_references("bench", refs), repeat)  # noqa: B023
        finally:
            shutil.rmtree(folder)
        cells = " | ".join(f"{statistics.median(v):.2f}" for v in parts.values())
        print(f"| {label} | {cells} | {med:.2f} |")


def _cache_cost(repeat: int, frames, detectors) -> None:
    n = max(60, repeat * 8)
    print(
        f"\n| recent-frames cache, per detection (median of {n}, interleaved) | detect ms | "
        "detect_kept + keep ms | added ms | kept bytes/frame |"
    )
    print("|---|---|---|---|---|")
    for label, det in detectors.items():
        recent = RecentFrames(32)
        plain, kept = [], []
        for i in range(n):
            f = frames[i % len(frames)]
            start = time.perf_counter()
            det.detect(f)
            mid = time.perf_counter()
            recent.keep("r1", f, det.detect_kept(f))
            end = time.perf_counter()
            plain.append((mid - start) * 1000.0)
            kept.append((end - mid) * 1000.0)
        entry = recent.get("r1", frames[0].frame_id)
        assert entry is not None
        p, k = statistics.median(plain), statistics.median(kept)
        diffs = statistics.median(b - a for a, b in zip(plain, kept, strict=True))
        print(f"| {label} | {p:.2f} | {k:.2f} | {diffs:+.3f} | {entry.nbytes} |")
    det = detectors["no target loaded"]
    analysis = det.detect_kept(frames[0])
    keep_only = _median_ms(lambda: RecentFrames(32).keep("r1", frames[0], analysis), n)[0]
    human = [i for i, d in enumerate(analysis.detection.domains) if d.is_human]

    def eager() -> None:
        for i in human:
            x0, y0, x1, y1 = analysis.detection.domains[i].box
            det.colour_histogram(frames[0].color[y0 : y1 + 1, x0 : x1 + 1][analysis.masks[i]])

    eager_ms = _median_ms(eager, n)[0]
    whole = frames[0].color.nbytes + frames[0].depth.size * 4  # colour + int32 gated labels
    print(
        f"\nkeep() alone (copying {len(human)} person box(es)): {keep_only:.3f} ms; alternatives: "
        f"eager histograms of the {len(human)} human domain(s) {eager_ms:.2f} ms per frame, "
        f"whole colour + gated labels {whole} bytes per frame"
    )
    bound = RecentFrames(32, 64 * 1024 * 1024)
    for robot in range(8):
        for i in range(32):
            f = frames[i % len(frames)]
            bound.keep(f"r{robot}", replace(f, frame_id=f"{robot}-{i}"), analysis)
    stats = bound.stats()
    print(
        f"bound: 8 robots x 32 frames, no target loaded -> {stats['frames']} frames kept, "
        f"{stats['bytes'] / 2**20:.1f} MiB (limit {stats['max_bytes'] / 2**20:.0f} MiB), "
        f"{stats['evicted']} evicted"
    )


if __name__ == "__main__":
    raise SystemExit(main())
