"""The catalogue of real training and evaluation data in ``../shared/data``.

Two kinds of data feed ``fcm-people train`` and evaluation:

- **silhouettes** (:class:`Silhouette`): binary masks of one object each, human or not, for the
  shape (P-type Fourier descriptor) classifier: Penn-Fudan pedestrians (human), MPEG-7 CE-Shape-1
  part B (non-human, plus the ``children`` class of side-view human figures) and mOSD tabletop
  objects (non-human, from per-point labels);
- **depth scenes** (:class:`DepthScene`): whole real depth frames, with people boxed by hand in
  ``person_boxes.json`` beside this module (our own annotation), or known to hold none.

Which scenes are used where:

- :func:`depth_scenes`: PCL, UvA, mOSD and Open3D frames, the scenes ``fcm-people train`` learns
  from (``service/training.py``, all but the rendered ones); persons from ``person_boxes.json``;
- :func:`uc3m_scenes`, :func:`skeltrack_scenes`: the uc3m_people_rgbd frames (NiTE person masks
  plus our boxes for the people NiTE misses) and the skeltrack_depth frames (our boxes only), from
  ``person_boxes_uc3m_skeltrack.json``; not yet used by training;
- :func:`labelled_depth_scenes`: all three, what ``fcm-people dataset build`` writes and what
  training will switch to.

Every scene has a cross-validation ``group`` (:attr:`DepthScene.group`): frames that show the same
people or the same recorded scene share one, so that a grouped split never puts the same person
in training and test data (see :func:`scene_group`).

Listing is cheap: silhouettes are read when their function is called, scenes only when
:meth:`DepthScene.load` is called (uc3m scenes also read their NiTE mask to set ``has_people``).

Licences
--------
Much of this data is 'research use' or has no stated licence: it may be used to train and to
evaluate, and the project may ship what it learns (cluster centres), never the data itself.
Each scene carries its ``licence`` and a conservative ``shippable`` flag (True only for BSD-3 or
CC BY frames); the per-folder ``MANIFEST.md`` files under the data root are the authority.

Notes
-----
- Masks are ``bool`` arrays cropped to the object's bounding box with a margin of
  ``MASK_MARGIN`` False pixels on every side, so that contour tracing never meets the array edge.
  ``cut_sides`` records which borders of the *original* image the object touched.
- Intrinsics that the data does not store are assumed, as its MANIFEST says: PCL clouds are
  estimated from the organized cloud itself (:func:`service.core.io.estimate_intrinsics`, exact for
  PCL's Kinect clouds); the Open3D frames use Open3D's PrimeSense default (fx = fy = 525,
  cx = 319.5, cy = 239.5); the UvA frames fx = fy = ``depth_focal_length_px``, cx = 320, cy = 240;
  the uc3m and skeltrack frames the Kinect v1 / OpenNI defaults (525, 525, 319.5, 239.5).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from service.core.frame import Frame, FrameError, Intrinsics
from service.core.io import frame_from_files, frame_from_pcd, read_color_image, read_depth_image

__all__ = [
    "MASK_MARGIN",
    "PERSON_BOXES_PATH",
    "UC3M_SKELTRACK_BOXES_PATH",
    "DepthScene",
    "PersonBox",
    "PersonMask",
    "Silhouette",
    "data_root",
    "depth_scenes",
    "labelled_depth_scenes",
    "load_labelled_boxes",
    "load_person_boxes",
    "mosd_object_silhouettes",
    "mpeg7_silhouettes",
    "pennfudan_silhouettes",
    "scene_family",
    "scene_group",
    "skeltrack_scenes",
    "uc3m_depth_mm",
    "uc3m_scenes",
    "uc3m_user_masks",
]

ENV_VAR = "FCM_PEOPLE_DATA"
MASK_MARGIN = 2
PERSON_BOXES_PATH = Path(__file__).resolve().parent / "person_boxes.json"
UC3M_SKELTRACK_BOXES_PATH = Path(__file__).resolve().parent / "person_boxes_uc3m_skeltrack.json"
SIDES = ("left", "right", "top", "bottom")

PRIMESENSE = Intrinsics(525.0, 525.0, 319.5, 239.5)  # Open3D's camera_primesense.json
GRABBER = Intrinsics(525.0, 525.0, 320.0, 240.0)  # pcl_kinect_scenes/grabber_sequences/pclzf/*.xml

PathLike = str | os.PathLike[str]


def data_root(explicit: PathLike | None = None) -> Path:
    """The folder holding the shared data.

    Parameters
    ----------
    explicit : str or os.PathLike, optional
        Used when given; otherwise the environment variable ``FCM_PEOPLE_DATA``; otherwise
        ``<repo>/../shared/data``, where ``<repo>`` is the parent of the ``service`` package.

    Raises
    ------
    FileNotFoundError
        If the chosen folder does not exist; the message names it and how it was chosen.
    """
    if explicit is not None:
        root, how = Path(explicit), "given explicitly"
    elif os.environ.get(ENV_VAR):
        root, how = Path(os.environ[ENV_VAR]), f"from ${ENV_VAR}"
    else:
        root = Path(__file__).resolve().parents[1].parent / "shared" / "data"
        how = f"the default <repo>/../shared/data (set ${ENV_VAR} or pass a path to change it)"
    if not root.is_dir():
        raise FileNotFoundError(f"shared data folder not found: looked in {root} ({how})")
    return root


# --------------------------------------------------------------------------------------------
# silhouettes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Silhouette:
    """One object's binary mask.

    Attributes
    ----------
    mask : ndarray of bool, shape (h, w)
        The object (True), cropped to its bounding box plus ``MASK_MARGIN`` False pixels.
    is_human : bool
        Whether the object is a person.
    source : str
        Where it came from, ``"<dataset>:<image>#<instance>"``, e.g. ``"pennfudan:FudanPed00001#2"``.
    cut_sides : frozenset of str
        The borders (``"left"``, ``"right"``, ``"top"``, ``"bottom"``) of the original image that the
        object touches, i.e. where the image cuts it off.
    """

    mask: np.ndarray
    is_human: bool
    source: str
    cut_sides: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        if not isinstance(self.mask, np.ndarray) or self.mask.ndim != 2 or self.mask.dtype != np.bool_:
            raise ValueError(
                f"{self.source}: mask must be a 2-D bool array, got {getattr(self.mask, 'shape', None)}"
            )
        if not self.cut_sides <= set(SIDES):
            raise ValueError(
                f"{self.source}: cut_sides must be a subset of {SIDES}, got {set(self.cut_sides)}"
            )


def _cut_sides(mask: np.ndarray, *, tolerance: int = 0) -> frozenset[str]:
    """Borders of ``mask``'s image that the object touches (within ``tolerance`` pixels)."""
    t = tolerance + 1
    touches = {
        "left": mask[:, :t].any(),
        "right": mask[:, -t:].any(),
        "top": mask[:t, :].any(),
        "bottom": mask[-t:, :].any(),
    }
    return frozenset(side for side, hit in touches.items() if hit)


