"""Adapters: labelled sets in the layout of :mod:`~service.evaluation.layout` built from the real
data in ``../shared/data`` (see ``service.datasets``), into a folder the user chooses.

- **RGB-D set** (:func:`build_rgbd_set`): every real depth frame of
  :func:`~service.datasets.labelled_depth_scenes`, with every labelled person as a mask:

  - PCL's ``person.pcd`` and the eight UvA frames, persons from ``service/person_boxes.json``
    (mask = the person's box ∩ its depth range, :meth:`PersonBox.mask`);
  - the 33 uc3m_people_rgbd frames with people (all with registered colour):
    the NiTE user masks plus our boxes of ``service/person_boxes_uc3m_skeltrack.json`` for the
    people NiTE misses (the man of ``depth/inside1``, the seated person at the right edge of
    ``breast/*``); ``depth/empty_lab`` and ``depth/empty_lab2`` as negatives;
  - the 12 skeltrack_depth frames, persons from our boxes (positives only: the recording cut
    the background away, so they hold no negative scenery);
  - the real negative scenes (PCL Kinect rooms and grabber frames, the Open3D TUM, SUN and NYU
    frames) and the organized mOSD tabletop scenes (negatives: objects only).

  The rendered Redwood frames are left out.  Each frame records its cross-validation ``group``
  (:func:`~service.datasets.scene_group`: one per recorded scene or set of recurring people),
  its ``family`` (``pcl``, ``uva``, ``mosd``, ``open3d``, ``uc3m depth``, ``uc3m breast``,
  ``skeltrack``) and whether the shipped shape models were trained on it
  (``in_shipped_training``: every labelled scene but the rendered ones).  Of the frames with people only the
  uc3m ones have registered colour, and no person is marked as a target yet, so the target
  metric is reported as n/a.
  No floor is stored with any of these frames.
- **silhouette set** (:func:`build_silhouette_set`): the Penn-Fudan pedestrian masks (human),
  the MPEG-7 non-human shapes and the mOSD object masks (non-human), as ``fcm-people train``
  reads them.

Much of this data is 'research use', LGPL with identifiable people, or has no stated licence: it
may be used for evaluation, never copied into the repository, so the builders refuse an output
folder inside it.
"""

from __future__ import annotations

from pathlib import Path

from service.datasets import (
    labelled_depth_scenes,
    mosd_object_silhouettes,
    mpeg7_silhouettes,
    pennfudan_silhouettes,
    scene_family,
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


def build_rgbd_set(root: Path, out: Path, *, progress: bool = True) -> Path:
    """Write the RGB-D set of the shared data's real depth frames to ``out``.

    Parameters
    ----------
    root : Path
        The shared data folder (see :func:`service.datasets.data_root`).
    out : Path
        The set's folder, outside the repository (created if missing).
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    Path
        The written ``dataset.json``.

    Raises
    ------
    ValueError
        If ``out`` lies inside the repository.
    """
    from .run import Progress

    out = check_outside_repo(out)
    trained_on = {s.name for s in labelled_depth_scenes(root) if not s.synthetic}
    scenes = [s for s in labelled_depth_scenes(root) if not s.synthetic]
    bar = Progress(len(scenes), "dataset rgbd", enabled=progress)
    records = []
    for scene in scenes:
        frame = scene.load()
        persons = scene.persons(frame.depth)
        records.append(
            FrameRecord(
                id=scene.name,
                frame=frame,
                persons=[p.mask for p in persons],
                targets=[False] * len(persons),
                notes=[p.note for p in persons],
                partial=[p.partial for p in persons],
                group=scene.group,
                source=str(scene.path.relative_to(root)),
                licence=scene.licence,
                synthetic=scene.synthetic,
                extra={
                    "sensor": scene.sensor,
                    "family": scene_family(scene.name),
                    "person_sources": [p.source for p in persons],
                    # fcm-people train learns from every non-synthetic labelled scene
                    "in_shipped_training": scene.name in trained_on,
                },
            )
        )
        bar.step(scene.name)
    return write_rgbd_dataset(
        out,
        records,
        name="shared-data-rgbd",
        description="Real depth frames of ../shared/data: PCL person.pcd and UvA frames (persons from "
        "service/person_boxes.json, mask = box ∩ depth range), uc3m_people_rgbd frames (NiTE masks "
        "plus the persons of service/person_boxes_uc3m_skeltrack.json), skeltrack_depth frames "
        "(persons from that file), real negative scenes and mOSD tabletop scenes.",
        notes=[
            "of the frames with people only the uc3m ones have registered colour, and no person is "
            "marked as a target yet: the target metric is n/a",
            "no frame stores a floor: the detector uses the camera's -y as up",
            "group = cross-validation group (frames of the same people or recording share one); "
            "family = data family",
            "skeltrack frames have their background cut away: positives only, never negatives",
            "built by 'fcm-people dataset build'; research-use and LGPL data with identifiable "
            "people: never copy into the repository",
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
