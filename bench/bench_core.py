"""Benchmark of the detection core: prints figures, never asserts a time.

    /work/venv/bin/python bench/bench_core.py [--runs 30] [--no-data] [--no-pcl] [--cprofile] [--stages]
                                              [--added-stages-only]

Single thread (OpenMP/BLAS/OpenCV pinned to one thread before numpy is imported).  For every
real 640x480 frame: the per-stage timings of ``Detector.detect`` (the shipped models in
``models/``, via ``load_detector``) and the wall time of the call, as median and minimum over
``--runs`` calls, each beside its ratio to a fixed reference workload measured in the same
run (the machine is shared: the ratio moves less with the load than the milliseconds do).
Then the cost of the paper's resampling (delta = 0.1 px) against a fixed n = 256, FCM training
on 100 samples (80 features, 50/50), and PCL's people detector on the same frames when
``bench/pcl_people/pcl_people`` is built (``bench/pcl_people/build.sh``).

Targets: whole pipeline <= 5 ms per 640x480 frame, >= 6x faster than PCL's people
detector on the same frame; training <= 1.5 ms for 100 samples.  The stages the default added
to the paper's (the floor fit, the person candidates, the person checks) <= 1 ms together: the
first section prints, per frame, the medians and minima of ``floor_ms``, ``candidates_ms`` and
``gating_ms`` (the paper's size gate, ~0.02 ms, and the checks after it) and of their sum per
call (``--added-stages-only`` prints that section alone, for before/after runs).  Where a frame misses the
target, the per-stage profile says where the time goes (``--cprofile`` adds cProfile's top
entries; ``--stages`` times the steps of the per-domain work one by one: the mask and upper-half
pass, the resize, the dilation and border following, the resampling and the frame's FFT batch,
the result contours, the JSON text and, for frames with colour, the fuzzy colour histograms).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import dataclasses  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from service.core.backproject import backproject  # noqa: E402
from service.core.detector import Detector, segment_frame  # noqa: E402
from service.core.fcm import FuzzyCMeans  # noqa: E402
from service.core.frame import FloorPlane, Frame, Intrinsics  # noqa: E402
from service.core.io import frame_from_files, frame_from_pcd  # noqa: E402
from service.core.loading import load_detector  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures"
PCL_BINARY = REPO / "bench" / "pcl_people" / "pcl_people"
PCL_SVM = REPO.parent / "shared" / "anchors" / "pcl" / "trainedLinearSVMForPeopleDetectionWithHOG.yaml"
PIPELINE_TARGET_MS = 5.0
ADDED_STAGES_TARGET_MS = 1.0
ADDED_STAGES = ("floor_ms", "candidates_ms", "gating_ms")
TRAINING_TARGET_MS = 1.5
PCL_TARGET_RATIO = 6.0


@dataclasses.dataclass
class BenchFrame:
    name: str
    frame: Frame
    pcd: Path | None = None  # the PCD it was read from, for PCL


@dataclasses.dataclass
class Figures:
    median: float
    minimum: float

    @classmethod
    def of(cls, values: list[float]) -> Figures:
        return cls(float(np.median(values)), float(np.min(values)))


def repeat(call: Callable[[], object], runs: int, warmup: int = 3) -> list[float]:
    """Wall times of ``runs`` calls in ms, after ``warmup`` untimed ones."""
    for _ in range(warmup):
        call()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        call()
        times.append((time.perf_counter() - start) * 1000.0)
    return times


def reference_workload() -> Callable[[], object]:
    """A fixed numpy workload of the pipeline's kind (float32 arithmetic on a 640x480 image,
    a sort, a gather): the yardstick for the ratios."""
    rng = np.random.default_rng(0)
    image = rng.random((480, 640), dtype=np.float32)
    order = rng.permutation(image.size)

    def work() -> object:
        a = image[:, 1:] - image[:, :-1]
        b = a * a
        b += a
        keep = b < 0.25
        return np.sort(image.reshape(-1)[order[:50_000]]), np.flatnonzero(keep).size

    return work


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------


def bench_frames(use_data: bool) -> list[BenchFrame]:
    frames = [
        BenchFrame("fixture:person.pcd", frame_from_pcd(FIXTURES / "person.pcd"), FIXTURES / "person.pcd"),
        BenchFrame(
            "fixture:office1_png",
            frame_from_files(
                FIXTURES / "office1_depth_mm.png",
                FIXTURES / "office1_rgb.png",
                intrinsics=Intrinsics(525.0, 525.0, 320.0, 240.0),
            ),
        ),
    ]
    if not use_data:
        return frames
    try:
        from service.datasets import data_root, depth_scenes

        scenes = depth_scenes(data_root())
    except FileNotFoundError as exc:
        print(f"(no shared data: {exc})")
        return frames
    for scene in scenes:
        wanted = scene.name.startswith("uva:") or (
            scene.path.is_relative_to(data_root() / "pcl_kinect_scenes") and scene.name != "pcl:office1"
        )
        if wanted:
            pcd = scene.path if scene.path.suffix == ".pcd" else None
            frames.append(BenchFrame(scene.name, scene.load(), pcd))
    return frames


def level_ground(frame: Frame) -> FloorPlane:
    """PCL needs a ground plane; these frames come without one.  Assume a level camera with the
    floor 2 cm below the lowest point the frame shows."""
    points = backproject(frame.depth, frame.intrinsics)
    lowest_m = float(points.y[points.valid].max()) / 1000.0
    return FloorPlane(0.0, -1.0, 0.0, max(lowest_m, 0.1) + 0.02)


def pcl_people_command(pcd: Path, ground: FloorPlane, frame: Frame, runs: int, warmup: int = 2) -> list[str]:
    """The command line of the PCL people-detector program on one PCD file."""
    k = frame.intrinsics
    return [
        str(PCL_BINARY),
        str(pcd),
        "--svm",
        str(PCL_SVM),
        "--ground",
        ",".join(f"{v:.6f}" for v in ground.as_tuple()),
        "--intrinsics",
        f"{k.fx},{k.fy},{k.cx},{k.cy}",
        "--runs",
        str(runs),
        "--warmup",
        str(warmup),
    ]


def write_pcd(frame: Frame, path: Path) -> None:
    """An organized binary PCD (x y z rgb, metres, NaN where no reading) of ``frame``."""
    points = backproject(frame.depth, frame.intrinsics)
    xyz = np.stack([points.x, points.y, points.z], axis=-1) / 1000.0
    xyz[~points.valid] = np.nan
    colour = frame.color if frame.color is not None else np.full((*frame.shape, 3), 128, np.uint8)
    packed = (
        (colour[..., 0].astype(np.uint32) << 16) | (colour[..., 1].astype(np.uint32) << 8) | colour[..., 2]
    )
    data = np.concatenate([xyz.astype(np.float32), packed.view(np.float32)[..., None]], axis=-1)
    rows, cols = frame.shape
    header = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        f"WIDTH {cols}\nHEIGHT {rows}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {rows * cols}\nDATA binary\n"
    )
    path.write_bytes(header.encode("ascii") + np.ascontiguousarray(data).tobytes())


# --------------------------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------------------------


def bench_pipeline(
    detector: Detector, item: BenchFrame, runs: int, reference_ms: float, *, profile: bool
) -> Figures:
    frame = item.frame
    timings: list[dict[str, float]] = []

    def call() -> None:
        timings.append(detector.detect(frame).timings)

    wall = repeat(call, runs)
    timings = timings[-runs:]
    result = detector.detect(frame)
    whole = Figures.of(wall)
    status = "meets" if whole.median <= PIPELINE_TARGET_MS else "MISSES"
    print(
        f"\n{item.name}: {result.n_domains} domains, {len(result.domains)} gated, "
        f"{sum(d.is_human for d in result.domains)} human"
    )
    print(f"  {'stage':<16}{'median ms':>10}{'min ms':>9}{'x ref':>8}{'share':>7}")
    total = float(np.median([t["total_ms"] for t in timings]))
    for stage in timings[0]:
        values = Figures.of([t[stage] for t in timings])
        share = f"{100 * values.median / total:5.0f}%" if stage != "total_ms" else ""
        print(
            f"  {stage:<16}{values.median:>10.3f}{values.minimum:>9.3f}"
            f"{values.median / reference_ms:>8.2f}{share:>7}"
        )
    print(
        f"  {'detect() wall':<16}{whole.median:>10.3f}{whole.minimum:>9.3f}"
        f"{whole.median / reference_ms:>8.2f}"
        f"   target <= {PIPELINE_TARGET_MS:g} ms: {status}"
    )
    if whole.median > PIPELINE_TARGET_MS:
        ranked = sorted((float(np.median([t[s] for t in timings])), s) for s in timings[0] if s != "total_ms")
        top = ", ".join(f"{s} {v:.2f}" for v, s in ranked[::-1][:3])
        print(f"  where the time goes (largest stages): {top}")
        if profile:
            print_cprofile(lambda: detector.detect(frame), 10)
    return whole


def bench_added_stages(detector: Detector, items: list[BenchFrame], runs: int, reference_ms: float) -> None:
    """The stages of the default that the paper has not: the floor fit (``floor_ms``), the
    person candidates (``candidates_ms``) and the person checks (inside ``gating_ms``, with the
    paper's size gate), per frame, from the timings of ``runs`` ``detect`` calls; the sum is
    taken per call, then its median and minimum."""
    print(
        f"\nadded stages (floor fit + person candidates + size gate and person checks), ms, "
        f"median / min of {runs} detect() calls; target: sum <= {ADDED_STAGES_TARGET_MS:g} ms"
    )
    print(f"  {'frame':<40}" + "".join(f"{s:>15}" for s in (*ADDED_STAGES, "sum")) + f"{'x ref':>7}")
    sums_by_frame = []
    for item in items:
        timings = []
        for _ in range(3):
            detector.detect(item.frame)
        for _ in range(runs):
            timings.append(detector.detect(item.frame).timings)
        columns = [[t[s] for t in timings] for s in ADDED_STAGES]
        columns.append([sum(t[s] for s in ADDED_STAGES) for t in timings])
        figures = [Figures.of(c) for c in columns]
        sums_by_frame.append(figures[-1].median)
        status = "meets" if figures[-1].median <= ADDED_STAGES_TARGET_MS else "MISSES"
        cells = "".join(f"{f.median:>8.3f} /{f.minimum:>5.3f}" for f in figures)
        print(f"  {item.name:<40}{cells}{figures[-1].median / reference_ms:>7.2f}  {status}")
    print(
        f"  sum over frames: median of the per-frame medians {np.median(sums_by_frame):.3f} ms, "
        f"largest {max(sums_by_frame):.3f} ms"
    )


def print_cprofile(call: Callable[[], object], top: int) -> None:
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(10):
        call()
    profiler.disable()
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(top)
    lines = [line for line in text.getvalue().splitlines() if line.strip()]
    start = next(i for i, line in enumerate(lines) if "ncalls" in line)
    print("  cProfile, 10 calls, by own time:")
    for line in lines[start : start + top + 1]:
        print("    " + line.replace(str(REPO) + "/", ""))


def bench_resampling(detector: Detector, item: BenchFrame, runs: int) -> None:
    """The descriptor stage with the paper's delta = 0.1 px against a fixed n = 256 (the default
    config's choice is the lead's; this prints the cost of both)."""
    seg = segment_frame(item.frame, detector.config)
    indices = [int(i) for i in seg.gated]
    if not indices:
        return
    masks = [seg.domain_mask(i) for i in indices]
    cells = []
    for label, config in (
        ("delta=0.1px", detector.config.with_changes(resample_points=0, resample_step_px=0.1)),
        ("n=256", detector.config.with_changes(resample_points=256)),
    ):

        def call(config: object = config) -> None:
            for i, mask in zip(indices, masks, strict=True):
                seg.shape_features(i, mask, config)  # type: ignore[arg-type]

        cells.append(f"{label} {Figures.of(repeat(call, runs)).median:.3f} ms")
    print(f"  descriptors of {len(indices)} domains: " + ", ".join(cells))


def bench_stages(detector: Detector, item: BenchFrame, runs: int) -> None:
    """The per-domain work of ``Detector.detect`` step by step (summed over the gated domains;
    medians of ``runs`` calls of each step on its own, so they do not add up to the stage)."""
    from service.core import _outline
    from service.core.colour import domain_colour_histogram
    from service.core.contour import dilated_outer_contour, outer_contour
    from service.core.features import _resize_levels_top_left, domains_shape_features
    from service.core.fourier import _resample_xy, descriptors_of_samples
    from service.core.results import detection_to_json

    config = detector.config
    seg = segment_frame(item.frame, config)
    indices = [int(i) for i in seg.gated]
    if not indices or not config.normalised_rows or config.contour != "closed":
        return
    labels, height, stats = seg.labelling.labels, seg.height, seg.stats
    boxes = [seg.box(i) for i in indices]
    domains = [
        (labels[y0 : y1 + 1, x0 : x1 + 1], height[y0 : y1 + 1, x0 : x1 + 1]) for x0, y0, x1, y1 in boxes
    ]
    thresholds = [0.5 * (float(stats.height_min[i]) + float(stats.height_max[i])) for i in indices]
    masks, uppers, upper_boxes = [], [], []
    for (box_labels, box_heights), i, threshold in zip(domains, indices, thresholds, strict=True):
        mask, upper = np.empty(box_labels.shape, np.uint8), np.empty(box_labels.shape, np.uint8)
        upper_boxes.append(
            _outline.label_upper_pass(
                box_labels, box_heights, int(stats.domain[i]), threshold, 255, mask, upper
            )
        )
        masks.append(mask.view(bool))
        uppers.append(upper)

    def passes() -> None:
        for (box_labels, box_heights), i, threshold, mask, upper in zip(
            domains, indices, thresholds, masks, uppers, strict=True
        ):
            _outline.label_upper_pass(
                box_labels, box_heights, int(stats.domain[i]), threshold, 255, mask.view(np.uint8), upper
            )

    def resize(upper: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        left, top, width, rows = box
        return _resize_levels_top_left(upper, config.normalised_rows / rows, top + rows, left + width)

    resized = [resize(u, b) for u, b in zip(uppers, upper_boxes, strict=True)]
    outline_of = lambda levels: dilated_outer_contour(levels, threshold=128, dilation_px=config.dilation_px)  # noqa: E731
    outlines = [outline_of(levels) for levels in resized]
    n = config.resample_points
    samples = [_resample_xy(o, closed=True, step=config.resample_step_px, n_segments=n) for o in outlines]
    x, y = np.array([s[0] for s in samples]), np.array([s[1] for s in samples])
    detection = detector.detect(item.frame)
    steps: list[tuple[str, Callable[[], object]]] = [
        ("mask + upper half", passes),
        ("resize", lambda: [resize(u, b) for u, b in zip(uppers, upper_boxes, strict=True)]),
        ("dilate + trace", lambda: [outline_of(levels) for levels in resized]),
        ("resample", lambda: [_resample_xy(o, closed=True, step=0.1, n_segments=n) for o in outlines]),
        ("FFT batch", lambda: descriptors_of_samples(x, y, order=config.fourier_order)),
        (
            "descriptors",
            lambda: domains_shape_features(
                labels,
                height,
                boxes,
                stats.domain[indices],
                stats.height_min[indices],
                stats.height_max[indices],
                config,
            ),
        ),
        ("result contours", lambda: [outer_contour(m, simplify=True) for m in masks]),
        ("JSON text", lambda: detection_to_json(detection)),
    ]
    if item.frame.color is not None:
        colour, lut = item.frame.color, detector.colour_lut
        steps.append(
            (
                "colour histograms",
                lambda: [
                    domain_colour_histogram(colour, b, m, lut=lut) for b, m in zip(boxes, masks, strict=True)
                ],
            )
        )
    cells = [f"{name} {Figures.of(repeat(call, runs)).median:.3f}" for name, call in steps]
    print(f"  steps of the {len(indices)} gated domains, ms: " + ", ".join(cells))


def training_samples() -> tuple[np.ndarray, np.ndarray, str]:
    """100 samples, 80 features, 50 human / 50 non-human: real P-type descriptors of PennFudan
    and MPEG-7 silhouettes when the shared data is present, else two Gaussian clusters."""
    try:
        from service.core.config import DetectorConfig
        from service.core.features import silhouette_shape_features
        from service.datasets import data_root, mpeg7_silhouettes, pennfudan_silhouettes

        root = data_root()
        config = DetectorConfig()
        rows, labels = [], []
        for silhouettes, label in ((pennfudan_silhouettes(root), 0), (mpeg7_silhouettes(root), 1)):
            for silhouette in silhouettes[:: max(len(silhouettes) // 50, 1)][:50]:
                rows.append(silhouette_shape_features(silhouette.mask, config)[0])
                labels.append(label)
        return np.asarray(rows), np.asarray(labels), "real descriptors (PennFudan 50 / MPEG-7 50)"
    except (FileNotFoundError, ValueError) as exc:
        rng = np.random.default_rng(0)
        X = np.concatenate([rng.normal(0.0, 1.0, (50, 80)), rng.normal(1.5, 1.0, (50, 80))])
        return X, np.repeat([0, 1], 50), f"synthetic Gaussian clusters ({exc})"


def bench_training(runs: int, reference_ms: float) -> None:
    X, y, what = training_samples()
    print(f"\nFCM training, {X.shape[0]} samples x {X.shape[1]} features, {what}:")
    for update in ("converge", "single"):
        model = FuzzyCMeans(n_clusters=2, m=1.6, update=update, random_state=0)  # type: ignore[arg-type]
        times = Figures.of(repeat(lambda model=model: model.fit(X, y), max(runs, 20)))
        status = "meets" if times.median <= TRAINING_TARGET_MS else "MISSES"
        print(
            f"  update={update:<9} median {times.median:.3f} ms, min {times.minimum:.3f} ms, "
            f"x ref {times.median / reference_ms:.2f}, {model.n_iter_} centre updates; "
            f"target <= {TRAINING_TARGET_MS:g} ms: {status}"
        )


def bench_pcl(items: list[BenchFrame], ours: dict[str, Figures], detector: Detector, runs: int) -> None:
    print("\nPCL's people detector (GroundBasedPeopleDetectionApp, PCL 1.13, its defaults):")
    if not PCL_BINARY.is_file():
        print("  PCL baseline not built: run bench/pcl_people/build.sh")
        return
    if not PCL_SVM.is_file():
        print(f"  PCL's SVM file not found at {PCL_SVM}: skipped")
        return
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as scratch:
        for item in items:
            frame = item.frame
            ground = frame.floor or level_ground(frame)
            pcd = item.pcd
            if pcd is None:
                pcd = Path(scratch) / "frame.pcd"
                write_pcd(frame, pcd)
            command = pcl_people_command(pcd, ground, frame, runs)
            done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
            if done.returncode != 0:
                print(f"  {item.name}: pcl_people failed: {done.stderr.strip()[-300:]}")
                continue
            report = json.loads(done.stdout.strip().splitlines()[-1])
            grounded = dataclasses.replace(frame, floor=ground)
            same_floor = Figures.of(repeat(lambda f=grounded: detector.detect(f), runs))
            people = sum(d["is_person"] for d in report["detections"])
            ratio = report["median_ms"] / ours[item.name].median
            status = "meets" if ratio >= PCL_TARGET_RATIO else "MISSES"
            print(
                f"  {item.name:<44} PCL median {report['median_ms']:7.2f} ms (min {report['min_ms']:6.2f}), "
                f"{len(report['detections'])} clusters, {people} people; "
                f"ours {ours[item.name].median:6.2f} ms "
                f"(with PCL's ground {same_floor.median:6.2f}); PCL / ours = {ratio:5.1f}x "
                f"(target >= {PCL_TARGET_RATIO:g}x: {status})"
            )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=30, help="timed runs per figure (>= 20)")
    parser.add_argument("--no-data", action="store_true", help="only the test fixtures, not ../shared/data")
    parser.add_argument("--no-pcl", action="store_true", help="skip PCL's people detector")
    parser.add_argument(
        "--cprofile", action="store_true", help="cProfile top entries where a target is missed"
    )
    parser.add_argument(
        "--stages", action="store_true", help="time the steps of the per-domain work one by one"
    )
    parser.add_argument(
        "--added-stages-only",
        action="store_true",
        help="only the floor fit, person candidates and checks section",
    )
    args = parser.parse_args(argv)
    runs = max(args.runs, 20)

    reference = Figures.of(repeat(reference_workload(), 50))
    print(
        f"single thread; median (min) of {runs} runs after 3 warm-up calls; "
        f"numpy {np.__version__}, cv2 {cv2.__version__}"
    )
    print(
        f"reference workload: median {reference.median:.3f} ms, min {reference.minimum:.3f} ms "
        "('x ref' = figure / reference median)"
    )
    detector = load_detector()
    items = bench_frames(not args.no_data)
    bench_added_stages(detector, items, runs, reference.median)
    if args.added_stages_only:
        return 0
    ours: dict[str, Figures] = {}
    for item in items:
        ours[item.name] = bench_pipeline(detector, item, runs, reference.median, profile=args.cprofile)
        bench_resampling(detector, item, runs)
        if args.stages:
            bench_stages(detector, item, runs)
    bench_training(runs, reference.median)
    if not args.no_pcl:
        bench_pcl(items, ours, detector, runs)
    print(
        "\nsummary: detect() median ms per frame: "
        + ", ".join(f"{k} {v.median:.2f}" for k, v in ours.items())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
