"""The floor fit (``service/core/floor_fit.py``, paper §2.1 floor removal).

Core tests (no shared data): rooms ray-cast from a camera at a known height, pitch and roll, with
Kinect-like depth noise, boxes and person-like blobs; a table on the floor; a table alone; frames
with no floor; bad input; the prior modes; determinism; the office1 fixture against its
reference plane.  With ``../shared/data`` (marker ``shared_data``): the hand-made reference
planes of ``service/floor_references.json`` re-fitted from their polygons and recovered by the
fit, real frames re-rendered from a known camera move (the true plane is then the reference plane
moved with the camera), and what each real frame family gives.

The scene helpers (``render_room``, ``rerender``, ``polygon_mask``) are used by
``bench/bench_floor_fit.py`` too.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from service.core.backproject import backproject
from service.core.floor_fit import (
    FloorFit,
    FloorFitSettings,
    fit_floor,
    plane_angle_deg,
    sensor_pose,
)
from service.core.frame import FloorPlane, FrameError, Intrinsics

REPO = Path(__file__).resolve().parents[1]
REFERENCES = REPO / "service" / "floor_references.json"
KINECT = Intrinsics(525.0, 525.0, 319.5, 239.5)

# Accuracy asked of the fit where the floor is in full view (synthetic rooms, re-rendered real
# frames): the accuracy a floor fit must reach to be of use.
MAX_ANGLE_DEG = 2.0
MAX_OFFSET_MM = 30.0


# --------------------------------------------------------------------------------------------
# synthetic scenes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the world frame (metres; y up, the floor at y = 0, the camera
    above the origin looking along +z)."""

    x0: float
    x1: float
    y0: float
    y1: float
    z0: float
    z1: float


@dataclass(frozen=True)
class Person:
    """A standing person: a vertical cylinder (centre ``x``, ``z``) of ``radius`` up to the
    neck, with a sphere for the head."""

    x: float
    z: float
    height: float = 1.7
    radius: float = 0.2


