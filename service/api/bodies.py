"""Reading request bodies without letting slow or oversized ones hold the service.

A body is read *before* its request takes a place in the detection pool, under its own bounds
(:class:`BodyReads`):

- at most ``max_reads`` bodies are read at once, and the bytes they have received so far are at
  most ``max_bytes`` in all (memory held by bodies still arriving; a slow client holds only what
  it has sent): past either, ``busy`` (503 + ``Retry-After``);
- a body over ``limit`` is refused from its ``Content-Length`` before a byte is read, or as soon
  as the stream passes it (413 ``payload_too_large``);
- a body must arrive within ``timeout_s`` and, after ``grace_s``, at ``min_rate`` bytes/s on
  average: a client trickling its body is cut off (408 ``request_timeout``).

:class:`CloseUnreadBodies` (ASGI middleware) adds ``Connection: close`` to any answer sent
before the request's body was read to its end (a 413 from ``Content-Length``, a 408, a 415, a
refusal before reading): uvicorn then closes the connection after the answer instead of reading
(and discarding) whatever the client still sends, and does not send ``100 Continue``.
"""

from __future__ import annotations

import asyncio
from typing import Any

from starlette.requests import ClientDisconnect, Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import ErrorCode, ServiceFault

__all__ = ["BodyReads", "CloseUnreadBodies", "too_large"]


def too_large(what: str, size: int | str, limit: int) -> ServiceFault:
    return ServiceFault(
        ErrorCode.PAYLOAD_TOO_LARGE, f"{what} of {size} bytes is more than the limit of {limit} bytes"
    )


def declared_length(request: Request) -> int | None:
    """The request's ``Content-Length``, or None without one; ``bad_request`` if it is not a number."""
    declared = request.headers.get("content-length")
    if declared is None:
        return None
    if not declared.strip().isdigit():
        raise ServiceFault(
            ErrorCode.BAD_REQUEST, f"Content-Length must be a number of bytes, got {declared!r}"
        )
    return int(declared)


class BodyReads:
    """The bodies being read at once: how many, and how many bytes they hold (one event loop)."""

    def __init__(self, max_reads: int, max_bytes: int, *, min_rate: float, grace_s: float) -> None:
        if max_reads < 1 or max_bytes < 1 or min_rate < 0 or grace_s < 0:
            raise ValueError(f"bad body read bounds: {max_reads}, {max_bytes}, {min_rate}, {grace_s}")
        self.max_reads = max_reads
        self.max_bytes = max_bytes
        self.min_rate = float(min_rate)
        self.grace_s = float(grace_s)
        self.reads = 0
        self.held = 0

    async def read(self, request: Request, *, limit: int, timeout_s: float) -> bytes:
        """The whole body of ``request`` (see the module docstring for the refusals)."""
        declared = declared_length(request)
        if declared is not None and declared > limit:
            raise too_large("body", declared, limit)
        if self.reads >= self.max_reads:
            raise ServiceFault(
                ErrorCode.BUSY, f"busy: {self.reads} request bodies being received (limit {self.max_reads})"
            )
        self.reads += 1
        chunks: list[bytes] = []
        total = 0
        loop = asyncio.get_running_loop()
        start = loop.time()
        try:
            async with asyncio.timeout_at(self._deadline(start, 0, timeout_s)) as scope:
                async for chunk in request.stream():
                    total += len(chunk)
                    if total > limit:
                        raise too_large("body", f"more than {limit}", limit)
                    if self.held + len(chunk) > self.max_bytes:
                        raise ServiceFault(
                            ErrorCode.BUSY,
                            f"busy: request bodies being received hold {self.held} bytes "
                            f"(limit {self.max_bytes})",
                        )
                    self.held += len(chunk)
                    chunks.append(chunk)
                    scope.reschedule(self._deadline(start, total, timeout_s))
        except TimeoutError:
            elapsed = loop.time() - start
            if elapsed < timeout_s - 1e-3:
                raise ServiceFault(
                    ErrorCode.REQUEST_TIMEOUT,
                    f"the body arrived too slowly: {total} bytes in {elapsed:.1f} s, less than the "
                    f"minimum of {self.min_rate:.0f} bytes/s",
                ) from None
            raise ServiceFault(
                ErrorCode.REQUEST_TIMEOUT,
                f"the body did not arrive within {timeout_s} s ({total} bytes read)",
            ) from None
        except ClientDisconnect:
            raise ServiceFault(
                ErrorCode.BAD_REQUEST, "the client disconnected before its body ended"
            ) from None
        finally:
            self.reads -= 1
            self.held -= sum(len(c) for c in chunks)
        return b"".join(chunks)

    def _deadline(self, start: float, received: int, timeout_s: float) -> float:
        """Loop time by which more of the body must have arrived: when the average rate since
        ``start`` would fall below ``min_rate`` (not before ``grace_s``), at most ``timeout_s``."""
        allowed = timeout_s
        if self.min_rate > 0:
            allowed = min(timeout_s, max(self.grace_s, received / self.min_rate))
        return start + allowed


class CloseUnreadBodies:
    """ASGI middleware: ``Connection: close`` on an answer that starts before the body ended."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not _has_body(scope):
            await self.app(scope, receive, send)
            return
        ended = False

        async def receive_tracked() -> Message:
            nonlocal ended
            message = await receive()
            if message["type"] == "http.disconnect" or not message.get("more_body", False):
                ended = True
            return message

        async def send_closing(message: Message) -> None:
            if message["type"] == "http.response.start" and not ended:
                headers: list[Any] = [h for h in message.get("headers", []) if h[0].lower() != b"connection"]
                message = {**message, "headers": [*headers, (b"connection", b"close")]}
            await send(message)

        await self.app(scope, receive_tracked, send_closing)


def _has_body(scope: Scope) -> bool:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            return value.strip() not in (b"0", b"")
        if name == b"transfer-encoding":
            return True
    return False
