"""detection_to_json, what the service sends, is exactly encode_result(detection_to_dict(...))."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fixture_frames import office_frame

from client import wire
from service.core.io import frame_from_pcd
from service.core.loading import load_detector
from service.core.results import Detection, Domain, TargetMatch, detection_to_dict, detection_to_json

FIXTURES = Path(__file__).parent / "fixtures"


def same_text(detection: Detection) -> None:
    assert detection_to_json(detection) == wire.encode_result(detection_to_dict(detection))


@pytest.mark.parametrize(("fixture", "mode"), [("person.pcd", "default"), ("office1", "paper")])
def test_real_detections(fixture: str, mode: str) -> None:
    # office1 has no person: the default's checks leave no domain there, the paper's gate nine
    if fixture == "person.pcd":
        frame = frame_from_pcd(FIXTURES / "person.pcd")
    else:
        frame = office_frame()
    detection = load_detector(mode=mode).detect(frame)  # type: ignore[arg-type]
    assert detection.domains
    same_text(detection)


def test_targets_names_frame_ids_and_odd_contours() -> None:
    def domain(i: int, contour: np.ndarray, targets: dict[str, TargetMatch]) -> Domain:
        best = max(targets, key=lambda n: targets[n].membership) if targets else None
        return Domain(
            id=i,
            box=(0, 1, 2, 3),
            contour=contour,
            centroid_m=(0.123456, -1.0, 2.5),
            height_m=1.712345,
            width_m=0.5,
            pixel_count=1234,
            human=0.987654321,
            is_human=True,
            target=None if best is None else targets[best].membership,
            is_target=None if best is None else targets[best].is_target,
            target_name=best,
            targets=targets,
        )

    domains = (
        domain(0, np.array([[5, 7]], dtype=np.int32), {}),
        domain(1, np.array([[0, 0], [639, 479], [-3, 12]], dtype=np.int64), {"ada": TargetMatch(0.7, True)}),
        domain(
            2,
            np.zeros((0, 2), dtype=np.int32),
            {"zoë": TargetMatch(0.2, False), "b": TargetMatch(0.4, False)},
        ),
    )
    for frame_id in ("", 'robot/7 "front" ü'):
        same_text(Detection(domains=domains, timings={"total_ms": 1.234567}, frame_id=frame_id))
    same_text(Detection(domains=(), timings={}, frame_id="x"))


def test_contour_text_is_json_dumps_of_the_lists() -> None:
    # The compiled writer (_results.pyx) against json.dumps of the nested lists, for the int
    # and float arrays a contour may be (floats are truncated, as astype(int) does).
    import json

    from service.core.results import _points_json

    rng = np.random.default_rng(5)
    extremes = np.array([[0, -1], [np.iinfo(np.int64).max, np.iinfo(np.int64).min], [-9, 10]], dtype=np.int64)
    arrays = [extremes, np.zeros((0, 2), np.int32), np.array([[7, 3]], np.int16)]
    for _ in range(50):
        n = int(rng.integers(0, 400))
        arrays.append(rng.integers(-(10**12), 10**12, (n, 2)))
        arrays.append(rng.integers(-5, 700, (n, 2)).astype(np.int32))
        arrays.append(rng.uniform(-1000, 1000, (n, 2)))
    for points in arrays:
        expected = json.dumps(points.astype(int).tolist(), separators=(",", ":"))
        assert _points_json(points) == expected