def camera_to_world(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """The rotation taking camera coordinates (x right, y down, z forward) to world ones (y up)
    for a camera pitched down by ``pitch_deg`` and rolled clockwise by ``roll_deg``, the
    convention of ``FloorPlane.from_sensor_pose``."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    x_axis = np.array([1.0, 0.0, 0.0])
    y_axis = np.array([0.0, -math.cos(p), -math.sin(p)])
    z_axis = np.array([0.0, -math.sin(p), math.cos(p)])
    rolled_x = math.cos(r) * x_axis + math.sin(r) * y_axis
    rolled_y = -math.sin(r) * x_axis + math.cos(r) * y_axis
    return np.stack([rolled_x, rolled_y, z_axis], axis=1)


def _kinect_noise(z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Kinect v1 depth: disparity f b / z (f = 580 px, b = 0.075 m) with 0.07 px Gaussian noise,
    quantised to 1/8 px (steps of 2.9 mm at 1 m, 26 mm at 3 m), 2 % dropped readings."""
    fb = 580.0 * 0.075
    disparity = fb / np.maximum(z, 1e-6) + rng.normal(0.0, 0.07, z.shape)
    disparity = np.round(disparity * 8.0) / 8.0
    noisy = np.where(disparity > 0, fb / np.maximum(disparity, 1e-6), np.inf)
    noisy[rng.random(z.shape) < 0.02] = np.inf
    return noisy


def render_room(
    height_m: float,
    pitch_deg: float,
    roll_deg: float,
    *,
    floor: bool = True,
    boxes: tuple[Box, ...] = (),
    people: tuple[Person, ...] = (),
    back_wall_z: float | None = 5.0,
    side_walls_x: float | None = 2.5,
    max_range_m: float = 8.0,
    noise: bool = True,
    seed: int = 0,
    intrinsics: Intrinsics = KINECT,
    shape: tuple[int, int] = (480, 640),
) -> np.ndarray:
    """A uint16 depth image (mm) of a room ray-cast from a camera ``height_m`` above the floor.

    The true floor in the camera frame is ``FloorPlane.from_sensor_pose(height_m, pitch_deg,
    roll_deg)``.  Walls stand at ``z = back_wall_z`` and ``x = +-side_walls_x`` (None: none);
    readings beyond ``max_range_m`` are 0.
    """
    rows, cols = shape
    v, u = np.mgrid[0:rows, 0:cols].astype(np.float64)
    ray_camera = np.stack(
        [(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)]
    )
    ray = np.tensordot(camera_to_world(pitch_deg, roll_deg), ray_camera, axes=1)  # world, z_camera = 1
    origin = np.array([0.0, height_m, 0.0])
    depth = np.full(shape, np.inf)  # the ray parameter t is the camera z of the hit

    def keep(t: np.ndarray) -> None:
        np.minimum(depth, np.where(t > 1e-6, t, np.inf), out=depth)

    with np.errstate(divide="ignore", invalid="ignore"):
        if floor:
            keep(-origin[1] / ray[1])
        if back_wall_z is not None:
            t = (back_wall_z - origin[2]) / ray[2]
            keep(np.where(origin[1] + t * ray[1] >= 0.0, t, np.inf))
        if side_walls_x is not None:
            for x_wall in (-side_walls_x, side_walls_x):
                t = (x_wall - origin[0]) / ray[0]
                keep(np.where(origin[1] + t * ray[1] >= 0.0, t, np.inf))
        for box in boxes:
            low = np.array([box.x0, box.y0, box.z0])[:, None, None]
            high = np.array([box.x1, box.y1, box.z1])[:, None, None]
            t0 = (low - origin[:, None, None]) / ray
            t1 = (high - origin[:, None, None]) / ray
            near = np.nanmax(np.minimum(t0, t1), axis=0)
            far = np.nanmin(np.maximum(t0, t1), axis=0)
            keep(np.where((near <= far) & (far > 0), np.where(near > 0, near, far), np.inf))
        for person in people:
            # vertical cylinder: |(o + t r - c)_xz| = radius, 0 <= y <= neck
            neck = person.height - 0.24
            ox, oz = origin[0] - person.x, origin[2] - person.z
            a = ray[0] ** 2 + ray[2] ** 2
            b = 2 * (ox * ray[0] + oz * ray[2])
            c = ox * ox + oz * oz - person.radius**2
            disc = b * b - 4 * a * c
            t = (-b - np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)
            y = origin[1] + t * ray[1]
            keep(np.where((disc >= 0) & (y >= 0) & (y <= neck), t, np.inf))
            # head: sphere of radius 0.11 above the neck
            centre = np.array([person.x, person.height - 0.12, person.z])[:, None, None]
            oc = origin[:, None, None] - centre
            a = np.sum(ray * ray, axis=0)
            b = 2 * np.sum(oc * ray, axis=0)
            c = np.sum(oc * oc, axis=0) - 0.11**2
            disc = b * b - 4 * a * c
            keep(np.where(disc >= 0, (-b - np.sqrt(np.where(disc >= 0, disc, 0.0))) / (2 * a), np.inf))
    if noise:
        depth = _kinect_noise(depth, np.random.default_rng(seed))
    depth[~(depth <= max_range_m)] = 0.0
    return np.round(depth * 1000.0).astype(np.uint16)


def assert_close(
    fit: FloorFit, truth: FloorPlane, max_angle: float = MAX_ANGLE_DEG, max_mm: float = MAX_OFFSET_MM
):
    assert fit.plane is not None, fit.reason
    angle = plane_angle_deg(fit.plane, truth)
    offset = abs(fit.plane.d - truth.d) * 1000.0
    assert angle <= max_angle and offset <= max_mm, (
        f"{fit.source}: {angle:.2f} deg, {offset:.0f} mm from the true plane ({fit.reason})"
    )


ROOM_BOXES = (Box(-1.2, -0.6, 0.0, 0.5, 2.0, 2.6), Box(0.8, 1.6, 0.0, 0.9, 3.2, 3.8))
ROOM_PEOPLE = (Person(0.1, 2.6), Person(-0.9, 3.6, 1.6))


def furnished_room(height_m: float, pitch_deg: float, roll_deg: float, *, noise: bool = True) -> np.ndarray:
    """``render_room`` with two boxes and two people standing on the floor 2-4 m ahead."""
    return render_room(height_m, pitch_deg, roll_deg, boxes=ROOM_BOXES, people=ROOM_PEOPLE, noise=noise)


POSES = [
    (0.74, 0.0, 0.0),  # Kinect v2 at the paper's height, level
    (1.0, 12.0, 3.0),
    (1.3, 25.0, -6.0),
    (0.5, -8.0, 10.0),
    (1.6, 30.0, 0.0),
    (0.35, 4.0, -20.0),
    (2.2, 33.0, 5.0),
]


@pytest.mark.parametrize(("height", "pitch", "roll"), POSES)
def test_a_room_floor_is_found_within_two_degrees_and_30_mm(height: float, pitch: float, roll: float) -> None:
    depth = furnished_room(height, pitch, roll)
    fit = fit_floor(depth, KINECT)
    assert fit.source == "fitted"
    assert_close(fit, FloorPlane.from_sensor_pose(height, pitch, roll))
    assert fit.inliers > 0 and 0 < fit.rms_mm < 30


def test_a_room_floor_is_fitted_to_the_noise_level() -> None:
    """On a level camera at 0.74 m the fit is far better than the stated tolerance: the
    remaining error is the Kinect-like noise averaged over a thousand points."""
    depth = furnished_room(0.74, 0.0, 0.0)
    fit = fit_floor(depth, KINECT)
    assert_close(fit, FloorPlane.from_sensor_pose(0.74, 0.0, 0.0), max_angle=0.3, max_mm=8.0)


def test_without_noise_the_plane_is_exact() -> None:
    depth = furnished_room(1.1, 10.0, -4.0, noise=False)
    fit = fit_floor(depth, KINECT)
    # mm quantisation of the depth image is all that is left
    assert_close(fit, FloorPlane.from_sensor_pose(1.1, 10.0, -4.0), max_angle=0.05, max_mm=2.0)


@pytest.mark.parametrize(
    ("shape", "intrinsics"),
    [
        ((576, 640), Intrinsics(504.0, 504.0, 320.0, 288.0)),  # Azure Kinect NFOV unbinned
        ((240, 320), Intrinsics(262.5, 262.5, 159.5, 119.5)),  # Kinect v1 at half resolution
        ((720, 1280), Intrinsics(640.0, 640.0, 639.5, 359.5)),  # a 720p depth camera
    ],
    ids=["640x576", "320x240", "1280x720"],
)
def test_other_resolutions(shape: tuple[int, int], intrinsics: Intrinsics) -> None:
    depth = render_room(
        1.0, 12.0, 3.0, boxes=ROOM_BOXES, people=ROOM_PEOPLE, intrinsics=intrinsics, shape=shape
    )
    assert_close(fit_floor(depth, intrinsics), FloorPlane.from_sensor_pose(1.0, 12.0, 3.0))


def test_a_table_on_the_floor_gives_the_floor() -> None:
    """A 1.8 x 1.4 m table top, 0.75 m high, in front of a camera 1.4 m up and pitched 30
    degrees down fills most of the view; the floor shows beside and beyond it (a seventh of the
    table's pixels).  The table is the largest horizontal plane below the camera, the floor the
    lowest well-supported one: the fit must give the floor."""
    depth = render_room(1.4, 30.0, 0.0, boxes=(Box(-0.9, 0.9, 0.72, 0.75, 0.4, 1.8),), side_walls_x=None)
    truth = FloorPlane.from_sensor_pose(1.4, 30.0, 0.0)
    table_plane = FloorPlane(truth.a, truth.b, truth.c, truth.d - 0.75)
    points = backproject(depth, KINECT)
    height = (points.x * truth.a + points.y * truth.b + points.z * truth.c) / 1000.0 + truth.d
    on_table = np.count_nonzero((np.abs(height - 0.75) < 0.03) & points.valid)
    on_floor = np.count_nonzero((np.abs(height) < 0.03) & points.valid)
    assert on_table > 5 * on_floor  # the table dominates
    fit = fit_floor(depth, KINECT)
    assert_close(fit, truth)
    # with the table as a tracking prior (a track that once locked onto it), the floor below wins
    tracked = fit_floor(depth, KINECT, prior=table_plane)
    assert tracked.source == "fitted" and "points under it" in tracked.reason
    assert_close(tracked, truth)


def test_a_table_alone_is_taken_for_the_floor() -> None:
    """Documented limitation: a camera above a table top that fills the view, with no floor
    visible, cannot tell the table from a floor: the fit returns the table top (0.4 m below the
    camera here).  A given floor keeps it out: it is refined only within 0.25 m of itself."""
    table = (Box(-3.0, 3.0, 0.62, 0.65, 0.0, 4.0),)
    depth = render_room(1.05, 30.0, 0.0, boxes=table, back_wall_z=None, side_walls_x=None)
    fit = fit_floor(depth, KINECT)
    assert_close(fit, FloorPlane.from_sensor_pose(1.05 - 0.65, 30.0, 0.0))
    floor = FloorPlane.from_sensor_pose(1.05, 30.0, 0.0)
    kept = fit_floor(depth, KINECT, prior=floor, given=True)
    assert kept.source == "given" and kept.plane is floor


def test_a_close_person_without_background_gives_none() -> None:
    """Skeltrack-like: one person 1.2 m in front, everything beyond 2 m cut away."""
    depth = render_room(1.0, 0.0, 0.0, people=(Person(0.0, 1.2, 1.75, 0.25),), max_range_m=2.0)
    assert 0.05 < np.mean(depth > 0) < 0.5
    fit = fit_floor(depth, KINECT)
    assert fit.source == "none" and fit.plane is None and fit.inliers == 0 and math.isnan(fit.rms_mm)
    assert fit.reason.startswith("no floor below the camera")


def test_walls_and_people_without_floor_give_none() -> None:
    depth = render_room(
        1.2, -15.0, 0.0, floor=False, people=(Person(0.3, 2.0), Person(-0.6, 2.8)), back_wall_z=3.5
    )
    assert fit_floor(depth, KINECT).source == "none"


def test_a_floor_beyond_the_tilt_bound_is_not_fitted_without_a_prior() -> None:
    """PCL's grabber frames look 47 degrees down at a carpet: beyond the 35 degree bound."""
    depth = furnished_room(0.72, 47.0, -6.0)
    assert fit_floor(depth, KINECT).source == "none"
    wide = fit_floor(depth, KINECT, settings=FloorFitSettings(max_pitch_deg=50.0))
    assert_close(wide, FloorPlane.from_sensor_pose(0.72, 47.0, -6.0))


# --------------------------------------------------------------------------------------------
# priors
# --------------------------------------------------------------------------------------------


def test_a_given_floor_near_the_truth_is_refined() -> None:
    truth = FloorPlane.from_sensor_pose(0.9, 10.0, 2.0)
    depth = furnished_room(0.9, 10.0, 2.0)
    given = FloorPlane.from_sensor_pose(1.05, 14.0, -2.0)  # 0.15 m and ~5.6 degrees off
    fit = fit_floor(depth, KINECT, prior=given, given=True)
    assert fit.source == "refined"
    assert_close(fit, truth)
    assert "turned by" in fit.reason


def test_a_given_floor_is_kept_when_the_frame_shows_no_floor() -> None:
    depth = render_room(1.0, 0.0, 0.0, people=(Person(0.0, 1.2, 1.75, 0.25),), max_range_m=2.0)
    given = FloorPlane.from_sensor_pose(1.0, 0.0, 0.0)
    fit = fit_floor(depth, KINECT, prior=given, given=True)
    assert fit.source == "given" and fit.plane is given
    assert fit.reason.startswith("kept the given floor")


def test_a_given_floor_far_from_the_frame_floor_is_kept_unchanged() -> None:
    """The refinement stays within 10 degrees and 0.25 m of the given plane: a robot whose
    given pose is 0.5 m off gets its own plane back, never a plane the search found elsewhere."""
    depth = furnished_room(0.9, 10.0, 0.0)
    given = FloorPlane.from_sensor_pose(1.4, 10.0, 0.0)
    fit = fit_floor(depth, KINECT, prior=given, given=True)
    assert fit.source == "given" and fit.plane is given


def test_a_given_steep_floor_is_refined_beyond_the_tilt_bound() -> None:
    depth = furnished_room(0.72, 47.0, -6.0)
    truth = FloorPlane.from_sensor_pose(0.72, 47.0, -6.0)
    fit = fit_floor(depth, KINECT, prior=FloorPlane.from_sensor_pose(0.8, 44.0, -3.0), given=True)
    assert fit.source == "refined"
    assert_close(fit, truth)


def test_a_tracking_prior_gives_a_fitted_plane_and_falls_back_to_a_full_search() -> None:
    truth = FloorPlane.from_sensor_pose(1.0, 12.0, 3.0)
    depth = furnished_room(1.0, 12.0, 3.0)
    near = fit_floor(depth, KINECT, prior=FloorPlane.from_sensor_pose(1.05, 13.0, 2.0))
    assert near.source == "fitted" and "near the tracked floor" in near.reason
    assert_close(near, truth)
    # a stale track 0.6 m off: nothing near it, the full search finds the floor
    far = fit_floor(depth, KINECT, prior=FloorPlane.from_sensor_pose(1.6, 12.0, 3.0))
    assert far.source == "fitted" and far.reason.startswith("nothing near the tracked floor (")
    assert_close(far, truth)


def test_a_tracking_prior_on_a_frame_without_floor_gives_none() -> None:
    depth = render_room(1.0, 0.0, 0.0, people=(Person(0.0, 1.2, 1.75, 0.25),), max_range_m=2.0)
    fit = fit_floor(depth, KINECT, prior=FloorPlane.from_sensor_pose(1.0, 0.0, 0.0))
    assert fit.source == "none" and fit.plane is None


# --------------------------------------------------------------------------------------------
# determinism, the result type, helpers, bad input
# --------------------------------------------------------------------------------------------


def test_the_same_seed_gives_the_same_fit_and_other_seeds_agree() -> None:
    depth = furnished_room(1.0, 12.0, 3.0)
    first = fit_floor(depth, KINECT, rng_seed=7)
    again = fit_floor(depth.copy(), KINECT, rng_seed=7)
    assert first == again
    before = np.random.get_state()  # noqa: NPY002 - checking that the legacy global RNG is untouched
    others = [fit_floor(depth, KINECT, rng_seed=seed) for seed in range(5)]
    after = np.random.get_state()  # noqa: NPY002
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))
    for fit in others:
        assert fit.plane is not None and first.plane is not None
        assert plane_angle_deg(fit.plane, first.plane) < 0.5
        assert abs(fit.plane.d - first.plane.d) < 0.02


