"""A bounded pool for detections: a fixed number of threads and a fixed number of admitted jobs.

Detection is CPU-bound numpy/OpenCV work, so it runs in worker threads, never on the event loop.
At most ``max_inflight`` jobs are admitted at once (running plus waiting for a thread); a request
arriving when all places are taken is refused at once (:class:`~service.errors.ServiceFault`
``busy``, HTTP 503 with ``Retry-After``) instead of queueing without bound.  A place is taken
*after* the request body is read (:mod:`service.api.bodies` bounds the bodies being received),
so a slow client holds no place; the admitted jobs' memory is ``max_inflight * max_body_bytes``.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from service.errors import ErrorCode, ServiceFault

__all__ = ["DetectionPool"]

T = TypeVar("T")


class DetectionPool:
    """``workers`` threads; at most ``max_inflight`` admitted jobs (used from one event loop)."""

    def __init__(self, workers: int, max_inflight: int) -> None:
        if workers < 1 or max_inflight < workers:
            raise ValueError(f"need 1 <= workers <= max_inflight, got {workers} and {max_inflight}")
        self.workers = workers
        self.max_inflight = max_inflight
        self.inflight = 0
        self._executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fcm-detect")

    def check_free(self) -> None:
        """Refuse with ``busy`` if no place is free now (a place is not taken)."""
        if self.inflight >= self.max_inflight:
            raise ServiceFault(
                ErrorCode.BUSY,
                f"busy: {self.inflight} detections in flight (limit {self.max_inflight}); retry shortly",
            )

    @contextlib.asynccontextmanager
    async def place(self) -> AsyncIterator[None]:
        """Hold one place for the duration of the block; refuse with ``busy`` if none is free."""
        self.check_free()
        self.inflight += 1
        try:
            yield
        finally:
            self.inflight -= 1

    async def run(self, fn: Callable[[], T]) -> T:
        """Run ``fn()`` in a worker thread and wait for it."""
        return await asyncio.get_running_loop().run_in_executor(self._executor, fn)

    def shutdown(self) -> None:
        """Stop the threads after the running jobs; waiting jobs are cancelled."""
        self._executor.shutdown(wait=True, cancel_futures=True)
