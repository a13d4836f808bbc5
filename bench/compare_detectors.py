"""fcm-people (default and paper) against HOG+SVM and PCL's people detector on the same frames,
in one run: a Markdown table like the paper's Table 3, with each detector's time per frame.

    /work/venv/bin/python bench/compare_detectors.py DATASET [--no-hog] [--no-pcl] [--json OUT.json]

DATASET is an RGB-D set in the evaluation layout (``fcm-people dataset build OUT`` makes
``OUT/rgbd`` from ../shared/data).  The baselines are optional installs:

- HOG+SVM: OpenCV's default people detector, which exists only in OpenCV 4.x, runs in its own
  environment (``bench/baselines/setup.sh`` -> ``bench/baselines/.venv``) as a subprocess
  (``bench/baselines/hog_people.py``).  It needs an image: frames with registered colour give
  it the colour image; depth-only frames give it the **depth rendered as gray** (near bright,
  1-99 percentile stretch, no reading black): it was never trained on such images.
- PCL: ``pcl::people::GroundBasedPeopleDetectionApp`` through ``bench/pcl_people/pcl_people``
  (``bench/pcl_people/build.sh``) with PCL's trained SVM (``../shared/anchors/pcl``) and PCL's
  defaults.  It needs a ground plane: the frame's floor, else (none of the shared frames has
  one) a level camera with the floor 2 cm below the lowest point seen (``bench_core.level_ground``).
  Its person clusters become image boxes the way PCL's own HOG stage crops them: from the
  projected top and bottom points, width = height / 2, centred on the projected centre.

Metrics, the same candidate set for every detector (documented in the README): the candidates
of a frame are fcm-people's (default mode) gated domains plus every labelled person that no
gated domain matches (mask IoU >= 0.5): a candidate is human when it matches a person (the
person's own box for the latter).  A detector "detects" a candidate as human when one of its
human boxes has box IoU >= 0.5 with the candidate's box (one to one, greedy by IoU); for
fcm-people the human boxes are those of its domains judged human.  The four metrics of §6.2 are
then computed over these candidates.  The second table gives fcm-people's figures the paper's
way, over its own gated domains only (what ``fcm-people evaluate`` prints).

Times: single thread (OMP/BLAS/OpenCV pinned), per frame: fcm-people ``Detector.detect`` wall
time (one call per frame after one warm-up call), HOG ``detectMultiScale`` (in its process, after
a warm-up), PCL ``setInputCloud + setGround + compute`` (median of ``--pcl-runs`` runs per frame,
timed inside the C++ program).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_core import PCL_BINARY, PCL_SVM, level_ground, pcl_people_command, write_pcd  # noqa: E402

from service.core.frame import Frame  # noqa: E402
from service.core.loading import load_detector  # noqa: E402
from service.evaluation.layout import LabelledFrame, read_rgbd_dataset  # noqa: E402
from service.evaluation.metrics import box_iou_matrix, greedy_match, paper_metrics  # noqa: E402
from service.evaluation.run import FrameResult, RgbdEvaluation, evaluate_rgbd  # noqa: E402

HOG_PYTHON = HERE / "baselines" / ".venv" / "bin" / "python"
HOG_SCRIPT = HERE / "baselines" / "hog_people.py"


@dataclass
class Candidate:
    frame: str
    box: tuple[int, int, int, int]
    is_human: bool
    is_target: bool
    kind: str  # "domain" or "person"


@dataclass
class Row:
    name: str
    boxes: dict[str, list[tuple[int, int, int, int]]] = field(default_factory=dict)
    ms: list[float] = field(default_factory=list)
    note: str = ""
    available: bool = True


def depth_as_gray(depth: np.ndarray) -> np.ndarray:
    """8-bit gray rendering of a depth image for HOG: near bright, far dark, no reading black."""
    valid = depth > 0
    gray = np.zeros(depth.shape, dtype=np.uint8)
    if valid.any():
        lo, hi = np.percentile(depth[valid], [1, 99])
        gray[valid] = (255 - 200 * (depth[valid].clip(lo, hi) - lo) / max(hi - lo, 1.0)).astype(np.uint8)
    return gray


def candidates_of(result: FrameResult) -> list[Candidate]:
    out = [Candidate(result.frame, d.box, d.truth_human, d.truth_target, "domain") for d in result.domains]
    out += [
        Candidate(result.frame, p.box, True, p.target, "person") for p in result.persons if p.domain is None
    ]
    return out


def detected(cands: list[Candidate], boxes: list[tuple[int, int, int, int]]) -> tuple[np.ndarray, int]:
    """Which candidates a detector's human boxes detect, and how many boxes matched none."""
    said = np.zeros(len(cands), dtype=bool)
    matched = 0
    if cands and boxes:
        iou = box_iou_matrix(np.array([c.box for c in cands]), np.array(boxes))
        for r, _, _ in greedy_match(iou):
            said[r] = True
            matched += 1
    return said, len(boxes) - matched