def test_floor_fit_keeps_plane_and_source_consistent() -> None:
    plane = FloorPlane.from_sensor_pose(1.0)
    with pytest.raises(ValueError, match="source 'fitted' with plane None"):
        FloorFit(None, "fitted", 0, math.nan, "x")
    with pytest.raises(ValueError, match="source 'none'"):
        FloorFit(plane, "none", 0, math.nan, "x")
    with pytest.raises(ValueError, match="unknown source"):
        FloorFit(plane, "guessed", 0, math.nan, "x")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("height", "pitch", "roll"), [(0.74, 0.0, 0.0), (1.3, 25.0, -6.0), (0.4, -30.0, 40.0)]
)
def test_sensor_pose_inverts_from_sensor_pose(height: float, pitch: float, roll: float) -> None:
    assert sensor_pose(FloorPlane.from_sensor_pose(height, pitch, roll)) == pytest.approx(
        (height, pitch, roll)
    )


def test_plane_angle() -> None:
    level = FloorPlane.from_sensor_pose(1.0)
    assert plane_angle_deg(level, level) == pytest.approx(0.0, abs=1e-6)
    assert plane_angle_deg(level, FloorPlane.from_sensor_pose(2.0, 7.0, 0.0)) == pytest.approx(7.0)


@pytest.mark.parametrize(
    "depth",
    [
        np.zeros((480, 640), np.float32),
        np.zeros((480, 640), np.int32),
        np.zeros((480, 640), np.uint8),
        np.zeros((480, 640, 1), np.uint16),
        np.zeros((1, 640), np.uint16),
        [[1000, 1000], [1000, 1000]],
    ],
    ids=["float32", "int32", "uint8", "3-d", "one row", "list"],
)
def test_bad_depth_is_a_frame_error(depth: object) -> None:
    with pytest.raises(FrameError, match="depth must"):
        fit_floor(depth, KINECT)  # type: ignore[arg-type]


