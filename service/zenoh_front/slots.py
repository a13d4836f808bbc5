"""Latest-frame-wins slots: one pending frame per robot, robots served round robin."""

from __future__ import annotations

import threading
from collections import deque
from enum import Enum
from typing import Any


class Offer(Enum):
    """What :meth:`LatestFrameSlots.offer` did with a frame."""

    QUEUED = "queued"  # the robot's slot was empty
    REPLACED = "replaced"  # an older pending frame of the robot was dropped
    REFUSED = "refused"  # max_robots robots already hold a slot
    CLOSED = "closed"


class LatestFrameSlots:
    """One slot per robot holding its newest unprocessed item; robots served round robin.

    ``offer(robot, item)`` never blocks.  ``take()`` blocks until a robot that is not being
    processed has an item, marks that robot busy and returns ``(robot, item)`` (``None`` once
    closed); the caller must then call ``done(robot)``.  A robot holds a slot while it has an
    item pending or in flight, and at most ``max_robots`` robots hold one.
    """

    def __init__(self, max_robots: int) -> None:
        if max_robots < 1:
            raise ValueError(f"max_robots must be at least 1, got {max_robots}")
        self.max_robots = max_robots
        self._cond = threading.Condition()
        self._pending: dict[str, Any] = {}
        self._busy: set[str] = set()
        self._ready: deque[str] = deque()
        self._closed = False

    def offer(self, robot: str, item: Any) -> Offer:
        with self._cond:
            if self._closed:
                return Offer.CLOSED
            if robot in self._pending:
                self._pending[robot] = item
                return Offer.REPLACED
            if robot not in self._busy and len(self._pending.keys() | self._busy) >= self.max_robots:
                return Offer.REFUSED
            self._pending[robot] = item
            if robot not in self._busy:
                self._ready.append(robot)
                self._cond.notify()
            return Offer.QUEUED

    def take(self, timeout: float | None = None) -> tuple[str, Any] | None:
        """The next ``(robot, item)``; ``None`` when closed (or after ``timeout`` seconds)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._closed or self._ready, timeout):
                return None
            if self._closed:
                return None
            robot = self._ready.popleft()
            self._busy.add(robot)
            return robot, self._pending.pop(robot)

    def done(self, robot: str) -> None:
        with self._cond:
            self._busy.discard(robot)
            if robot in self._pending and not self._closed:
                self._ready.append(robot)
                self._cond.notify()

    def close(self) -> int:
        """Stop handing out items; returns how many pending items were discarded."""
        with self._cond:
            self._closed = True
            discarded = len(self._pending)
            self._pending.clear()
            self._ready.clear()
            self._cond.notify_all()
            return discarded

    def __len__(self) -> int:
        """Robots holding a slot (an item pending or in flight)."""
        with self._cond:
            return len(self._pending.keys() | self._busy)

    @property
    def pending(self) -> int:
        with self._cond:
            return len(self._pending)
