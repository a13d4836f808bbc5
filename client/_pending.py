"""Bookkeeping shared by the senders: bounded pending frames, a bounded result queue, stats."""

from __future__ import annotations

import queue
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from .results import DetectionResult

__all__ = ["PendingFrames", "ResultQueue", "SenderStats"]


@dataclass
class SenderStats:
    """What a sender has done so far (read it for a status line; not thread-exact)."""

    sent: int = 0
    results: int = 0
    errors: int = 0
    expired: int = 0  # frames whose result never came within the pending time-out
    unmatched: int = 0  # results for frames this sender was not waiting for
    results_dropped: int = 0  # results pushed out of a full result queue
    retries: int = 0
    latencies_ms: deque[float] = field(default_factory=lambda: deque(maxlen=200))

    @property
    def latency_ms(self) -> float | None:
        """Median latency of the recent results."""
        values = sorted(self.latencies_ms)
        return values[len(values) // 2] if values else None


class _Entry:
    __slots__ = ("event", "result", "sent")

    def __init__(self, sent: float) -> None:
        self.sent = sent
        self.event = threading.Event()
        self.result: DetectionResult | None = None


class PendingFrames:
    """Frames sent and waiting for their result, by frame id: at most ``limit``, each for at most
    ``ttl_s`` seconds.  Adding past the limit, or an entry older than ``ttl_s``, expires the
    oldest (counted in ``stats.expired``): nothing grows without bound when the service drops
    frames (latest frame wins) or is gone.

    A result that arrives before anyone waits for it (a fast error reply, between ``send`` and
    ``wait_result``) is kept among the last ``limit`` resolved frames, for ``ttl_s`` seconds, so
    that a later :meth:`waiter` still finds it.
    """

    def __init__(self, stats: SenderStats, *, limit: int = 64, ttl_s: float = 10.0) -> None:
        if limit < 1 or not ttl_s > 0:
            raise ValueError(f"pending limit must be >= 1 and ttl > 0, got {limit}, {ttl_s}")
        self.stats, self.limit, self.ttl_s = stats, limit, ttl_s
        self._entries: OrderedDict[str, _Entry] = OrderedDict()
        self._resolved: OrderedDict[str, _Entry] = OrderedDict()
        self._lock = threading.Lock()

    def add(self, frame_id: str) -> None:
        now = time.perf_counter()
        with self._lock:
            self._entries.pop(frame_id, None)  # a resent id replaces its older entry
            self._resolved.pop(frame_id, None)
            self._expire(now)
            while len(self._entries) >= self.limit:
                self._entries.popitem(last=False)
                self.stats.expired += 1
            self._entries[frame_id] = _Entry(now)

    def _expire(self, now: float) -> None:
        while self._entries:
            first = next(iter(self._entries.values()))
            if now - first.sent <= self.ttl_s:
                break
            self._entries.popitem(last=False)
            self.stats.expired += 1
        while self._resolved and (
            len(self._resolved) > self.limit or now - next(iter(self._resolved.values())).sent > self.ttl_s
        ):
            self._resolved.popitem(last=False)

    def resolve(self, frame_id: str, make: Callable[[float | None], DetectionResult]) -> DetectionResult:
        """Match a result to its frame: ``make(latency_ms)`` builds it; waiters are woken."""
        now = time.perf_counter()
        with self._lock:
            entry = self._entries.pop(frame_id, None)
            self._expire(now)
        latency = None if entry is None else (now - entry.sent) * 1000.0
        result = make(latency)
        if entry is None:
            self.stats.unmatched += 1
        else:
            entry.result = result
            entry.event.set()
            self.stats.latencies_ms.append(latency or 0.0)
            with self._lock:
                self._resolved[frame_id] = entry
                self._expire(now)
        return result

    def waiter(self, frame_id: str) -> _Entry | None:
        """The entry of a pending frame, or of one resolved lately (its event already set)."""
        with self._lock:
            self._expire(time.perf_counter())
            entry = self._entries.get(frame_id)
            return self._resolved.get(frame_id) if entry is None else entry

    def __len__(self) -> int:
        with self._lock:
            self._expire(time.perf_counter())
            return len(self._entries)


class ResultQueue:
    """Results for an iterator consumer, newest kept: at most ``maxsize``, the oldest dropped."""

    def __init__(self, stats: SenderStats, maxsize: int = 64) -> None:
        self.stats = stats
        self._queue: queue.Queue[DetectionResult] = queue.Queue(maxsize)

    def put(self, result: DetectionResult) -> None:
        while True:
            try:
                self._queue.put_nowait(result)
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    self.stats.results_dropped += 1
                except queue.Empty:
                    pass

    def get(self, timeout: float | None = None) -> DetectionResult | None:
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def iterate(self, timeout: float | None = None) -> Iterator[DetectionResult]:
        """Results as they arrive; ends after ``timeout`` seconds without one (None: never)."""
        while True:
            result = self.get(timeout)
            if result is None:
                return
            yield result