@pytest.mark.parametrize("value", [0, 9000], ids=["all zero", "all beyond max depth"])
def test_a_frame_without_readings_is_a_frame_error(value: int) -> None:
    with pytest.raises(FrameError, match="no reading between 1 and 8000 mm"):
        fit_floor(np.full((480, 640), value, np.uint16), KINECT)


def test_bad_arguments_are_clear_errors() -> None:
    depth = render_room(1.0, 0.0, 0.0, noise=False)
    with pytest.raises(FrameError, match="intrinsics must be an Intrinsics"):
        fit_floor(depth, (525.0, 525.0, 319.5, 239.5))  # type: ignore[arg-type]
    with pytest.raises(FrameError, match="prior must be a FloorPlane"):
        fit_floor(depth, KINECT, prior=(0.0, -1.0, 0.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="given=True needs the frame's floor as prior"):
        fit_floor(depth, KINECT, given=True)
    with pytest.raises(ValueError, match="settings must be a FloorFitSettings"):
        fit_floor(depth, KINECT, settings={"inlier_mm": 30})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="min_height_m < max_height_m"):
        FloorFitSettings(min_height_m=3.0)
    with pytest.raises(ValueError, match="max_pitch_deg"):
        FloorFitSettings(max_pitch_deg=90.0)


