"""Benchmark and accuracy report of the floor fit (``service/core/floor_fit.py``): prints figures,
never asserts.

    /work/venv/bin/python bench/bench_floor_fit.py [--runs 30] [--seeds 8] [--no-data]

Single thread (OpenMP/BLAS pinned to one thread before numpy is imported).  Reports:

1. time per 640x480 frame, median and minimum over ``--runs`` calls, for the full search (no
   prior), a tracking prior (the frame's own fit, ``given=False``) and a given floor
   (``given=True``), beside the ratio to a fixed reference workload timed in the same run (the
   one of ``bench/bench_core.py``: the machine is shared, the ratio moves less than the ms);
2. accuracy on synthetic rooms ray-cast from known poses (``tests/test_floor_fit.py``);
3. with ``../shared/data``: accuracy against the hand-made reference planes
   (``service/floor_references.json``): angle, offset ``d`` at the camera, and mean distance
   of the marked floor pixels to the fitted plane; then real frames re-rendered from known
   camera moves (the moves of the tests, then larger ones that leave the floor as a strip at an
   image edge); then what every real frame family gives and how much the fit varies over
   ``--seeds`` seeds.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import collections  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "bench"))

from bench_core import reference_workload  # noqa: E402  the same yardstick as the core bench
from test_floor_fit import (  # noqa: E402
    KINECT,
    POSES,
    RERENDERED,
    floor_height_error_mm,
    furnished_room,
    load_references,
    moves_for,
    reference_points,
    rerender,
    rotation,
)

from service.core.floor_fit import FloorFitSettings, fit_floor, plane_angle_deg, sensor_pose  # noqa: E402
from service.core.frame import FloorPlane, Intrinsics  # noqa: E402

STRESS_MOVES = [(0.0, 20.0, 0.0), (0.0, -10.0, 0.0), (0.4, 15.0, 5.0), (0.2, 25.0, 10.0), (0.5, 0.0, 12.0)]


def timed(call: Callable[[], object], runs: int) -> tuple[float, float, float]:
    """Median and minimum wall time, and median CPU time of this thread, of ``call`` in ms
    (after two warm-up calls).  On a shared machine the wall time also counts the waits for a
    core; the CPU time does not."""
    call()
    call()
    wall, cpu = [], []
    for _ in range(runs):
        start, start_cpu = time.perf_counter(), time.thread_time()
        call()
        wall.append((time.perf_counter() - start) * 1000.0)
        cpu.append((time.thread_time() - start_cpu) * 1000.0)
    return float(np.median(wall)), float(np.min(wall)), float(np.median(cpu))


def errors(fit_plane: FloorPlane | None, truth: FloorPlane) -> str:
    if fit_plane is None:
        return "none"
    return f"{plane_angle_deg(fit_plane, truth):5.2f} deg {abs(fit_plane.d - truth.d) * 1000:4.0f} mm"


def bench_timing(frames: list[tuple[str, np.ndarray, Intrinsics]], runs: int, reference_ms: float) -> None:
    print(
        f"\n== time per frame, ms: wall median / min and CPU median over {runs} runs "
        "(x ref = wall median / reference median)"
    )
    print(
        f"{'frame':44s} {'no prior':>21s} {'x ref':>6s} {'tracking prior':>21s} {'given floor':>21s}  result"
    )
    medians, cpus = [], []
    for name, depth, intrinsics in frames:
        fit = fit_floor(depth, intrinsics)
        prior = fit.plane if fit.plane is not None else FloorPlane.from_sensor_pose(1.0)
        full = timed(partial(fit_floor, depth, intrinsics), runs)
        medians.append(full[0])
        cpus.append(full[2])
        tracking = timed(partial(fit_floor, depth, intrinsics, prior=prior), runs)
        given = timed(partial(fit_floor, depth, intrinsics, prior=prior, given=True), runs)
        cells = [f"{m:6.3f} / {n:5.3f} / {c:5.3f}" for m, n, c in (full, tracking, given)]
        print(f"{name:44s} {cells[0]} {full[0] / reference_ms:6.3f} {cells[1]} {cells[2]}  {fit.source}")
    print(
        f"all frames, no prior: median of wall medians {np.median(medians):.3f} ms "
        f"(worst {max(medians):.3f}), "
        f"median of CPU medians {np.median(cpus):.3f} ms (worst {max(cpus):.3f}); "
        f"x ref {np.median(medians) / reference_ms:.3f}"
    )


def bench_synthetic() -> list[tuple[str, np.ndarray, Intrinsics]]:
    print("\n== synthetic rooms (Kinect-like noise, two boxes, two people): error of the fitted floor")
    frames = []
    for height, pitch, roll in POSES:
        depth = furnished_room(height, pitch, roll)
        fit = fit_floor(depth, KINECT)
        truth = FloorPlane.from_sensor_pose(height, pitch, roll)
        name = f"synthetic h {height} pitch {pitch:+.0f} roll {roll:+.0f}"
        print(f"{name:44s} {fit.source:7s} {errors(fit.plane, truth)}  rms {fit.rms_mm:5.1f} mm")
        frames.append((name, depth, KINECT))
    return frames


def bench_references(scenes: dict) -> None:
    print("\n== reference planes (service/floor_references.json): fit without prior")
    header = f"{'frame':44s} {'source':7s} {'angle, offset d':>18s} {'on floor':>9s}"
    print(f"{header}  fitted pose (h m, pitch, roll)")
    steep = FloorFitSettings(max_pitch_deg=50.0)
    for name, entry in load_references().items():
        frame = scenes[name].load()
        reference = FloorPlane(*entry["plane"])
        fit = fit_floor(frame.depth, frame.intrinsics)
        label = ""
        if fit.plane is None and abs(entry["pitch_deg"]) > FloorFitSettings().max_pitch_deg:
            fit = fit_floor(frame.depth, frame.intrinsics, settings=steep)
            label = " (none at 35 deg; max_pitch_deg=50)"
        on_floor, pose = "", ""
        if fit.plane is not None:
            marked = reference_points(frame.depth, frame.intrinsics, entry["polygons"])
            on_floor = f"{floor_height_error_mm(fit.plane, marked):6.1f} mm"
            height, pitch, roll = sensor_pose(fit.plane)
            pose = f"{height:.3f} {pitch:+.1f} {roll:+.1f}"
        print(f"{name:44s} {fit.source:7s} {errors(fit.plane, reference):>18s} {on_floor:>9s}  {pose}{label}")


def bench_rerendered(scenes: dict) -> None:
    references = load_references()
    for title, moves_of in (
        ("the tests' moves", moves_for),
        (
            "larger moves (floor left as a strip at an image edge, or past the tilt bound)",
            lambda pitch: STRESS_MOVES,
        ),
    ):
        print(
            f"\n== re-rendered real frames, {title}: worst over the moves, then per move the angle (deg), "
            "offset d (mm) and mean distance of the moved reference floor pixels to the fit (mm)"
        )
        for name in [*RERENDERED, "pcl:office1", "uc3m:depth/empty_lab"]:
            entry = references[name]
            frame = scenes[name].load()
            reference = FloorPlane(*entry["plane"])
            marked = reference_points(frame.depth, frame.intrinsics, entry["polygons"])
            cells, worst_angle, worst_mm, worst_floor, missed = [], 0.0, 0.0, 0.0, 0
            for lift, pitch, roll in moves_of(entry["pitch_deg"]):
                depth, truth = rerender(
                    frame.depth, frame.intrinsics, reference, lift_m=lift, pitch_deg=pitch, roll_deg=roll
                )
                fit = fit_floor(depth, frame.intrinsics)
                if fit.plane is None:
                    missed += 1
                    cells.append("none")
                    continue
                moved = (rotation(pitch, roll) @ (marked - lift * reference.normal).T).T
                angle, offset = plane_angle_deg(fit.plane, truth), abs(fit.plane.d - truth.d) * 1000
                on_floor = floor_height_error_mm(fit.plane, moved)
                worst_angle, worst_mm, worst_floor = (
                    max(worst_angle, angle),
                    max(worst_mm, offset),
                    max(worst_floor, on_floor),
                )
                cells.append(f"{angle:.1f}/{offset:.0f}/{on_floor:.0f}")
            print(
                f"{name:36s} worst {worst_angle:4.2f} deg {worst_mm:4.0f} mm, floor {worst_floor:3.0f} mm, "
                f"{missed} none  [{', '.join(cells)}]"
            )


def family(name: str) -> str:
    if name.startswith("uc3m:breast/"):
        return "uc3m:breast"
    if name.startswith("uc3m:depth/"):
        return name  # a handful, each with its own scene
    return name.split(":")[0] if not name.startswith("pcl:grabber") else "pcl:grabber"


def bench_families(scenes: dict, seeds: int) -> None:
    print(f"\n== every real frame: the result (seed 0) and, over {seeds} seeds, sources and spread")
    by_family: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    breast = []
    for name, scene in scenes.items():
        frame = scene.load()
        fits = [fit_floor(frame.depth, frame.intrinsics, rng_seed=seed) for seed in range(seeds)]
        by_family[family(name)][fits[0].source] += 1
        planes = [fit.plane for fit in fits if fit.plane is not None]
        spread = ""
        if planes:
            heights = [plane.d for plane in planes]
            angle = max(plane_angle_deg(planes[0], plane) for plane in planes)
            spread = f"h {min(heights):.3f}-{max(heights):.3f} m, normals within {angle:.1f} deg"
        if name.startswith("uc3m:breast/") and fits[0].plane is not None:
            breast.append(fits[0].plane)
        counts = dict(collections.Counter(fit.source for fit in fits))
        print(f"{name:44s} {fits[0].source:7s} {counts!s:28s} {spread}  | {fits[0].reason}")
    print("\n-- per family (seed 0):")
    for name, counts in by_family.items():
        print(f"{name:44s} {dict(counts)}")
    if breast:
        d = np.array([plane.d for plane in breast])
        median = FloorPlane(*np.median([plane.as_tuple() for plane in breast], axis=0))
        angles = [plane_angle_deg(plane, median) for plane in breast]
        print(
            f"uc3m:breast (one fixed camera, {len(breast)} frames): "
            f"height {d.min():.3f}-{d.max():.3f} m "
            f"(spread {(d.max() - d.min()) * 1000:.0f} mm, sd {d.std() * 1000:.1f} mm), "
            f"normals within {max(angles):.2f} deg of their median"
        )


def real_frames(scenes: dict) -> list[tuple[str, np.ndarray, Intrinsics]]:
    chosen = [
        "uc3m:depth/alberto1",
        "uc3m:depth/empty_lab",
        "pcl:office1",
        "pcl:region_growing_rgb_tutorial",
        "pcl:grabber:frame_20121214T142255.814212",
        "open3d:nyu",
        "uva:00003",
        "skeltrack:82823944",
        "mosd:test/test0",
    ]
    return [
        (name, scenes[name].load().depth, scenes[name].load().intrinsics) for name in chosen if name in scenes
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=30, help="timed calls per frame and mode")
    parser.add_argument("--seeds", type=int, default=8, help="seeds per real frame for the spread")
    parser.add_argument("--no-data", action="store_true", help="synthetic frames only")
    args = parser.parse_args()

    workload = reference_workload()
    reference_ms, reference_min, reference_cpu = timed(workload, 50)
    print(
        f"reference workload: wall median {reference_ms:.3f} ms, min {reference_min:.3f} ms, "
        f"CPU median {reference_cpu:.3f} ms (README: 1.92 ms median on the idle machine)"
    )
    frames = bench_synthetic()
    scenes: dict = {}
    if not args.no_data:
        try:
            from service import datasets

            root = datasets.data_root()
        except FileNotFoundError as error:
            print(f"\n(no real frames: {error})")
        else:
            listed = (
                datasets.depth_scenes(root) + datasets.uc3m_scenes(root) + datasets.skeltrack_scenes(root)
            )
            scenes = {scene.name: scene for scene in listed}
            frames += real_frames(scenes)
    bench_timing(frames, args.runs, reference_ms)
    if scenes:
        bench_references(scenes)
        bench_rerendered(scenes)
        bench_families(scenes, args.seeds)


if __name__ == "__main__":
    main()