# --------------------------------------------------------------------------------------------
# baselines
# --------------------------------------------------------------------------------------------


def run_hog(frames: list[tuple[LabelledFrame, Frame]], scratch: Path, python: Path) -> Row:
    row = Row("HOG+SVM (OpenCV 4)")
    if not python.is_file():
        row.available, row.note = False, f"not installed: run bench/baselines/setup.sh ({python} missing)"
        return row
    items: list[dict[str, str]] = []
    gray = 0
    for labelled, frame in frames:
        path = scratch / f"hog-{len(items):04d}.png"
        if frame.color is not None:
            cv2.imwrite(str(path), frame.color[..., ::-1])
        else:
            cv2.imwrite(str(path), depth_as_gray(frame.depth))
            gray += 1
        items.append({"id": labelled.id, "image": str(path)})
    done = subprocess.run(
        [str(python), str(HOG_SCRIPT)],
        input=json.dumps({"frames": items}),
        capture_output=True,
        text=True,
        check=False,
        env=dict(os.environ, OMP_NUM_THREADS="1"),
    )
    if done.returncode != 0:
        row.available, row.note = False, f"hog_people.py failed: {done.stderr.strip()[-300:]}"
        return row
    lines = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    for item in lines:
        if "id" in item and "boxes" in item:
            row.boxes[item["id"]] = [tuple(b) for b in item["boxes"]]
            row.ms.append(float(item["ms"]))
    version = next((item["opencv"] for item in lines if "opencv" in item), "?")
    row.name = f"HOG+SVM (OpenCV {version})"
    row.note = f"{gray} of {len(frames)} frames are depth-only: HOG saw the depth rendered as gray"
    return row


def pcl_boxes(report: dict, frame: Frame) -> list[tuple[int, int, int, int]]:
    """PCL's person clusters as image boxes, as its HOG stage crops them (PersonClassifier)."""
    k = frame.intrinsics
    rows, cols = frame.shape

    def project(p: list[float]) -> tuple[float, float]:
        x, y, z = p
        return k.fx * x / z + k.cx, k.fy * y / z + k.cy

    boxes = []
    for det in report["detections"]:
        if not det["is_person"]:
            continue
        (uc, _), (_, v_top), (_, v_bottom) = (
            project(det["centre_m"]),
            project(det["top_m"]),
            project(det["bottom_m"]),
        )
        height = v_bottom - v_top
        half = height / 4.0  # width = height / 2
        x0, x1 = max(round(uc - half), 0), min(round(uc + half), cols - 1)
        y0, y1 = max(round(v_top), 0), min(round(v_bottom), rows - 1)
        if x1 >= x0 and y1 >= y0:
            boxes.append((x0, y0, x1, y1))
    return boxes


def run_pcl(frames: list[tuple[LabelledFrame, Frame]], scratch: Path, runs: int) -> Row:
    row = Row("PCL ground-based people detector")
    if not PCL_BINARY.is_file():
        row.available, row.note = False, f"not built: run bench/pcl_people/build.sh ({PCL_BINARY} missing)"
        return row
    if not PCL_SVM.is_file():
        row.available, row.note = False, f"PCL's SVM file not found at {PCL_SVM}"
        return row
    assumed, failed = 0, []
    for labelled, frame in frames:
        ground = frame.floor
        if ground is None:
            ground = level_ground(frame)
            assumed += 1
        pcd = scratch / "frame.pcd"
        write_pcd(frame, pcd)
        command = pcl_people_command(pcd, ground, frame, runs, warmup=1)
        done = subprocess.run(
            command, capture_output=True, text=True, check=False, env=dict(os.environ, OMP_NUM_THREADS="1")
        )
        if done.returncode != 0:
            failed.append(f"{labelled.id}: {done.stderr.strip()[-120:]}")
            row.boxes[labelled.id] = []
            continue
        report = json.loads(done.stdout.strip().splitlines()[-1])
        row.boxes[labelled.id] = pcl_boxes(report, frame)
        row.ms.append(float(report["median_ms"]))
    row.note = (
        f"ground: {assumed} of {len(frames)} frames have no floor, a level camera with the floor 2 cm below "
        "the lowest point was assumed"
    )
    if failed:
        row.note += f"; failed on {len(failed)} frames ({failed[0]})"
    return row


# --------------------------------------------------------------------------------------------


def pct(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.1f} %"