def _crop(mask: np.ndarray, margin: int = MASK_MARGIN) -> np.ndarray:
    """Crop a bool mask to its bounding box and pad it with ``margin`` False pixels."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    tight = mask[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    return np.pad(tight, margin, constant_values=False)


def _silhouette(mask: np.ndarray, *, is_human: bool, source: str, tolerance: int = 0) -> Silhouette:
    cut = _cut_sides(mask, tolerance=tolerance)
    return Silhouette(mask=_crop(mask), is_human=is_human, source=source, cut_sides=cut)


def _read_gray(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return image


def _require_dir(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise FileNotFoundError(f"{what}: folder not found at {path}")
    return path


def pennfudan_silhouettes(root: PathLike) -> list[Silhouette]:
    """The 423 pedestrian instance masks of Penn-Fudan (human), sorted by image then instance.

    ``PedMasks/<image>_mask.png`` holds 0 for background and k for pedestrian k; instance k
    becomes ``source = "pennfudan:<image>#k"``.  The annotators stop masks 1-2 px short of the
    image border, so ``cut_sides`` allows 2 px (13 instances are cut; 7 with 1 px, 0 with none).
    Licence: research use; never ship the masks.
    """
    folder = _require_dir(Path(root) / "pennfudanped" / "PedMasks", "Penn-Fudan masks")
    out: list[Silhouette] = []
    for path in sorted(folder.glob("*_mask.png")):
        labels = _read_gray(path)
        image = path.name.removesuffix("_mask.png")
        for k in np.unique(labels):
            if k == 0:
                continue
            out.append(
                _silhouette(labels == k, is_human=True, source=f"pennfudan:{image}#{int(k)}", tolerance=2)
            )
    return out


def _mpeg7_class(path: Path) -> str:
    return path.stem.rsplit("-", 1)[0]


def mpeg7_silhouettes(root: PathLike, *, include_children: bool = False) -> list[Silhouette]:
    """MPEG-7 CE-Shape-1 part B shapes: the 1380 non-human ones, plus optionally ``children``.

    The ``children`` class (20 side-view human figures) is returned, as human, only when
    ``include_children`` is True.  Each PNG holds one white object on black (values 0/255);
    it is thresholded at 127.  Some shapes have holes; the mask keeps them (take the external
    contour).  Sorted by file name.  ``source = "mpeg7:<file stem>"``.  Licence: research use.
    About a third of the shapes touch their canvas edge (``cut_sides`` non-empty): the canvas
    is tight around the drawing, the shape is not really cut.
    """
    folder = _require_dir(Path(root) / "mpeg7_shape1_partB" / "images", "MPEG-7 shapes")
    out: list[Silhouette] = []
    for path in sorted(folder.glob("*.png")):
        is_child = _mpeg7_class(path) == "children"
        if is_child and not include_children:
            continue
        image = _read_gray(path)
        if image.ndim == 3:
            image = image[..., 0]
        out.append(_silhouette(image > 127, is_human=is_child, source=f"mpeg7:{path.stem}"))
    return out


def _pcd_height(path: Path) -> int:
    """The HEIGHT of a PCD file, read from its ASCII header only."""
    with open(path, "rb") as fp:
        for line in fp:
            if line.startswith(b"HEIGHT"):
                return int(line.split()[1])
            if line.startswith(b"DATA"):
                break
    raise FrameError(f"{path}: PCD header has no HEIGHT")


def _mosd_paths(root: PathLike) -> list[Path]:
    """The organized mOSD scenes, sorted by split and scene number.

    ``test43`` and ``test58`` are stored unorganized (HEIGHT 1, NaN points dropped), so they have
    no pixel grid: they are left out of both the silhouettes and the depth scenes.
    """
    folder = _require_dir(Path(root) / "pcl_data_repo_samples" / "mosd", "mOSD scenes")
    paths = [p for p in folder.glob("*/*.pcd") if _pcd_height(p) > 1]
    return sorted(paths, key=lambda p: (p.parent.name, int("".join(filter(str.isdigit, p.stem)))))


def _mosd_labels(path: Path) -> np.ndarray:
    from pypcd4 import PointCloud  # the io module's reader drops the label field

    pc = PointCloud.from_path(path)
    h, w = int(pc.metadata.height), int(pc.metadata.width)
    return np.asarray(pc.pc_data["label"]).reshape(h, w)


def mosd_object_silhouettes(root: PathLike) -> list[Silhouette]:
    """One mask per labelled object in the 18 organized mOSD tabletop scenes (non-human).

    Per-point labels: 0 = invalid, 1-9 = table, 20-29 = object 1, 30-39 = object 2, ...;
    object id = label // 10, and ids >= 2 are objects (their parts are merged).
    ``source = "mosd:<learn|test>/<scene>#<object id>"``, sorted by split, scene number, id.
    """
    out: list[Silhouette] = []
    for path in _mosd_paths(root):
        objects = _mosd_labels(path) // 10
        for k in np.unique(objects):
            if k < 2:
                continue
            source = f"mosd:{path.parent.name}/{path.stem}#{int(k)}"
            # PCL clouds have a 2-3 px invalid border: allow 3 px
            out.append(_silhouette(objects == k, is_human=False, source=source, tolerance=3))
    return out


# --------------------------------------------------------------------------------------------
# depth scenes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PersonBox:
    """One person in a depth frame: a pixel box and a depth range.

    The person's pixels are the depth pixels inside ``[x0, x1] x [y0, y1]`` (inclusive, x right,
    y down) whose depth lies in ``[z_min_mm, z_max_mm]`` (inclusive); see :meth:`mask`.
    ``partial`` marks a person whose head and shoulders are not both in the depth image (cut
    by the view, out of the sensor's range or without a reading): evaluation scores them as
    don't care, and training learns from neither their domain nor its absence.
    """

    x0: int
    y0: int
    x1: int
    y1: int
    z_min_mm: int
    z_max_mm: int
    cut_sides: frozenset[str] = frozenset()
    pixels: int = 0
    note: str = ""
    partial: bool = False

    def __post_init__(self) -> None:
        if not (0 <= self.x0 <= self.x1 and 0 <= self.y0 <= self.y1):
            raise ValueError(f"person box must have 0 <= x0 <= x1 and 0 <= y0 <= y1, got {self.box}")
        if not (0 < self.z_min_mm <= self.z_max_mm):
            raise ValueError(f"person depth range must have 0 < z_min <= z_max, got {self.depth_range_mm}")

    @property
    def box(self) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)``, inclusive pixel coordinates."""
        return (self.x0, self.y0, self.x1, self.y1)

    @property
    def depth_range_mm(self) -> tuple[int, int]:
        return (self.z_min_mm, self.z_max_mm)

    def mask(self, depth: np.ndarray) -> np.ndarray:
        """The person's pixels in ``depth`` (uint16 mm, shape (H, W)) as a bool (H, W) mask."""
        out = np.zeros(depth.shape, dtype=bool)
        sub = depth[self.y0 : self.y1 + 1, self.x0 : self.x1 + 1]
        out[self.y0 : self.y1 + 1, self.x0 : self.x1 + 1] = (sub >= self.z_min_mm) & (sub <= self.z_max_mm)
        return out


@dataclass(frozen=True, eq=False)
class PersonMask:
    """One labelled person of a frame as a mask (see :meth:`DepthScene.persons`).

    Attributes
    ----------
    mask : ndarray of bool, shape (H, W)
        The person's pixels, in the frame's depth image.
    source : str
        ``"box"`` for our annotation (a :class:`PersonBox`, box ∩ depth range) or ``"nite"`` for a
        mask that came with the data (the uc3m NiTE user masks).
    note : str
        What the annotation says about the person.
    """

    mask: np.ndarray
    source: str
    note: str = ""
    partial: bool = False  # head and shoulders not both in depth: don't care (PersonBox.partial)


@dataclass(frozen=True)
class DepthScene:
    """A real depth frame, loaded on demand.

    Attributes
    ----------
    name : str
        ``"<dataset>:<frame>"``, e.g. ``"uva:00000"``, ``"uc3m:depth/alberto1"`` or
        ``"skeltrack:82823944"``.
    has_people : bool
        True for positives (with ``person_boxes`` or ``person_masks``), False for frames known to
        hold nobody (and, in :func:`uc3m_scenes` without labels, for ``depth/inside1``).
    person_boxes : tuple of PersonBox
        The persons we annotated (box ∩ depth range); empty for negatives.
    licence : str
        The data's licence as its MANIFEST states it.
    shippable : bool
        Whether the frame itself may be copied into the project (conservative).
    synthetic : bool
        True for rendered (not sensor) depth: the Redwood frames.
    sensor : str
        What captured the frame, as far as the MANIFEST says.
    path : Path
        The main file (depth image or PCD).
    person_masks : callable or None
        Reads the person masks that came with the data (the uc3m NiTE masks: a list of bool
        (H, W) arrays, one per person), or None.  They are persons in addition to
        ``person_boxes``; :meth:`persons` gives both.
    group : str
        The cross-validation group: scenes showing the same people or the same recorded scene
        share it (see :func:`scene_group`).  Defaults to ``name``.
    """

    name: str
    loader: Callable[[], Frame] = field(repr=False, compare=False)
    has_people: bool
    person_boxes: tuple[PersonBox, ...] = ()
    licence: str = ""
    shippable: bool = False
    synthetic: bool = False
    sensor: str = ""
    path: Path = Path()
    person_masks: Callable[[], list[np.ndarray]] | None = field(default=None, repr=False, compare=False)
    group: str = ""

    def __post_init__(self) -> None:
        if not self.group:
            object.__setattr__(self, "group", self.name)

    def load(self) -> Frame:
        """Read the frame (``frame_id`` = ``name``)."""
        return self.loader()

    def persons(self, depth: np.ndarray) -> list[PersonMask]:
        """Every labelled person of the frame: the data's own masks, then our boxes.

        Parameters
        ----------
        depth : ndarray of uint16, shape (H, W)
            The frame's depth image in millimetres (``self.load().depth``).

        Returns
        -------
        list of PersonMask
            First one per ``person_masks`` mask (``source="nite"``), in label order, then one per
            ``person_boxes`` box (``source="box"``, :meth:`PersonBox.mask`).  Empty for negatives.
        """
        out = []
        if self.person_masks is not None:
            masks = self.person_masks()
            for k, mask in enumerate(masks):
                if mask.shape != depth.shape:
                    raise ValueError(
                        f"{self.name}: person mask {k} has shape {mask.shape}, depth {depth.shape}"
                    )
                out.append(
                    PersonMask(mask, "nite", f"NiTE user mask {k + 1} of {len(masks)} (in label order)")
                )
        out += [PersonMask(box.mask(depth), "box", box.note, box.partial) for box in self.person_boxes]
        return out


def load_person_boxes(path: PathLike = PERSON_BOXES_PATH) -> dict[str, tuple[PersonBox, ...]]:
    """Read ``person_boxes.json``: scene name -> its person boxes."""
    with open(path, encoding="utf-8") as fp:
        doc = json.load(fp)
    if doc.get("schema") != 1:
        raise ValueError(f"{path}: expected schema 1, found {doc.get('schema')!r}")
    out: dict[str, tuple[PersonBox, ...]] = {}
    for name, entry in doc["frames"].items():
        boxes = []
        for person in entry["persons"]:
            x0, y0, x1, y1 = (int(v) for v in person["box"])
            z0, z1 = (int(v) for v in person["depth_mm"])
            boxes.append(
                PersonBox(
                    x0,
                    y0,
                    x1,
                    y1,
                    z0,
                    z1,
                    cut_sides=frozenset(person.get("cut_sides", ())),
                    pixels=int(person.get("pixels", 0)),
                    note=str(person.get("note", "")),
                    partial=bool(person.get("partial", False)),
                )
            )
        out[name] = tuple(boxes)
    return out


def load_labelled_boxes(
    paths: tuple[PathLike, ...] = (PERSON_BOXES_PATH, UC3M_SKELTRACK_BOXES_PATH),
) -> dict[str, tuple[PersonBox, ...]]:
    """Every person box we annotated: ``person_boxes.json`` (PCL, UvA) and
    ``person_boxes_uc3m_skeltrack.json`` (uc3m, skeltrack), merged by scene name.

    Raises
    ------
    ValueError
        If two files annotate the same scene.
    """
    out: dict[str, tuple[PersonBox, ...]] = {}
    for path in paths:
        boxes = load_person_boxes(path)
        repeated = sorted(set(boxes) & set(out))
        if repeated:
            raise ValueError(f"{path}: scenes annotated twice: {repeated}")
        out.update(boxes)
    return out


# Scenes that show the same people or the same recording share a cross-validation group.
_GROUP_PREFIXES = (
    ("pcl:grabber:", "pcl:grabber"),  # three consecutive frames of one grabber recording
    ("pcl:capture", "pcl:capture"),  # capture0001-0005: one office, the camera moving
    ("open3d:redwood:", "open3d:redwood"),  # five consecutive rendered frames
    ("uva:", "uva"),  # the same man in all eight frames
    ("skeltrack:", "skeltrack"),  # the same man in all twelve (a second person in two)
    ("uc3m:breast/", "uc3m:breast"),  # the same woman and the same seated person in all 22
    ("uc3m:depth/inside1", "uc3m:depth/juggling"),  # the juggler's green T-shirt: very probably him
)


def scene_family(name: str) -> str:
    """The data family of a scene name, for breaking results down: ``pcl``, ``uva``, ``mosd``,
    ``open3d``, ``uc3m depth``, ``uc3m breast`` or ``skeltrack``."""
    dataset, _, rest = name.partition(":")
    if dataset == "uc3m":
        return "uc3m " + rest.split("/", 1)[0]
    return dataset


def scene_group(name: str) -> str:
    """The cross-validation group of the scene ``name``.

    Frames of one recorded sequence or showing the same people share a group: ``pcl:grabber``
    (3 consecutive frames), ``pcl:capture`` (capture0001-0005, one office), ``open3d:redwood``
    (5 consecutive frames), ``uva`` (one man in all 8 frames), ``skeltrack`` (one man in all 12),
    ``uc3m:breast`` (the woman and the seated person of all 22 frames) and, for the other uc3m
    frames, the frame name without its trailing number (``uc3m:depth/alberto``, ``.../alvaro``,
    ``.../david_arnaud``, ``.../juggling``, ``.../empty_lab``), with ``depth/inside1`` in the
    juggler's group (the same green T-shirt; see the ``checks`` of
    ``person_boxes_uc3m_skeltrack.json``).  Every other scene is its own group.
    """
    for prefix, group in _GROUP_PREFIXES:
        if name.startswith(prefix):
            return group
    if name.startswith("uc3m:"):
        return name.rstrip("0123456789")
    return name


def _uva_frame(depth_path: Path, meta_path: Path, frame_id: str) -> Frame:
    with open(meta_path, encoding="utf-8") as fp:
        focal = float(json.load(fp)["depth_focal_length_px"])
    # colour is 2592x1936 and not registered to the depth: leave it out
    return frame_from_files(depth_path, intrinsics=Intrinsics(focal, focal, 320.0, 240.0), frame_id=frame_id)


def _mm_frame(depth_mm: np.ndarray, color_path: Path | None, intrinsics: Intrinsics, frame_id: str) -> Frame:
    color = read_color_image(color_path) if color_path is not None else None
    return Frame(depth=depth_mm, color=color, intrinsics=intrinsics, frame_id=frame_id)


def _to_mm(metres: np.ndarray, valid: np.ndarray) -> np.ndarray:
    mm = np.round(np.where(valid, metres, 0.0) * 1000.0)
    return np.where(valid & (mm > 0) & (mm <= 65535), mm, 0).astype(np.uint16)


def _tum_depth(path: Path) -> np.ndarray:
    """TUM RGB-D: uint16, metres = value / 5000."""
    raw = read_depth_image(path).astype(np.float64)
    return _to_mm(raw / 5000.0, raw > 0)


def _sun_depth(path: Path) -> np.ndarray:
    """SUN RGB-D: the 16-bit value is rotated right by 3 bits; ``d = (v >> 3) | (v << 13)`` mm."""
    v = read_depth_image(path).astype(np.uint32)
    d = ((v >> 3) | (v << 13)) & 0xFFFF
    return _to_mm(d / 1000.0, d > 0)


def _nyu_depth(path: Path) -> np.ndarray:
    """NYU v2 raw Kinect disparity, little-endian despite the PGM header; 2047 = invalid.

    metres = 351.3 / (1092.5 - raw) (Open3D's decoding).
    """
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint16:
        raise FrameError(f"{path}: expected a 16-bit PGM of Kinect disparity")
    raw = image.byteswap().astype(np.float64)
    valid = (raw < 2047) & (raw < 1092.5)
    with np.errstate(divide="ignore"):
        metres = 351.3 / np.where(valid, 1092.5 - raw, 1.0)
    return _to_mm(metres, valid)


def _converted(decode: Callable[[Path], np.ndarray], depth: Path, color: Path | None, frame_id: str) -> Frame:
    return _mm_frame(decode(depth), color, PRIMESENSE, frame_id)


PCL_BSD = "BSD-3-Clause (PointCloudLibrary)"
UVA = "none stated: UvA CV2 course data, internal use only, never ship"
MOSD = "as the original OSD (TU Wien, research dataset; cite Richtsfeld et al. IROS 2012)"
OPEN3D = "MIT (Open3D repository) + the terms of {}"


def depth_scenes(
    root: PathLike, *, boxes: dict[str, tuple[PersonBox, ...]] | None = None
) -> list[DepthScene]:
    """Every real depth frame in the catalogue, positives first, then negatives; nothing is read yet.

    Parameters
    ----------
    root : str or os.PathLike
        The data root (see :func:`data_root`).
    boxes : dict, optional
        Person boxes by scene name; default :func:`load_person_boxes`.

    Returns
    -------
    list of DepthScene
        Positives: ``pcl:person`` (depth-only PCD) and ``uva:00000`` .. ``uva:00007``.  Negatives:
        ``pcl:office1``, ``pcl:milk_cartoon_all_small_clorox``, the three ``pcl:grabber:*`` TIFF
        pairs, ``pcl:capture0001`` .. ``0005``, ``pcl:region_growing_rgb_tutorial``, the 18 organized
        ``mosd:*`` scenes (of 20) and the Open3D frames (``open3d:redwood:*`` rendered, marked
        ``synthetic``; ``open3d:tum``, ``open3d:sun``, ``open3d:nyu`` real Kinect-class sensors).
        Each has its :func:`scene_group`.  ``fcm-people train`` learns from the non-synthetic
        ones, as the shipped models did, so the uc3m and skeltrack frames are not listed here:
        see :func:`labelled_depth_scenes`.
    """
    root = Path(root)
    boxes = load_person_boxes() if boxes is None else boxes
    scenes: list[DepthScene] = []

    def add(name: str, loader: Callable[[], Frame], path: Path, **kw: Any) -> None:
        has_people = name in boxes and bool(boxes[name])
        scenes.append(
            DepthScene(
                name=name,
                loader=loader,
                path=path,
                has_people=has_people,
                person_boxes=boxes.get(name, ()),
                group=scene_group(name),
                **kw,
            )
        )

    def pcd(name: str, path: Path, **kw: Any) -> None:
        add(name, partial(frame_from_pcd, path, frame_id=name), path, **kw)

    pcl = root / "pcl_data_repo_samples"
    kinect = root / "pcl_kinect_scenes"
    o3d = root / "open3d_rgbd_samples" / "RGBD"

    # positives
    pcd(
        "pcl:person",
        pcl / "person" / "person.pcd",
        licence=PCL_BSD,
        shippable=True,
        sensor="Kinect v1 / Xtion (depth only)",
    )
    for depth_path in sorted((root / "uva_cv2_3dframes_head" / "frames").glob("*_depth.png")):
        stem = depth_path.name.removesuffix("_depth.png")
        name = f"uva:{stem}"
        meta = depth_path.with_name(f"{stem}_meta.json")
        add(
            name,
            partial(_uva_frame, depth_path, meta, name),
            depth_path,
            licence=UVA,
            shippable=False,
            sensor="Structure-Sensor-class depth (colour not registered, left out)",
        )

    # negatives
    for stem in ("office1", "milk_cartoon_all_small_clorox"):
        pcd(f"pcl:{stem}", kinect / f"{stem}.pcd", licence=PCL_BSD, shippable=True, sensor="Kinect v1")
    for depth_path in sorted((kinect / "grabber_sequences" / "tiff").glob("*_depth.tiff")):
        stem = depth_path.name.removesuffix("_depth.tiff")
        name = f"pcl:grabber:{stem}"
        color_path = depth_path.with_name(f"{stem}_rgb.tiff")
        add(
            name,
            partial(frame_from_files, depth_path, color_path, intrinsics=GRABBER, frame_id=name),
            depth_path,
            licence=PCL_BSD,
            shippable=True,
            sensor="Kinect v1 (OpenNI grabber)",
        )
    for path in sorted((pcl / "negatives").glob("*.pcd")):
        pcd(f"pcl:{path.stem}", path, licence=PCL_BSD, shippable=True, sensor="Kinect v1 / Xtion")
    for path in _mosd_paths(root):
        pcd(
            f"mosd:{path.parent.name}/{path.stem}",
            path,
            licence=MOSD,
            shippable=False,
            sensor="Kinect v1 (tabletop)",
        )
    for depth_path in sorted((o3d / "depth").glob("*.png")):
        name = f"open3d:redwood:{depth_path.stem}"
        color_path = o3d / "color" / f"{depth_path.stem}.jpg"
        add(
            name,
            partial(frame_from_files, depth_path, color_path, intrinsics=PRIMESENSE, frame_id=name),
            depth_path,
            licence=OPEN3D.format("Redwood / ICL-NUIM (Choi et al. 2015)"),
            shippable=False,
            synthetic=True,
            sensor="rendered (synthetic, ICL-NUIM style), not a sensor",
        )
    other = o3d / "other_formats"
    add(
        "open3d:tum",
        partial(_converted, _tum_depth, other / "TUM_depth.png", other / "TUM_color.png", "open3d:tum"),
        other / "TUM_depth.png",
        licence=OPEN3D.format("TUM RGB-D (CC BY 4.0, cite Sturm et al. 2012)"),
        shippable=True,
        sensor="Kinect v1 (real)",
    )
    add(
        "open3d:sun",
        partial(_converted, _sun_depth, other / "SUN_depth.png", other / "SUN_color.jpg", "open3d:sun"),
        other / "SUN_depth.png",
        licence=OPEN3D.format("SUN RGB-D (Song et al. 2015)"),
        shippable=False,
        sensor="SUN RGB-D sensor (real)",
    )
    add(
        "open3d:nyu",
        partial(_converted, _nyu_depth, other / "NYU_depth.pgm", None, "open3d:nyu"),
        other / "NYU_depth.pgm",
        licence=OPEN3D.format("NYU Depth v2 (Silberman et al. 2012)"),
        shippable=False,
        sensor="Kinect v1 raw disparity (real; colour not registered, left out)",
    )
    return scenes


UC3M = "LGPL-3.0 (package.xml of UC3MSocialRobots/vision_utils_tests); identifiable people: never ship"
SKELTRACK = "LGPL-3.0 (Skeltrack's COPYING)"
KINECT_V1 = Intrinsics(525.0, 525.0, 319.5, 239.5)  # the uc3m and skeltrack MANIFESTs


def uc3m_depth_mm(depth_path: PathLike) -> np.ndarray:
    """A uc3m ``*_depth.png`` (8-bit quantised) as uint16 millimetres.

    Its ``*_depth_params.yaml`` (OpenCV FileStorage) holds ``alpha`` and ``beta``: metres =
    ``(v - beta) / alpha``, and ``v = 0`` means no reading (the MANIFEST's rule).  Some files load
    as three channels: channel 0 is the value.
    """
    depth_path = Path(depth_path)
    image = _read_gray(depth_path)
    value = (image[..., 0] if image.ndim == 3 else image).astype(np.float64)
    params = cv2.FileStorage(
        str(depth_path.with_name(depth_path.name.replace("_depth.png", "_depth_params.yaml"))),
        cv2.FILE_STORAGE_READ,
    )
    try:
        alpha, beta = params.getNode("alpha").real(), params.getNode("beta").real()
    finally:
        params.release()
    if not alpha > 0:
        raise FrameError(f"{depth_path}: depth_params alpha must be positive, got {alpha}")
    return _to_mm((value - beta) / alpha, value > 0)


def uc3m_user_masks(mask_path: PathLike) -> list[np.ndarray]:
    """The NiTE person masks of a uc3m ``*_user_mask.png``, one bool (H, W) array per person
    (label order; 3-channel files are 0/255 and hold one person)."""
    image = _read_gray(Path(mask_path))
    labels = image[..., 0] if image.ndim == 3 else image
    return [labels == k for k in np.unique(labels) if k != 0]


def _uc3m_frame(prefix: Path, frame_id: str) -> Frame:
    rgb = prefix.with_name(prefix.name + "_rgb.png")
    return _mm_frame(
        uc3m_depth_mm(prefix.with_name(prefix.name + "_depth.png")),
        rgb if rgb.exists() else None,
        KINECT_V1,
        frame_id,
    )


def uc3m_scenes(root: PathLike, *, boxes: dict[str, tuple[PersonBox, ...]] | None = None) -> list[DepthScene]:
    """The uc3m_people_rgbd frames (``uc3m:depth/<name>``, ``uc3m:breast/<time>``), sorted.

    Parameters
    ----------
    root : str or os.PathLike
        The data root (see :func:`data_root`).
    boxes : dict, optional
        Our person boxes by scene name; default those of ``person_boxes_uc3m_skeltrack.json``
        (the man of ``depth/inside1`` and the seated person at the right edge of ``breast/*``,
        whom the NiTE masks miss).  ``{}`` lists the frames with the NiTE masks alone.

    Returns
    -------
    list of DepthScene
        35 frames: registered colour where there is an ``_rgb.png`` (not ``depth/empty_lab2``),
        Kinect v1 intrinsics (525, 525, 319.5, 239.5), depth in mm (:func:`uc3m_depth_mm`).
        ``person_masks`` reads the NiTE masks (:func:`uc3m_user_masks`); ``person_boxes`` holds
        ours; :meth:`DepthScene.persons` gives both.  ``has_people`` is True when either holds a
        person: False only for ``depth/empty_lab`` and ``depth/empty_lab2`` (no person: the
        negatives) and, with ``boxes={}``, ``depth/inside1`` (a seated man, empty NiTE mask: not a
        negative).  ``group`` is :func:`scene_group`.
    """
    boxes = load_person_boxes(UC3M_SKELTRACK_BOXES_PATH) if boxes is None else boxes
    folder = _require_dir(Path(root) / "uc3m_people_rgbd", "uc3m_people_rgbd")
    scenes = []
    for depth_path in sorted(folder.glob("*/*_depth.png")):
        prefix = depth_path.with_name(depth_path.name.removesuffix("_depth.png"))
        name = f"uc3m:{prefix.parent.name}/{prefix.name}"
        mask_path = prefix.with_name(prefix.name + "_user_mask.png")
        masks = partial(uc3m_user_masks, mask_path) if mask_path.exists() else None
        ours = boxes.get(name, ())
        scenes.append(
            DepthScene(
                name=name,
                loader=partial(_uc3m_frame, prefix, name),
                has_people=bool(ours) or (masks is not None and bool(masks())),
                person_boxes=ours,
                licence=UC3M,
                shippable=False,
                sensor="Kinect v1 / OpenNI, 8-bit quantised depth",
                path=depth_path,
                person_masks=masks,
                group=scene_group(name),
            )
        )
    return scenes


def skeltrack_scenes(
    root: PathLike, *, boxes: dict[str, tuple[PersonBox, ...]] | None = None
) -> list[DepthScene]:
    """The 12 skeltrack_depth frames (``skeltrack:<number>``), sorted by name.

    Close upper bodies with the background already cut away by the recording (so never
    negatives), uint16 mm depth, no colour, Kinect v1 intrinsics (525, 525, 319.5, 239.5).
    ``boxes`` (default: ``person_boxes_uc3m_skeltrack.json``) labels every person: one in ten
    frames, two in ``1399145206`` and ``82823944``.  ``has_people`` is True for every frame;
    ``group`` is ``"skeltrack"`` (the same man throughout).
    """
    boxes = load_person_boxes(UC3M_SKELTRACK_BOXES_PATH) if boxes is None else boxes
    folder = _require_dir(Path(root) / "skeltrack_depth" / "frames", "skeltrack_depth")
    scenes = []
    for depth_path in sorted(folder.glob("depth-data-*_depth_mm.png")):
        name = "skeltrack:" + depth_path.name.removeprefix("depth-data-").removesuffix("_depth_mm.png")
        scenes.append(
            DepthScene(
                name=name,
                loader=partial(frame_from_files, depth_path, intrinsics=KINECT_V1, frame_id=name),
                has_people=True,
                person_boxes=boxes.get(name, ()),
                licence=SKELTRACK,
                shippable=False,
                sensor="Kinect v1, background removed by the recording",
                path=depth_path,
                group=scene_group(name),
            )
        )
    return scenes


def labelled_depth_scenes(
    root: PathLike, *, boxes: dict[str, tuple[PersonBox, ...]] | None = None
) -> list[DepthScene]:
    """Every depth frame of the catalogue with its labelled persons and cross-validation group.

    :func:`depth_scenes` (positives, then negatives, as there; the five rendered Redwood frames
    marked ``synthetic``), then :func:`uc3m_scenes` and :func:`skeltrack_scenes`: 46 + 35 + 12
    scenes, 54 of them with people (9 + 33 + 12).  ``fcm-people dataset build`` writes these;
    training still learns from :func:`depth_scenes` alone (the shipped models), and is to switch
    to this list when the models are retrained.

    Parameters
    ----------
    root : str or os.PathLike
        The data root (see :func:`data_root`).
    boxes : dict, optional
        Person boxes by scene name; default :func:`load_labelled_boxes` (both annotation files).

    Raises
    ------
    ValueError
        If ``boxes`` names a scene that is not in the catalogue (a typo in an annotation file).
    """
    boxes = load_labelled_boxes() if boxes is None else boxes
    scenes = (
        depth_scenes(root, boxes=boxes) + uc3m_scenes(root, boxes=boxes) + skeltrack_scenes(root, boxes=boxes)
    )
    unknown = sorted(set(boxes) - {s.name for s in scenes})
    if unknown:
        raise ValueError(f"person boxes name scenes that are not in the catalogue: {unknown}")
    return scenes
