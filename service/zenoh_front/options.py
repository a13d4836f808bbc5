"""What the Zenoh front end reads from the service settings."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from client import wire

WILDCARD_CHARS = frozenset("*$?#")


@dataclass(frozen=True)
class ZenohOptions:
    """What the front end reads from the service settings.

    ``mode``, ``connect`` and ``listen`` override the json5 ``config_file`` (when given), as
    the ``--mode/--connect/--listen/--config`` flags of zenoh's own tools do; ``None`` or an
    empty list leaves the file's (or zenoh's default) value.  ``config_overrides`` are extra
    ``insert_json5`` pairs applied last (key path -> JSON-serialisable value).
    """

    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    config_overrides: Mapping[str, Any] = field(default_factory=dict)
    prefix: str = "fcm"
    workers: int = 1  # as Settings.workers: a second detection thread adds CPU, not frames/s
    query_workers: int = 1
    max_pending_queries: int = 4
    max_robots: int = 32
    max_frame_bytes: int = wire.DEFAULT_MAX_BYTES
    max_frame_pixels: int = wire.DEFAULT_MAX_PIXELS
    floor_tracking: bool = True  # as Settings.floor_tracking
    # who may change targets (service.auth): the token, whether detection needs it too, and
    # whether the session is loopback-only (without a token, the only case target changes are open)
    api_token: str | None = field(default=None, repr=False)
    token_for_detect: bool = False
    loopback: bool = True

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode must be peer, client or router, got {self.mode!r}")
        prefix = self.prefix
        if (
            not prefix
            or prefix.startswith("/")
            or prefix.endswith("/")
            or "//" in prefix
            or WILDCARD_CHARS & set(prefix)
        ):
            raise ValueError(
                f"robot key prefix must be one or more key chunks without wildcards, "
                f"such as 'fcm' or 'site1/fcm', got {prefix!r}"
            )
        for name in (
            "workers",
            "query_workers",
            "max_pending_queries",
            "max_robots",
            "max_frame_bytes",
            "max_frame_pixels",
        ):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")

    @classmethod
    def from_settings(cls, settings: Any) -> ZenohOptions:
        """Read the service settings (``service.settings.Settings``), or pass options through."""
        if isinstance(settings, ZenohOptions):
            return settings
        return _options_from_settings(settings)


def _options_from_settings(settings: Any) -> ZenohOptions:
    """The Zenoh part of ``service.settings.Settings``.

    Frame and query workers both follow ``workers``; the query backlog follows
    ``max_inflight`` (the same admission bound HTTP uses); frames are limited by
    ``max_body_bytes`` and ``max_frame_pixels`` like HTTP bodies.
    """
    return ZenohOptions(
        mode=settings.zenoh_mode,
        connect=tuple(settings.zenoh_connect),
        listen=tuple(settings.zenoh_listen),
        config_file=None if settings.zenoh_config is None else Path(settings.zenoh_config),
        prefix=settings.key_prefix,
        workers=settings.workers,
        query_workers=settings.workers,
        max_pending_queries=settings.max_inflight,
        max_frame_bytes=settings.max_body_bytes,
        max_frame_pixels=settings.max_frame_pixels,
        floor_tracking=settings.floor_tracking,
        api_token=None if settings.api_token is None else settings.api_token.get_secret_value(),
        token_for_detect=settings.token_for_detect,
        loopback=settings.zenoh_loopback,
    )