def test_tiny_and_sparse_frames_do_not_crash() -> None:
    assert fit_floor(np.full((2, 2), 1500, np.uint16), KINECT).source == "none"
    sparse = np.zeros((480, 640), np.uint16)
    sparse[400, 100] = 1200
    assert fit_floor(sparse, KINECT).source == "none"
    assert fit_floor(sparse, KINECT, prior=FloorPlane.from_sensor_pose(1.0), given=True).source == "given"


# --------------------------------------------------------------------------------------------
# reference planes (service/floor_references.json)
# --------------------------------------------------------------------------------------------


def load_references() -> dict[str, dict]:
    with open(REFERENCES, encoding="utf-8") as fp:
        doc = json.load(fp)
    assert doc["schema"] == 1
    return doc["frames"]


def polygon_mask(shape: tuple[int, int], polygons: list[list[list[int]]]) -> np.ndarray:
    """The pixels inside any of the ``polygons`` ([x, y] vertices), as cv2.fillPoly fills them."""
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.array(p, np.int32) for p in polygons], 1)
    return mask.astype(bool)


def reference_points(depth: np.ndarray, intrinsics: Intrinsics, polygons: list) -> np.ndarray:
    """Camera coordinates (metres, ``(n, 3)``) of the valid pixels inside the polygons."""
    points = backproject(depth, intrinsics)
    inside = polygon_mask(depth.shape, polygons) & points.valid
    return (
        np.stack([points.x[inside], points.y[inside], points.z[inside]], axis=1).astype(np.float64) / 1000.0
    )


