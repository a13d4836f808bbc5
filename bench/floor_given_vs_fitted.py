"""Persons found with the floor fitted in the frame against the floor given, on the real frames.

    python bench/floor_given_vs_fitted.py

No data set stores a floor, so "given" is the plane a robot that knows its sensor pose would
pass: the hand-made reference plane of ``service/floor_references.json`` where the frame has
one, else the median of the planes fitted in the *other* frames of its group when those come
from one fixed camera (the 22 uc3m ``breast`` frames, the uc3m ``depth`` sequences, PCL's
captures), leaving the frame's own fit out.  Frames with neither (UvA, skeltrack, mOSD: a moving
camera or no floor in view) are left out of the comparison.

Three runs of the default pipeline over the same frames, shipped models:

- ``fitted``: no floor given, the detector fits one (or finds none);
- ``given, refined``: the plane given, the detector refines it in the frame (the default);
- ``given as is``: the plane given, no fitting (``fit_floor=False``), as the paper removes it.

It prints, for each, the required persons found (IoU >= 0.5, partial persons don't care) and
the false humans on the frames without people and on the others.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from service.core.detector import Detector, choose_floor  # noqa: E402
from service.core.frame import FloorPlane  # noqa: E402
from service.core.loading import load_detector  # noqa: E402
from service.datasets import data_root, labelled_depth_scenes  # noqa: E402

REFERENCES = REPO / "service" / "floor_references.json"
FIXED_CAMERA_GROUPS = ("uc3m:breast", "uc3m:depth/", "pcl:capture")


def given_planes(scenes: list, detector: Detector) -> dict[str, FloorPlane]:
    """The plane each frame is given (see the module docstring)."""
    references = json.loads(REFERENCES.read_text(encoding="utf-8"))["frames"]
    planes = {name: FloorPlane(*entry["plane"]) for name, entry in references.items()}
    fitted: dict[str, dict[str, FloorPlane]] = defaultdict(dict)
    for scene in scenes:
        if scene.group.startswith(FIXED_CAMERA_GROUPS):
            plane = choose_floor(scene.load(), detector.config).plane
            if plane is not None:
                fitted[scene.group][scene.name] = plane
    for scene in scenes:
        if scene.name in planes or scene.group not in fitted:
            continue
        others = [p.as_tuple() for name, p in fitted[scene.group].items() if name != scene.name]
        if others:
            planes[scene.name] = FloorPlane(*np.median(np.array(others), axis=0))
    return planes


def score(detector: Detector, scenes: list, planes: dict[str, FloorPlane], mode: str) -> dict[str, int]:
    found = required = false_negative_frames = false_positive_frames = 0
    for scene in scenes:
        frame = scene.load()
        if mode != "fitted":
            frame = replace(frame, floor=planes[scene.name])
        persons = scene.persons(frame.depth)
        # every domain's pixels, matched to the persons by IoU
        analysis = detector.detect_kept(frame)
        masks = []
        for d, m in zip(analysis.detection.domains, analysis.masks, strict=True):
            full = np.zeros(frame.shape, bool)
            x0, y0, x1, y1 = d.box
            full[y0 : y1 + 1, x0 : x1 + 1] = m
            masks.append((d.is_human, full))
        matched_people = set()
        for is_human, full in masks:
            ious = [
                np.count_nonzero(full & p.mask) / max(np.count_nonzero(full | p.mask), 1) for p in persons
            ]
            best = int(np.argmax(ious)) if ious else -1
            if best >= 0 and ious[best] >= 0.5:
                if is_human and not persons[best].partial:
                    matched_people.add(best)
            elif is_human:
                if persons:
                    false_positive_frames += 1
                else:
                    false_negative_frames += 1
        required += sum(not p.partial for p in persons)
        found += len(matched_people)
    return {
        "found": found,
        "required": required,
        "false_on_frames_without_people": false_negative_frames,
        "false_on_frames_with_people": false_positive_frames,
    }


def main() -> int:
    detector = load_detector()
    scenes = [s for s in labelled_depth_scenes(data_root()) if not s.synthetic]
    planes = given_planes(scenes, detector)
    compared = [s for s in scenes if s.name in planes]
    negatives = sum(not s.has_people for s in compared)
    print(f"{len(compared)} frames with a given plane ({negatives} without people), of {len(scenes)}")
    as_is = Detector(detector.shape_model, config=detector.config.with_changes(fit_floor=False))
    for mode, used in (("fitted", detector), ("given, refined", detector), ("given as is", as_is)):
        s = score(used, compared, planes, mode)
        share = 100 * s["found"] / max(s["required"], 1)
        print(
            f"{mode:16s} persons {s['found']} of {s['required']} ({share:.1f} %), "
            f"false humans {s['false_on_frames_without_people']} on the {negatives} frames without people, "
            f"{s['false_on_frames_with_people']} on the others"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