def timing(ms: list[float]) -> str:
    return f"{np.median(ms):.1f} / {np.mean(ms):.1f}" if ms else "n/a"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", help="RGB-D set folder (dataset.json)")
    parser.add_argument("--models", help="model directory (default: the shipped models/)")
    parser.add_argument("--target", help="target colour model file")
    parser.add_argument("--no-hog", action="store_true", help="skip HOG+SVM")
    parser.add_argument("--no-pcl", action="store_true", help="skip PCL")
    parser.add_argument("--hog-python", default=str(HOG_PYTHON), help="python of the HOG environment")
    parser.add_argument("--pcl-runs", type=int, default=3, help="timed PCL runs per frame (median)")
    parser.add_argument("--json", help="write every figure to this JSON file")
    args = parser.parse_args(argv)

    dataset = read_rgbd_dataset(args.dataset)
    loaded: list[tuple[LabelledFrame, Frame]] = []
    evaluations: dict[str, RgbdEvaluation] = {}
    for mode in ("default", "paper"):
        detector = load_detector(args.models, mode=mode, target=args.target)
        first = dataset.frames[0].load()[0]
        detector.detect(first)  # warm-up (colour lookup table, caches)

        def keep(labelled: LabelledFrame, frame: Frame, masks: list, result: FrameResult) -> None:
            loaded.append((labelled, frame))

        evaluations[mode] = evaluate_rgbd(
            dataset, detector, mode=mode, on_frame=keep if mode == "default" else None
        )
    reference = evaluations["default"]
    cands: list[Candidate] = [c for f in reference.frames for c in candidates_of(f)]
    rows = [
        Row(
            f"fcm-people {mode}",
            boxes={f.frame: [d.box for d in f.domains if d.is_human] for f in ev.frames},
            ms=[f.detect_ms for f in ev.frames],
        )
        for mode, ev in evaluations.items()
    ]
    with tempfile.TemporaryDirectory() as scratch:
        if not args.no_hog:
            print("[compare] HOG+SVM ...", file=sys.stderr, flush=True)
            rows.append(run_hog(loaded, Path(scratch), Path(args.hog_python)))
        if not args.no_pcl:
            print("[compare] PCL ...", file=sys.stderr, flush=True)
            rows.append(run_pcl(loaded, Path(scratch), args.pcl_runs))

    target_note = reference.target_note()
    is_human = np.array([c.is_human for c in cands], dtype=bool)
    is_target = np.array([c.is_target for c in cands], dtype=bool)
    n_frames = len(reference.frames)
    n_person_cands = sum(c.kind == "person" for c in cands)
    print(
        f"## Detectors on {dataset.root} ({n_frames} frames, "
        f"{sum(1 for f in reference.frames if f.n_persons)} with people, {len(reference.persons)} persons)\n"
    )
    print(
        f"Common candidates: {len(cands)} ({int(is_human.sum())} human, {int(is_target.sum())} target, "
        f"{int((~is_human).sum())} non-human) = fcm-people default's gated domains + {n_person_cands} "
        "labelled persons no gated domain matches; detected = a human box with box IoU >= 0.5.\n"
    )
    print(
        "| detector | accuracy | true human | true specific person | true non-human "
        "| ms per frame (median / mean) | boxes on no candidate |"
    )
    print("|---|---|---|---|---|---|---|")
    figures: dict[str, dict] = {}
    for row in rows:
        if not row.available:
            print(f"| {row.name} | not run: {row.note} | | | | | |")
            continue
        per_frame = [
            detected([c for c in cands if c.frame == f.frame], row.boxes.get(f.frame, []))
            for f in reference.frames
        ]
        said = np.concatenate([p[0] for p in per_frame])
        stray = sum(p[1] for p in per_frame)
        # the candidates are listed frame by frame in the same order as ``cands``
        m = paper_metrics(
            is_human, said, is_target, np.zeros_like(said), np.zeros_like(said), target_note=target_note
        )
        target = pct(m.true_specific_person) if m.true_specific_person is not None else m.target_note
        print(
            f"| {row.name} | {pct(m.accuracy)} ({m.correct}/{m.n_domains}) | {pct(m.true_human)} "
            f"({m.correct_human}/{m.n_human}) | {target} | {pct(m.true_non_human)} "
            f"({m.correct_non_human}/{m.n_non_human}) | {timing(row.ms)} | {stray} |"
        )
        figures[row.name] = {"metrics": m.as_dict(), "ms": row.ms, "note": row.note, "stray_boxes": stray}
    print()
    print("fcm-people the paper's way (over its own gated domains, `fcm-people evaluate`):\n")
    for mode, ev in evaluations.items():
        m = ev.metrics()
        stages = ", ".join(f"{k} {v}" for k, v in ev.stage_counts().items())
        target = pct(m.true_specific_person) if m.true_specific_person is not None else m.target_note
        print(
            f"- {mode}: accuracy {pct(m.accuracy)} ({m.correct}/{m.n_domains} domains), true human "
            f"{pct(m.true_human)} ({m.correct_human}/{m.n_human}), true specific person {target}, "
            f"true non-human {pct(m.true_non_human)} ({m.correct_non_human}/{m.n_non_human}); "
            f"persons: {stages}"
        )
    notes = [r.note for r in rows if r.note] + list(reference.notes)
    if notes:
        print()
        for note in dict.fromkeys(notes):
            print(f"- note: {note}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