def floor_height_error_mm(plane: FloorPlane, points: np.ndarray) -> float:
    """Mean |distance| of the reference points (on the floor) to ``plane``, mm: how far the
    fitted floor lies from the floor where it is seen."""
    return float(np.mean(np.abs(points @ plane.normal + plane.d))) * 1000.0


def test_references_file_is_well_formed() -> None:
    frames = load_references()
    assert len(frames) >= 8
    for name, entry in frames.items():
        plane = FloorPlane(*entry["plane"])
        assert plane.as_tuple() == pytest.approx(tuple(entry["plane"]), abs=1e-6), name  # stored normalised
        assert sensor_pose(plane) == pytest.approx(
            (entry["height_m"], entry["pitch_deg"], entry["roll_deg"]), abs=0.01
        ), name
        assert entry["polygons"] and all(len(p) >= 3 for p in entry["polygons"]), name
        assert entry["rms_mm"] < 15.0, name


def test_office1_fixture_floor_matches_its_reference() -> None:
    """tests/fixtures/office1 (BSD) is pcl:office1: its floor is a 4 % patch 2-3.5 m away.
    The fit uses all of the visible floor (also under the desk), the reference the patch: they
    agree to 0.8 degrees, 48 mm at the camera and 3 mm mean on the patch (measured)."""
    from service.core.io import frame_from_files

    fixtures = REPO / "tests" / "fixtures"
    frame = frame_from_files(
        fixtures / "office1_depth_mm.png", intrinsics=Intrinsics(525.0, 525.0, 320.0, 240.0)
    )
    entry = load_references()["pcl:office1"]
    reference = FloorPlane(*entry["plane"])
    fit = fit_floor(frame.depth, frame.intrinsics)
    assert fit.source == "fitted"
    assert_close(fit, reference, max_angle=1.5, max_mm=70.0)
    assert fit.plane is not None
    assert (
        floor_height_error_mm(fit.plane, reference_points(frame.depth, frame.intrinsics, entry["polygons"]))
        < 15.0
    )


# --------------------------------------------------------------------------------------------
# real frames (../shared/data)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_scenes(data_root: Path) -> dict:
    from service import datasets

    scenes = (
        datasets.depth_scenes(data_root)
        + datasets.uc3m_scenes(data_root)
        + datasets.skeltrack_scenes(data_root)
    )
    return {scene.name: scene for scene in scenes}


@pytest.mark.shared_data
def test_reference_planes_refit_from_their_polygons(real_scenes: dict) -> None:
    for name, entry in load_references().items():
        frame = real_scenes[name].load()
        assert list(frame.intrinsics.as_tuple()) == pytest.approx(entry["intrinsics"], abs=1e-3), name
        points = reference_points(frame.depth, frame.intrinsics, entry["polygons"])
        assert len(points) == entry["points"], name
        centre = points.mean(axis=0)
        normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
        refit = FloorPlane(float(normal[0]), float(normal[1]), float(normal[2]), float(-normal @ centre))
        assert refit.as_tuple() == pytest.approx(tuple(entry["plane"]), abs=1e-5), name


