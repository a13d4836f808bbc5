"""The per-robot floor tracker (``service/floor_tracker.py``): smoothing, restarts, age, the
LRU bound, thread safety and bad input."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from service.core.floor_fit import FloorFit, plane_angle_deg
from service.core.frame import FloorPlane
from service.floor_tracker import MAX_ROBOT_ID, FloorTracker


def fitted(height: float, pitch: float = 0.0, roll: float = 0.0) -> FloorFit:
    return FloorFit(FloorPlane.from_sensor_pose(height, pitch, roll), "fitted", 500, 8.0, "test")


NONE = FloorFit(None, "none", 0, math.nan, "no floor")


def test_the_first_fit_is_returned_as_it_is() -> None:
    tracker = FloorTracker()
    fit = fitted(0.74, 3.0)
    assert tracker.update("r1", fit, 0.0) == fit.plane
    assert tracker.prior("r1", 0.1) == fit.plane
    assert tracker.observations("r1") == 1 and len(tracker) == 1


def test_smoothing_is_exponential_in_offset_and_normal() -> None:
    tracker = FloorTracker(smoothing=0.25)
    tracker.update("r1", fitted(1.00, 0.0), 0.0)
    plane = tracker.update("r1", fitted(1.04, 2.0), 0.1)
    assert plane is not None
    assert plane.d == pytest.approx(0.75 * 1.00 + 0.25 * 1.04)
    # the blended normal lies between the two, a quarter of the way (to first order)
    assert plane_angle_deg(plane, FloorPlane.from_sensor_pose(1.0, 0.0)) == pytest.approx(0.5, abs=0.01)
    assert tracker.observations("r1") == 2


def test_noisy_fits_are_smoothed_towards_the_truth() -> None:
    rng = np.random.default_rng(1)
    tracker = FloorTracker(smoothing=0.2)
    raw, smoothed = [], []
    for k in range(200):
        height = 0.8 + rng.normal(0.0, 0.015)
        pitch = 5.0 + rng.normal(0.0, 0.4)
        plane = tracker.update("r1", fitted(height, pitch), k / 30)
        assert plane is not None
        if k >= 20:
            raw.append(height)
            smoothed.append(plane.d)
    assert np.std(smoothed) < 0.5 * np.std(raw)
    assert np.mean(smoothed) == pytest.approx(0.8, abs=0.005)


@pytest.mark.parametrize(("height", "pitch"), [(1.0, 9.0), (1.25, 3.0), (0.25, 3.0)])
def test_a_jump_restarts_the_track(height: float, pitch: float) -> None:
    tracker = FloorTracker(max_jump_deg=5.0, max_jump_m=0.1)
    tracker.update("r1", fitted(1.0, 3.0), 0.0)
    tracker.update("r1", fitted(1.0, 3.0), 0.1)
    new = fitted(height, pitch)
    assert tracker.update("r1", new, 0.2) == new.plane
    assert tracker.observations("r1") == 1


def test_a_stale_track_is_dropped_and_restarted() -> None:
    tracker = FloorTracker(max_age_s=2.0)
    tracker.update("r1", fitted(1.0), 0.0)
    tracker.update("r1", fitted(1.02), 1.0)
    assert tracker.prior("r1", 2.9) is not None  # 1.9 s after the last plane
    assert tracker.prior("r1", 3.1) is None  # 2.1 s: stale, dropped
    assert len(tracker) == 0
    new = fitted(1.02)
    assert tracker.update("r1", new, 3.2) == new.plane  # restarted, not blended
    assert tracker.observations("r1") == 1


def test_frames_without_floor_keep_the_track_until_it_is_stale() -> None:
    tracker = FloorTracker(max_age_s=1.0)
    plane = tracker.update("r1", fitted(0.9), 0.0)
    assert tracker.update("r1", NONE, 0.5) == plane
    assert tracker.update("r1", NONE, 0.9) == plane  # "none" frames do not refresh the track
    assert tracker.update("r1", NONE, 1.1) is None
    assert tracker.prior("r1", 1.1) is None
    assert tracker.update("r2", NONE, 0.0) is None and len(tracker) == 0


def test_robots_are_tracked_apart() -> None:
    tracker = FloorTracker()
    a = tracker.update("a", fitted(0.5), 0.0)
    b = tracker.update("b", fitted(1.5), 0.0)
    assert tracker.prior("a", 0.1) == a and tracker.prior("b", 0.1) == b
    tracker.forget("a")
    tracker.forget("nobody")
    assert tracker.prior("a", 0.1) is None and tracker.prior("b", 0.1) == b


def test_the_least_recently_used_robot_is_dropped() -> None:
    tracker = FloorTracker(max_robots=3)
    for k, robot in enumerate(("a", "b", "c")):
        tracker.update(robot, fitted(1.0), 0.1 * k)
    assert tracker.prior("a", 0.3) is not None  # "a" is used again: "b" is now the oldest
    tracker.update("d", fitted(1.0), 0.4)
    assert len(tracker) == 3
    assert tracker.prior("b", 0.5) is None
    assert all(tracker.prior(robot, 0.5) is not None for robot in ("a", "c", "d"))


def test_concurrent_updates_stay_bounded_and_consistent() -> None:
    tracker = FloorTracker(max_robots=10)
    errors: list[BaseException] = []
    start = threading.Barrier(8)

    def work(worker: int) -> None:
        rng = np.random.default_rng(worker)
        start.wait()
        try:
            for k in range(400):
                robot = f"robot-{rng.integers(0, 25)}"
                plane = tracker.update(robot, fitted(1.0 + rng.normal(0, 0.01), rng.normal(0, 0.5)), k * 0.01)
                assert plane is not None and abs(np.linalg.norm(plane.normal) - 1.0) < 1e-9
                tracker.prior(f"robot-{rng.integers(0, 25)}", k * 0.01)
                assert len(tracker) <= 10
        except BaseException as error:  # collected, re-raised by the main thread
            errors.append(error)

    threads = [threading.Thread(target=work, args=(worker,)) for worker in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors, errors[0]
    assert 1 <= len(tracker) <= 10


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"max_robots": 0}, "max_robots"),
        ({"max_robots": 2.5}, "max_robots"),
        ({"smoothing": 0.0}, "smoothing"),
        ({"smoothing": 1.5}, "smoothing"),
        ({"max_jump_deg": -1.0}, "max_jump_deg"),
        ({"max_jump_m": math.nan}, "max_jump_m"),
        ({"max_age_s": 0.0}, "max_age_s"),
    ],
)
def test_bad_settings_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FloorTracker(**kwargs)


def test_bad_calls_are_refused() -> None:
    tracker = FloorTracker()
    with pytest.raises(ValueError, match="non-empty str"):
        tracker.update("", fitted(1.0), 0.0)
    with pytest.raises(ValueError, match="non-empty str"):
        tracker.prior(7, 0.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at most"):
        tracker.update("r" * (MAX_ROBOT_ID + 1), fitted(1.0), 0.0)
    with pytest.raises(ValueError, match="finite number of seconds"):
        tracker.update("r1", fitted(1.0), math.inf)
    with pytest.raises(ValueError, match="finite number of seconds"):
        tracker.prior("r1", "now")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="FloorFit"):
        tracker.update("r1", FloorPlane.from_sensor_pose(1.0), 0.0)  # type: ignore[arg-type]
    assert len(tracker) == 0
