"""Labelled data sets on disk: RGB-D frames with person masks, and silhouettes.

An **RGB-D set** is a directory with a ``dataset.json`` index and the images it names (paths
relative to the directory)::

    DATASET/
      dataset.json
      frames/<n>/depth.png          uint16 PNG, millimetres, 0 = no reading
      frames/<n>/color.png          optional: 8-bit RGB PNG registered to the depth image
      frames/<n>/person-<k>.png     one instance mask per person: 8-bit, same H x W as the
                                    depth, non-zero = the person's pixels

    dataset.json = {
      "format": "fcm-people-rgbd", "version": 1,
      "name": "...", "description": "...", "notes": ["..."],
      "frames": [{
        "id": "uva:00000",                          unique
        "depth": "frames/0000/depth.png",
        "color": "frames/0000/color.png" | null,   null: no registered colour
        "intrinsics": {"fx": 567.6, "fy": 567.6, "cx": 320, "cy": 240},
        "floor": [a, b, c, d] | null,              camera frame, metres (PCL's ground_coeffs)
        "persons": [{"mask": "frames/0000/person-0.png", "target": false, "note": "...", "partial": false,
                     "pixels": 64266}],
        "group": "uva",                            cross-validation group, see below
        "source": "...", "licence": "...", "synthetic": false,
        ...                                        any other key is kept (LabelledFrame.extra)
      }]
    }

A frame with ``"persons": []`` is a negative: every domain in it is non-human.  ``partial``
marks a person whose head and shoulders are not both in the depth image: don't care (neither a
miss nor, when a domain matches them, a false human).  ``target``
says whether the person wears the clothes being searched for (the paper's "specific person");
it can only be scored on a frame with colour.  ``group`` names the frames that must share a
cross-validation fold (the same people or the same recorded scene, e.g. ``"uva"`` for the eight
frames of one man); results can also be broken down by it.  The builder of
:mod:`~service.evaluation.build` adds ``family`` (the data family, e.g. ``"uc3m breast"``),
``person_sources`` (per person: ``"box"`` for our box ∩ depth range, ``"nite"`` for a mask that
came with the data), ``sensor`` and ``in_shipped_training`` (the shipped shape models were
trained on the frame) to each frame.

A **silhouette set** (the shape detector alone, no depth) is a directory with ``dataset.json``
``{"format": "fcm-people-silhouettes", "version": 1, "items": [{"mask": "masks/00000.png",
"is_human": true, "source": "pennfudan:FudanPed00001#1", "group": "pennfudan:FudanPed00001"}]}``;
``group`` keeps the samples of one image in one cross-validation fold.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from service.core.frame import FloorPlane, Frame, Intrinsics
from service.core.io import frame_from_files

__all__ = [
    "INDEX",
    "RGBD_FORMAT",
    "SILHOUETTE_FORMAT",
    "DatasetError",
    "FrameRecord",
    "LabelledFrame",
    "LabelledPerson",
    "RgbdDataset",
    "SilhouetteItem",
    "SilhouetteSet",
    "dataset_format",
    "read_mask",
    "read_rgbd_dataset",
    "read_silhouette_set",
    "write_mask",
    "write_rgbd_dataset",
    "write_silhouette_set",
]

INDEX = "dataset.json"
RGBD_FORMAT = "fcm-people-rgbd"
SILHOUETTE_FORMAT = "fcm-people-silhouettes"
VERSION = 1

PathLike = str | os.PathLike[str]


class DatasetError(ValueError):
    """A data set on disk does not follow the layout; the message names the file and the problem."""


# --------------------------------------------------------------------------------------------
# masks
# --------------------------------------------------------------------------------------------


def write_mask(path: Path, mask: np.ndarray) -> None:
    """Write a bool mask as an 8-bit PNG (0 / 255)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.where(mask, 255, 0).astype(np.uint8)):
        raise DatasetError(f"could not write mask {path}")


def read_mask(path: Path, shape: tuple[int, int] | None = None, *, what: str = "mask") -> np.ndarray:
    """Read an 8-bit mask PNG (non-zero = inside) as a bool array, checking its shape."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"{what}: cannot read mask image {path}")
    if image.ndim == 3:
        image = image[..., 0]
    if shape is not None and image.shape != tuple(shape):
        raise DatasetError(
            f"{what}: mask {path} has shape {image.shape} (H, W), the depth image has {tuple(shape)}"
        )
    return np.asarray(image > 0)


# --------------------------------------------------------------------------------------------
# RGB-D sets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LabelledPerson:
    """One person of a frame: the instance mask file, whether it is a target, and whether only
    part of them is in the depth image (``partial``: scored as don't care)."""

    mask: Path
    target: bool = False
    note: str = ""
    partial: bool = False


@dataclass(frozen=True)
class LabelledFrame:
    """One frame of an RGB-D set (paths absolute); :meth:`load` reads the images."""

    id: str
    depth: Path
    intrinsics: Intrinsics
    color: Path | None = None
    floor: FloorPlane | None = None
    persons: tuple[LabelledPerson, ...] = ()
    group: str = ""
    source: str = ""
    licence: str = ""
    synthetic: bool = False
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def has_people(self) -> bool:
        return bool(self.persons)

    def load(self) -> tuple[Frame, list[np.ndarray]]:
        """The frame and its person masks (bool, shape of the depth), in ``persons`` order.

        Raises
        ------
        FrameError
            From the image readers.
        DatasetError
            If a mask cannot be read or its shape differs from the depth image's.
        """
        frame = frame_from_files(
            self.depth, self.color, intrinsics=self.intrinsics, floor=self.floor, frame_id=self.id
        )
        masks = [
            read_mask(p.mask, frame.shape, what=f"frame {self.id!r}, person {k}")
            for k, p in enumerate(self.persons)
        ]
        return frame, masks


@dataclass(frozen=True)
class RgbdDataset:
    root: Path
    frames: tuple[LabelledFrame, ...]
    name: str = ""
    description: str = ""
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.frames)


