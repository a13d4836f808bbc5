"""Frames a broken robot or an attacker sends: refused with a FrameError naming the field, never
an OverflowError, a MemoryError or another exception that would become ``internal``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fuzzing import EXTREME_FLOATS, two_people

from service.core import detector as detector_module
from service.core.contour import ContourError
from service.core.floor_fit import _covered_area
from service.core.frame import FloorPlane, Frame, FrameError, Intrinsics
from service.core.loading import load_detector


@pytest.mark.parametrize(
    ("values", "words"),
    [
        ((0.0, -1e200, 0.0, 1e155), "passes through the camera"),  # a ** 2 overflowed here
        ((0.0, -1e-200, 0.0, 1e155), "too far"),
        ((0.0, -1.0, 0.0, 1e6), "too far"),
        ((1.0, 0.0, 0.0, 0.74), "x axis"),  # the camera rolled by 90 degrees
        ((-1e6, 1e-9, 0.0, 0.74), "x axis"),
        ((0.0, 0.0, 0.0, 0.74), "must not be zero"),
        ((0.0, -1.0, 0.0, 0.0), "passes through the camera"),
    ],
)
def test_degenerate_floor_planes_are_refused(values: tuple[float, ...], words: str) -> None:
    with pytest.raises(FrameError, match=words):
        FloorPlane(*values)


def test_tiny_and_huge_coefficients_are_scaled_not_squared() -> None:
    plane = FloorPlane(0.0, -1e-200, 0.0, 0.74e-200)
    assert plane.as_tuple() == pytest.approx((0.0, -1.0, 0.0, 0.74))
    plane = FloorPlane(0.0, 1e300, 0.0, -0.74e300)
    assert plane.as_tuple() == pytest.approx((0.0, -1.0, 0.0, 0.74))


def test_every_extreme_floor_is_a_plane_or_a_frame_error() -> None:
    rng = np.random.default_rng(3)
    for _ in range(2000):
        values = [float(rng.choice(EXTREME_FLOATS)) for _ in range(4)]
        try:
            plane = FloorPlane(*values)
        except FrameError:
            continue
        assert all(math.isfinite(v) for v in plane.as_tuple())
        assert math.isclose(math.hypot(plane.a, plane.b, plane.c), 1.0, rel_tol=1e-9)
        assert 0 < plane.d <= 1000.0


@pytest.mark.parametrize(
    ("values", "words"),
    [
        ((1e-9, 525.0, 320.0, 240.0), "fx and fy must lie"),
        ((525.0, 1e300, 320.0, 240.0), "fx and fy must lie"),
        ((525.0, 525.0, -1e300, 240.0), "cx and cy"),
        ((525.0, 525.0, 320.0, float("inf")), "finite"),
    ],
)
def test_extreme_intrinsics_are_refused(values: tuple[float, ...], words: str) -> None:
    with pytest.raises(FrameError, match=words):
        Intrinsics(*values)


def test_sensor_pose_out_of_range_is_refused() -> None:
    with pytest.raises(FrameError, match="at most 1000"):
        FloorPlane.from_sensor_pose(1e155)
    with pytest.raises(FrameError, match="x axis"):
        FloorPlane.from_sensor_pose(0.74, 0.0, 89.99999999999)


def test_covered_area_of_points_spread_over_a_vast_plane() -> None:
    # a kilometre-wide spread: the compiled pass would allocate a byte per 10 cm cell of it
    xyz = np.array([[0.0, 1e6, -1e6, 0.05], [1.0, 1.0, 1.0, 1.0], [0.0, 1e6, 2e6, 0.05]], dtype=np.float32)
    assert _covered_area(xyz, (0.0, -1.0, 0.0), 0.1) == pytest.approx(3 * 0.01)
    with np.errstate(invalid="ignore"):  # inf * 0 in the projection
        assert _covered_area(np.full((3, 2), np.inf, dtype=np.float32), (0.0, -1.0, 0.0), 0.1) == 0.0


def test_a_domain_without_an_upper_half_is_set_aside(monkeypatch: pytest.MonkeyPatch) -> None:
    """A domain whose upper half is empty (heights too coarse to split, far from the camera) has
    no shape: the detection of the frame goes on without it instead of failing."""
    detector = load_detector()
    frame = two_people()
    expected = detector.detect(frame)
    assert len(expected.domains) >= 2
    real = detector_module.domains_shape_features
    emptied = int(detector_module.segment_frame(frame, detector.config).gated[0])
    seen: list[int] = []

    def features(labels: np.ndarray, height: np.ndarray, boxes: list, domains: np.ndarray, *rest: object):  # type: ignore[no-untyped-def]
        seen.append(len(boxes))
        segmentation_domain = detector_module.segment_frame(frame, detector.config).stats.domain[emptied]
        if segmentation_domain in list(domains):
            raise ContourError("upper half is empty: no contour")
        return real(labels, height, boxes, domains, *rest)

    monkeypatch.setattr(detector_module, "domains_shape_features", features)
    detection = detector.detect(frame)
    assert len(detection.domains) == len(expected.domains) - 1
    kept = [d.box for d in detection.domains]
    assert kept == [d.box for d in expected.domains[1:]]
    assert [d.human for d in detection.domains] == pytest.approx([d.human for d in expected.domains[1:]])


def test_frame_of_an_extreme_floor_is_refused_before_detection() -> None:
    depth = np.full((4, 4), 1000, dtype=np.uint16)
    with pytest.raises(FrameError):
        Frame(depth, Intrinsics(525.0, 525.0, 2.0, 2.0), floor=FloorPlane(0.0, -1e200, 0.0, 1e155))
