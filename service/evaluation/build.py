"""Adapters: labelled sets in the layout of :mod:`~service.evaluation.layout` built from the real
data in ``../shared/data`` (see ``service.datasets``), into a folder the user chooses.

- **RGB-D set** (:func:`build_rgbd_set`): every real depth frame of ``depth_scenes``: PCL's
  ``person.pcd`` and the eight UvA frames with their persons from ``service/person_boxes.json``
  (mask = the person's box ∩ its depth range, :meth:`PersonBox.mask`), the real negative scenes
  (PCL Kinect rooms and grabber frames, the Open3D TUM, SUN and NYU frames) and the organized
  mOSD tabletop scenes (negatives: objects only).  The rendered Redwood frames are left out.
  No positive frame has registered colour (``person.pcd`` is depth only; the UvA colour is a
  2592x1936 photo not registered to the depth), so no person is marked as a target and the
  target metric is reported as n/a.  No floor is stored with any of these frames.
- **silhouette set** (:func:`build_silhouette_set`): the Penn-Fudan pedestrian masks (human),
  the MPEG-7 non-human shapes and the mOSD object masks (non-human), as ``fcm-people train``
  reads them.

Much of this data is 'research use' or has no stated licence: it may be used for evaluation,
never copied into the repository, so the builders refuse an output folder inside it.
"""

from __future__ import annotations

from pathlib import Path

from service.datasets import (
    depth_scenes,
    mosd_object_silhouettes,
    mpeg7_silhouettes,
    pennfudan_silhouettes,
)

from .layout import FrameRecord, write_rgbd_dataset, write_silhouette_set

__all__ = ["REPO", "build_rgbd_set", "build_silhouette_set", "check_outside_repo"]

REPO = Path(__file__).resolve().parents[2]


def check_outside_repo(out: Path) -> Path:
    """``out`` resolved; raises ``ValueError`` if it lies inside the repository."""
    resolved = out.resolve()
    if resolved == REPO or REPO in resolved.parents:
        raise ValueError(
            f"{out} is inside the repository ({REPO}): the shared data's licences (research use, none "
            "stated) allow evaluating on it, never copying it into the project; choose a folder outside"
        )
    return resolved


def _group(name: str, has_people: bool) -> str:
    if has_people:
        return "people"
    return "mosd" if name.startswith("mosd:") else "negatives"


def build_rgbd_set(root: Path, out: Path, *, progress: bool = True) -> Path:
    """Write the RGB-D set of the shared data's real depth frames to ``out``; returns its index."""
    from .run import Progress

    out = check_outside_repo(out)
    scenes = [s for s in depth_scenes(root) if not s.synthetic]
    bar = Progress(len(scenes), "dataset rgbd", enabled=progress)
    records = []
    for scene in scenes:
        frame = scene.load()
        records.append(
            FrameRecord(
                id=scene.name,
                frame=frame,
                persons=[box.mask(frame.depth) for box in scene.person_boxes],
                targets=[False] * len(scene.person_boxes),
                notes=[box.note for box in scene.person_boxes],
                group=_group(scene.name, scene.has_people),
                source=str(scene.path.relative_to(root)),
                licence=scene.licence,
                synthetic=scene.synthetic,
                extra={
                    "sensor": scene.sensor,
                    # fcm-people train learns from every non-synthetic depth scene
                    "in_shipped_training": True,
                },
            )
        )
        bar.step(scene.name)
    return write_rgbd_dataset(
        out,
        records,
        name="shared-data-rgbd",
        description="Real depth frames of ../shared/data: PCL person.pcd and UvA frames (persons from "
        "service/person_boxes.json, mask = box ∩ depth range), real negative scenes and mOSD "
        "tabletop scenes.",
        notes=[
            "no positive frame has registered colour (person.pcd is depth only, the UvA colour is not "
            "registered): no target is labelled and the target metric is n/a",
            "no frame stores a floor: the detector uses the camera's -y as up",
            "built by 'fcm-people dataset build'; research-use data: never copy into the repository",
        ],
    )


def build_silhouette_set(root: Path, out: Path) -> Path:
    """Write the silhouette set (Penn-Fudan human, MPEG-7 and mOSD non-human) to ``out``."""
    out = check_outside_repo(out)
    silhouettes = pennfudan_silhouettes(root) + mpeg7_silhouettes(root) + mosd_object_silhouettes(root)
    items = [(s.mask, s.is_human, s.source, s.source.split("#")[0]) for s in silhouettes]
    return write_silhouette_set(
        out,
        items,
        name="shared-data-silhouettes",
        notes=[
            "Penn-Fudan pedestrians (human), MPEG-7 CE-Shape-1 non-human classes, mOSD object masks",
            "the shipped shape models were trained on these: evaluate them cross-validated",
        ],
    )