def _load_index(root: PathLike) -> tuple[Path, dict[str, Any]]:
    root = Path(root)
    index = root / INDEX
    if not root.is_dir():
        raise FileNotFoundError(f"data set folder not found: {root}")
    if not index.is_file():
        raise FileNotFoundError(
            f"{root}: no {INDEX} (a data set is a folder with a {INDEX} index; build one with "
            "'fcm-people dataset build OUT', see service/evaluation/layout.py)"
        )
    try:
        doc = json.loads(index.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{index}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{index}: expected a JSON object, got {type(doc).__name__}")
    return root, doc


def dataset_format(root: PathLike) -> str:
    """The ``format`` of the data set in ``root`` (``fcm-people-rgbd`` or ``fcm-people-silhouettes``)."""
    _, doc = _load_index(root)
    return str(doc.get("format", ""))


def _file(root: Path, value: Any, what: str) -> Path:
    if not isinstance(value, str) or not value:
        raise DatasetError(f"{root / INDEX}: {what} must be a relative file path, got {value!r}")
    path = root / value
    if not path.is_file():
        raise DatasetError(f"{root / INDEX}: {what} names {value!r}, which does not exist under {root}")
    return path


def _parse_frame(root: Path, n: int, entry: Any) -> LabelledFrame:
    where = f"frames[{n}]"
    if not isinstance(entry, dict):
        raise DatasetError(f"{root / INDEX}: {where} must be an object")
    frame_id = str(entry.get("id", n))
    where = f"frame {frame_id!r}"
    try:
        k = entry["intrinsics"]
        intrinsics = Intrinsics(float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]))
        floor = None if entry.get("floor") is None else FloorPlane(*(float(v) for v in entry["floor"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(
            f"{root / INDEX}: {where}: intrinsics must be {{fx, fy, cx, cy}} and floor [a, b, c, d] "
            f"or null ({exc})"
        ) from None
    persons = []
    for k, person in enumerate(entry.get("persons", [])):
        if not isinstance(person, dict):
            raise DatasetError(f"{root / INDEX}: {where}: persons[{k}] must be an object")
        persons.append(
            LabelledPerson(
                mask=_file(root, person.get("mask"), f"{where} persons[{k}].mask"),
                target=bool(person.get("target", False)),
                note=str(person.get("note", "")),
                partial=bool(person.get("partial", False)),
            )
        )
    color = entry.get("color")
    return LabelledFrame(
        id=frame_id,
        depth=_file(root, entry.get("depth"), f"{where} depth"),
        color=None if color is None else _file(root, color, f"{where} color"),
        intrinsics=intrinsics,
        floor=floor,
        persons=tuple(persons),
        group=str(entry.get("group", "")),
        source=str(entry.get("source", "")),
        licence=str(entry.get("licence", "")),
        synthetic=bool(entry.get("synthetic", False)),
        extra={k: v for k, v in entry.items() if k not in _FRAME_KEYS},
    )


_FRAME_KEYS = {
    "id",
    "depth",
    "color",
    "intrinsics",
    "floor",
    "persons",
    "group",
    "source",
    "licence",
    "synthetic",
}


def read_rgbd_dataset(root: PathLike) -> RgbdDataset:
    """Read and check the index of an RGB-D set (images are read by ``LabelledFrame.load``).

    Raises
    ------
    FileNotFoundError
        If the folder or its ``dataset.json`` is missing.
    DatasetError
        If the index is malformed, names a missing file, or repeats a frame id.
    """
    root, doc = _load_index(root)
    if doc.get("format") != RGBD_FORMAT:
        raise DatasetError(f"{root / INDEX}: format is {doc.get('format')!r}, expected {RGBD_FORMAT!r}")
    if doc.get("version") != VERSION:
        raise DatasetError(f"{root / INDEX}: version {doc.get('version')!r} is not supported ({VERSION})")
    entries = doc.get("frames")
    if not isinstance(entries, list) or not entries:
        raise DatasetError(f"{root / INDEX}: 'frames' must be a non-empty list")
    frames = tuple(_parse_frame(root, n, e) for n, e in enumerate(entries))
    ids = [f.id for f in frames]
    if len(set(ids)) != len(ids):
        repeated = sorted({i for i in ids if ids.count(i) > 1})
        raise DatasetError(f"{root / INDEX}: frame ids must be unique, repeated: {repeated}")
    return RgbdDataset(
        root=root,
        frames=frames,
        name=str(doc.get("name", "")),
        description=str(doc.get("description", "")),
        notes=tuple(str(n) for n in doc.get("notes", [])),
    )


@dataclass
class FrameRecord:
    """What :func:`write_rgbd_dataset` writes for one frame."""

    id: str
    frame: Frame
    persons: Sequence[np.ndarray] = ()
    targets: Sequence[bool] = ()
    notes: Sequence[str] = ()
    partial: Sequence[bool] = ()
    group: str = ""
    source: str = ""
    licence: str = ""
    synthetic: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


def write_rgbd_dataset(
    out: PathLike,
    records: Sequence[FrameRecord],
    *,
    name: str = "",
    description: str = "",
    notes: Sequence[str] = (),
) -> Path:
    """Write frames and person masks in the layout above; returns the ``dataset.json`` path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for n, record in enumerate(records):
        frame = record.frame
        folder = Path("frames") / f"{n:04d}"
        (out / folder).mkdir(parents=True, exist_ok=True)
        depth = folder / "depth.png"
        if not cv2.imwrite(str(out / depth), frame.depth):
            raise DatasetError(f"could not write {out / depth}")
        color = None
        if frame.color is not None:
            color = folder / "color.png"
            if not cv2.imwrite(str(out / color), frame.color[..., ::-1]):
                raise DatasetError(f"could not write {out / color}")
        persons = []
        for k, mask in enumerate(record.persons):
            if mask.shape != frame.shape:
                raise DatasetError(
                    f"{record.id}: person {k} mask has shape {mask.shape}, frame {frame.shape}"
                )
            path = folder / f"person-{k}.png"
            write_mask(out / path, mask)
            persons.append(
                {
                    "mask": path.as_posix(),
                    "target": bool(record.targets[k]) if k < len(record.targets) else False,
                    "note": record.notes[k] if k < len(record.notes) else "",
                    "partial": bool(record.partial[k]) if k < len(record.partial) else False,
                    "pixels": int(np.count_nonzero(mask)),
                }
            )
        intr = frame.intrinsics
        entries.append(
            {
                "id": record.id,
                "depth": depth.as_posix(),
                "color": None if color is None else color.as_posix(),
                "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy},
                "floor": None if frame.floor is None else list(frame.floor.as_tuple()),
                "persons": persons,
                "group": record.group,
                "source": record.source,
                "licence": record.licence,
                "synthetic": record.synthetic,
                **record.extra,
            }
        )
    doc = {
        "format": RGBD_FORMAT,
        "version": VERSION,
        "name": name,
        "description": description,
        "notes": list(notes),
        "frames": entries,
    }
    index = out / INDEX
    index.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return index


# --------------------------------------------------------------------------------------------
# silhouette sets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SilhouetteItem:
    mask: Path
    is_human: bool
    source: str
    group: str


@dataclass(frozen=True)
class SilhouetteSet:
    root: Path
    items: tuple[SilhouetteItem, ...]
    name: str = ""
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.items)


def read_silhouette_set(root: PathLike) -> SilhouetteSet:
    """Read and check the index of a silhouette set (masks are read by the evaluation)."""
    root, doc = _load_index(root)
    if doc.get("format") != SILHOUETTE_FORMAT:
        raise DatasetError(f"{root / INDEX}: format is {doc.get('format')!r}, expected {SILHOUETTE_FORMAT!r}")
    entries = doc.get("items")
    if not isinstance(entries, list) or not entries:
        raise DatasetError(f"{root / INDEX}: 'items' must be a non-empty list")
    items = []
    for n, entry in enumerate(entries):
        if not isinstance(entry, dict) or "is_human" not in entry:
            raise DatasetError(f"{root / INDEX}: items[{n}] must be an object with mask and is_human")
        source = str(entry.get("source", n))
        items.append(
            SilhouetteItem(
                mask=_file(root, entry.get("mask"), f"items[{n}].mask"),
                is_human=bool(entry["is_human"]),
                source=source,
                group=str(entry.get("group", source)),
            )
        )
    return SilhouetteSet(
        root=root,
        items=tuple(items),
        name=str(doc.get("name", "")),
        notes=tuple(str(n) for n in doc.get("notes", [])),
    )


def write_silhouette_set(
    out: PathLike,
    items: Sequence[tuple[np.ndarray, bool, str, str]],
    *,
    name: str = "",
    notes: Sequence[str] = (),
) -> Path:
    """Write ``(mask, is_human, source, group)`` items in the silhouette layout."""
    out = Path(out)
    entries = []
    for n, (mask, is_human, source, group) in enumerate(items):
        path = Path("masks") / f"{n:05d}.png"
        write_mask(out / path, mask)
        entries.append(
            {"mask": path.as_posix(), "is_human": bool(is_human), "source": source, "group": group}
        )
    doc = {
        "format": SILHOUETTE_FORMAT,
        "version": VERSION,
        "name": name,
        "notes": list(notes),
        "items": entries,
    }
    index = out / INDEX
    index.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return index