# Measured on the reference frames (bench/bench_floor_fit.py): at most 0.8 degrees, 48 mm at
# the camera (office1's far patch) and 7 mm mean on the marked floor; the bounds leave room.
REFERENCE_MAX_ANGLE_DEG = 1.5
REFERENCE_MAX_OFFSET_MM = 60.0
REFERENCE_MAX_FLOOR_MM = 15.0


@pytest.mark.shared_data
def test_the_fit_recovers_every_reference_plane(real_scenes: dict) -> None:
    steep = FloorFitSettings(max_pitch_deg=50.0)
    for name, entry in load_references().items():
        frame = real_scenes[name].load()
        reference = FloorPlane(*entry["plane"])
        fit = fit_floor(frame.depth, frame.intrinsics)
        if abs(entry["pitch_deg"]) > FloorFitSettings().max_pitch_deg:
            assert fit.source == "none", name  # beyond the tilt bound: the grabber frames
            fit = fit_floor(frame.depth, frame.intrinsics, settings=steep)
        assert fit.source == "fitted", (name, fit.reason)
        assert_close(fit, reference, REFERENCE_MAX_ANGLE_DEG, REFERENCE_MAX_OFFSET_MM)
        assert fit.plane is not None
        points = reference_points(frame.depth, frame.intrinsics, entry["polygons"])
        assert floor_height_error_mm(fit.plane, points) < REFERENCE_MAX_FLOOR_MM, name
        # the frame's own floor, given a little off, is refined back to it
        off = FloorPlane.from_sensor_pose(
            entry["height_m"] + 0.1, entry["pitch_deg"] + 3.0, entry["roll_deg"]
        )
        refined = fit_floor(frame.depth, frame.intrinsics, prior=off, given=True)
        assert refined.source == "refined", (name, refined.reason)
        assert_close(refined, reference, REFERENCE_MAX_ANGLE_DEG, REFERENCE_MAX_OFFSET_MM)


