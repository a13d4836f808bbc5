"""Per-robot floor tracking: a bounded, thread-safe smoother of the floors fitted frame by frame.

:func:`service.core.floor_fit.fit_floor` fits each frame on its own.  A robot's floor changes
slowly (bumps, a pitch servo), so the service keeps one track per robot: :meth:`FloorTracker.update`
folds each frame's fit into it and returns the smoothed plane, and :meth:`FloorTracker.prior`
gives the plane to pass to the next fit as its tracking prior (``fit_floor(..., prior=...)``,
``given=False``), which narrows that fit's search.

Smoothing
---------
Exponential, per observation: ``n <- normalise((1 - a) n + a n_new)``, ``d <- (1 - a) d + a d_new``
with ``a = smoothing``.  A track restarts from the new plane when that plane jumps more than
``max_jump_deg`` or ``max_jump_m`` from it (the robot turned its camera, or went from a table
to the floor), or when the track has had no plane for more than ``max_age_s`` seconds.  A frame
without a floor (``source == "none"``) leaves the track as it is: while it is fresh, ``update``
still returns it, so a robot that sees only a person's upper body keeps its last floor.

Defaults, and why: on the 22 uc3m ``breast`` frames of one fixed Kinect the fitted height spreads
over 22 mm (sd 5.4 mm) and the normals lie within 0.33 degrees of their median
(``bench/bench_floor_fit.py``); ``smoothing = 0.2`` shrinks the spread to a third
(``sqrt(a / (2 - a))``: sd ~1.8 mm) for a lag of about 1 / a = 5 frames, and the jump bounds
(5 degrees, 0.1 m) sit well above that spread and well below a table top (0.6-0.8 m above the
floor).  The tracker follows a jump at once (a restart, not a blend): a robot whose fit moves
from the floor to a table top (no floor in view) tracks the table until the floor is seen again.

Bounds
------
At most ``max_robots`` tracks, least recently used first out; robot ids of at most
``MAX_ROBOT_ID`` characters.  Nothing is queued: each call does O(1) work under one lock, so the
tracker may be shared by the HTTP and Zenoh threads.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

from service.core.floor_fit import FloorFit, plane_angle_deg
from service.core.frame import FloorPlane

__all__ = ["MAX_ROBOT_ID", "FloorTracker"]

MAX_ROBOT_ID = 256


@dataclass
class _Track:
    plane: FloorPlane
    updated: float  # time of the last observation with a plane
    observations: int


class FloorTracker:
    """Smoothed floor planes of up to ``max_robots`` robots (see the module docstring).

    Parameters
    ----------
    max_robots : int
        Most tracks kept; the least recently used one is dropped to make room.
    smoothing : float
        Weight of a new fit, in (0, 1]; 1 keeps the latest fit unsmoothed.
    max_jump_deg, max_jump_m : float
        A fit whose normal differs from the track by more than ``max_jump_deg`` degrees, or
        whose offset ``d`` (camera height) by more than ``max_jump_m`` metres, restarts it.
    max_age_s : float
        A track with no plane for longer than this (seconds, in the clock of ``now``) is stale:
        ``prior`` and ``update`` no longer return it, and the next plane restarts it.
    """

    def __init__(
        self,
        max_robots: int = 64,
        *,
        smoothing: float = 0.2,
        max_jump_deg: float = 5.0,
        max_jump_m: float = 0.1,
        max_age_s: float = 2.0,
    ) -> None:
        if not isinstance(max_robots, int) or max_robots < 1:
            raise ValueError(f"max_robots must be an int >= 1, got {max_robots!r}")
        for name, value in (
            ("max_jump_deg", max_jump_deg),
            ("max_jump_m", max_jump_m),
            ("max_age_s", max_age_s),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not (isinstance(smoothing, (int, float)) and 0 < smoothing <= 1):
            raise ValueError(f"smoothing must lie in (0, 1], got {smoothing!r}")
        self.max_robots = max_robots
        self.smoothing = float(smoothing)
        self.max_jump_deg = float(max_jump_deg)
        self.max_jump_m = float(max_jump_m)
        self.max_age_s = float(max_age_s)
        self._tracks: OrderedDict[str, _Track] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        with self._lock:
            return len(self._tracks)

    def update(self, robot: str, fit: FloorFit, now: float) -> FloorPlane | None:
        """Fold ``fit`` (of a frame of ``robot`` at time ``now``, seconds) into the robot's track
        and return the smoothed plane, or None when the robot has no fresh track."""
        _check_robot(robot)
        if not isinstance(fit, FloorFit):
            raise TypeError(f"fit must be a FloorFit, got {type(fit).__name__}")
        now = _check_time(now)
        with self._lock:
            track = self._fresh(robot, now)
            if fit.plane is None:
                return None if track is None else track.plane
            if track is None or self._jumps(track.plane, fit.plane):
                track = _Track(fit.plane, now, 1)
            else:
                track = _Track(
                    self._blend(track.plane, fit.plane), max(track.updated, now), track.observations + 1
                )
            self._tracks[robot] = track
            self._tracks.move_to_end(robot)
            while len(self._tracks) > self.max_robots:
                self._tracks.popitem(last=False)
            return track.plane

    def prior(self, robot: str, now: float) -> FloorPlane | None:
        """The robot's smoothed plane while it is fresh at time ``now``, else None."""
        _check_robot(robot)
        now = _check_time(now)
        with self._lock:
            track = self._fresh(robot, now)
            return None if track is None else track.plane

    def forget(self, robot: str) -> None:
        """Drop the robot's track (nothing happens when there is none)."""
        with self._lock:
            self._tracks.pop(robot, None)

    def observations(self, robot: str) -> int:
        """How many planes the robot's current track has folded in (0 without a track)."""
        with self._lock:
            track = self._tracks.get(robot)
            return 0 if track is None else track.observations

    # -- under the lock -------------------------------------------------------------------

    def _fresh(self, robot: str, now: float) -> _Track | None:
        """The robot's track, marked most recently used, or None (a stale one is dropped)."""
        track = self._tracks.get(robot)
        if track is None:
            return None
        if now - track.updated > self.max_age_s:
            del self._tracks[robot]
            return None
        self._tracks.move_to_end(robot)
        return track

    def _jumps(self, old: FloorPlane, new: FloorPlane) -> bool:
        return plane_angle_deg(old, new) > self.max_jump_deg or abs(new.d - old.d) > self.max_jump_m

    def _blend(self, old: FloorPlane, new: FloorPlane) -> FloorPlane:
        a = self.smoothing
        normal = [(1 - a) * o + a * n for o, n in zip(old.as_tuple()[:3], new.as_tuple()[:3], strict=True)]
        # normalise here: FloorPlane would divide d by the length too (the jump bound keeps the
        # two normals within a few degrees, so the length is close to 1 but not 1)
        length = math.sqrt(sum(v * v for v in normal))
        return FloorPlane(
            normal[0] / length, normal[1] / length, normal[2] / length, (1 - a) * old.d + a * new.d
        )


def _check_robot(robot: object) -> None:
    if not isinstance(robot, str) or not robot:
        raise ValueError(f"robot must be a non-empty str, got {robot!r}")
    if len(robot) > MAX_ROBOT_ID:
        raise ValueError(f"robot id must have at most {MAX_ROBOT_ID} characters, got {len(robot)}")


def _check_time(now: object) -> float:
    if isinstance(now, bool) or not isinstance(now, (int, float)) or not math.isfinite(now):
        raise ValueError(f"now must be a finite number of seconds, got {now!r}")
    return float(now)