def rotation(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """New camera from old camera: the optical axis turned down by ``pitch_deg`` (about x), then
    the camera turned clockwise by ``roll_deg`` about the optical axis."""
    p, r = math.radians(pitch_deg), math.radians(roll_deg)
    about_x = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    about_z = np.array([[math.cos(r), math.sin(r), 0], [-math.sin(r), math.cos(r), 0], [0, 0, 1]])
    return about_z @ about_x


def rerender(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    floor: FloorPlane,
    *,
    lift_m: float = 0.0,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
) -> tuple[np.ndarray, FloorPlane]:
    """Re-project a depth frame's points into a camera moved ``lift_m`` up along the floor's
    normal and turned by ``pitch_deg`` and ``roll_deg``: the new depth image (nearest point
    per pixel, each point splatted on 2x2 pixels to close the gaps; no data = 0) and the
    floor in the new camera frame, ``n' = Q n``, ``d' = d + lift`` (exact for the plane given)."""
    points = backproject(depth, intrinsics)
    xyz = np.stack([points.x[points.valid], points.y[points.valid], points.z[points.valid]]) / 1000.0
    shift = lift_m * floor.normal  # the new camera centre in the old frame
    turn = rotation(pitch_deg, roll_deg)
    moved = turn @ (xyz - shift[:, None])
    ahead = moved[2] > 0.1
    x, y, z = moved[:, ahead]
    u = np.round(intrinsics.fx * x / z + intrinsics.cx).astype(np.int64)
    v = np.round(intrinsics.fy * y / z + intrinsics.cy).astype(np.int64)
    order = np.argsort(-z, kind="stable")  # far first: the nearest point is written last
    rows, cols = depth.shape
    out = np.zeros(depth.shape, np.float64)
    for du in (0, 1):
        for dv in (0, 1):
            uu, vv, zz = u[order] + du, v[order] + dv, z[order]
            inside = (uu >= 0) & (uu < cols) & (vv >= 0) & (vv < rows)
            out[vv[inside], uu[inside]] = zz[inside]
    a, b, c = (float(v) for v in turn @ floor.normal)
    new_floor = FloorPlane(a, b, c, floor.d + lift_m)
    return np.clip(np.round(out * 1000.0), 0, 65535).astype(np.uint16), new_floor


# Camera moves that keep the floor in view (lift m, pitch deg, roll deg).  Turning further than
# about -8 degrees up or 15 degrees down leaves the re-rendered floor as a strip at one image edge
# (nothing was seen beyond the original view): bench/bench_floor_fit.py reports those too.
MOVES = [
    (0.3, 0.0, 0.0),
    (-0.2, 0.0, 0.0),
    (0.0, 10.0, 0.0),
    (0.0, 0.0, 8.0),
    (0.2, 8.0, -5.0),
    (-0.3, 5.0, -8.0),
]
# for cameras already pitched about 32 degrees down (the PCL floor frames): turn up, not down
STEEP_MOVES = [(0.3, 0.0, 0.0), (-0.2, -8.0, -6.0), (0.2, -5.0, 3.0), (0.0, 0.0, 10.0)]


def moves_for(pitch_deg: float) -> list[tuple[float, float, float]]:
    return STEEP_MOVES if pitch_deg > 20.0 else MOVES


RERENDERED = [
    "uc3m:depth/alberto1",
    "uc3m:depth/alvaro1",
    "uc3m:depth/juggling1",
    "uc3m:depth/david_arnaud1",
    "pcl:region_growing_rgb_tutorial",
    "pcl:milk_cartoon_all_small_clorox",
]


@pytest.mark.shared_data
@pytest.mark.parametrize("name", RERENDERED)
def test_rerendered_real_frames_recover_the_moved_floor(real_scenes: dict, name: str) -> None:
    entry = load_references()[name]
    frame = real_scenes[name].load()
    reference = FloorPlane(*entry["plane"])
    for lift, pitch, roll in moves_for(entry["pitch_deg"]):
        depth, truth = rerender(
            frame.depth, frame.intrinsics, reference, lift_m=lift, pitch_deg=pitch, roll_deg=roll
        )
        assert sensor_pose(truth)[0] == pytest.approx(reference.d + lift)
        fit = fit_floor(depth, frame.intrinsics)
        assert fit.source == "fitted", (name, lift, pitch, roll, fit.reason)
        assert_close(fit, truth)


def test_rerender_of_a_synthetic_room_matches_rendering_it_there() -> None:
    """The re-rendering itself: moving a rendered room's camera gives the plane that rendering
    from the moved camera has."""
    depth = furnished_room(0.8, 5.0, 0.0, noise=False)
    moved, plane = rerender(
        depth, KINECT, FloorPlane.from_sensor_pose(0.8, 5.0, 0.0), lift_m=0.3, pitch_deg=6.0, roll_deg=4.0
    )
    height, pitch, roll = sensor_pose(plane)
    assert (height, pitch, roll) == pytest.approx((1.1, 11.0, 4.0), abs=0.3)
    assert_close(fit_floor(moved, KINECT), plane)


@pytest.mark.shared_data
def test_frame_families(real_scenes: dict) -> None:
    """What each family gives (bench/bench_floor_fit.py prints them all): skeltrack (background
    cut away) never a floor; the uc3m frames with floor in view always one, the same for the 22
    frames of one fixed camera; mOSD tabletop frames, where no floor is in view, either the table
    top (0.59 m below the camera) or nothing (their camera pitch is 33-43 degrees, around the
    35 degree bound)."""
    for name, scene in real_scenes.items():
        if name.startswith("skeltrack:"):
            frame = scene.load()
            assert fit_floor(frame.depth, frame.intrinsics).source == "none", name
    # inside1: a man seated close, no floor; empty_lab2: a floor strip of 2 % of the frame that
    # 7 seeds in 8 find (bench/bench_floor_fit.py)
    with_floor = [
        n for n in real_scenes if n.startswith("uc3m:depth/") and n[11:] not in ("inside1", "empty_lab2")
    ]
    for name in with_floor + [n for n in real_scenes if n.startswith("uc3m:breast/")]:
        frame = real_scenes[name].load()
        assert fit_floor(frame.depth, frame.intrinsics).source == "fitted", name
    breast = []
    for name in (n for n in real_scenes if n.startswith("uc3m:breast/")):
        frame = real_scenes[name].load()
        plane = fit_floor(frame.depth, frame.intrinsics).plane
        assert plane is not None
        breast.append(plane)
    median = FloorPlane(*np.median([p.as_tuple() for p in breast], axis=0))
    for plane in breast:
        assert plane_angle_deg(plane, median) < 1.0 and abs(plane.d - median.d) < 0.04
    for name in (n for n in real_scenes if n.startswith("mosd:")):
        frame = real_scenes[name].load()
        fit = fit_floor(frame.depth, frame.intrinsics)
        if fit.plane is not None:
            assert abs(fit.plane.d - 0.59) < 0.1, (name, fit.reason)
