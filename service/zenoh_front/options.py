"""What the Zenoh front end reads from the service settings."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from service.settings import Settings

WILDCARD_CHARS = frozenset("*$?#")


@dataclass(frozen=True)
class ZenohOptions:
    """The Zenoh part of :class:`service.settings.Settings`, the one source of its values.

    Built by :meth:`from_settings` (the settings validate every value); there are no defaults
    here: ``ZenohOptions.from_settings(Settings(zenoh_listen=[...], workers=2))`` is how a test
    or a bench asks for other values than the service's defaults.

    ``mode``, ``connect`` and ``listen`` override the json5 ``config_file`` (when given), as
    the ``--mode/--connect/--listen/--config`` flags of zenoh's own tools do; ``None`` or an
    empty list leaves the file's (or zenoh's default) value.  ``config_overrides``, the one
    field that is not a setting, are extra ``insert_json5`` pairs applied last (key path ->
    JSON-serialisable value; tests turn scouting off with them).
    """

    mode: str | None
    connect: tuple[str, ...]
    listen: tuple[str, ...]
    config_file: Path | None
    prefix: str
    workers: int
    query_workers: int
    max_pending_queries: int
    max_robots: int
    max_frame_bytes: int
    max_frame_pixels: int
    floor_tracking: bool
    # who may change targets (service.auth): the token, and whether detection needs it too
    api_token: str | None = field(repr=False)
    token_for_detect: bool
    config_overrides: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_settings(
        cls, settings: Settings | ZenohOptions, *, config_overrides: Mapping[str, Any] | None = None
    ) -> ZenohOptions:
        """The Zenoh part of ``settings`` (options are passed through).

        Frame and query workers both follow ``workers``; the query backlog follows
        ``max_inflight`` (the same admission bound HTTP uses); frames are limited by
        ``max_body_bytes`` and ``max_frame_pixels`` like HTTP bodies.
        """
        if isinstance(settings, ZenohOptions):
            if config_overrides is None:
                return settings
            return replace(settings, config_overrides=dict(config_overrides))
        return cls(
            mode=settings.zenoh_mode,
            connect=tuple(settings.zenoh_connect),
            listen=tuple(settings.zenoh_listen),
            config_file=settings.zenoh_config,
            prefix=settings.key_prefix,
            workers=settings.workers,
            query_workers=settings.workers,
            max_pending_queries=settings.max_inflight,
            max_robots=settings.max_robots,
            max_frame_bytes=settings.max_body_bytes,
            max_frame_pixels=settings.max_frame_pixels,
            floor_tracking=settings.floor_tracking,
            api_token=None if settings.api_token is None else settings.api_token.get_secret_value(),
            token_for_detect=settings.token_for_detect,
            config_overrides=dict(config_overrides or {}),
        )


def loopback_only(conf: Any) -> bool:
    """Whether a session opened with the zenoh ``conf`` can be reached from this machine only: it
    listens on loopback endpoints only (zenoh's default listens on every interface), connects to
    none (a router, even one on loopback, relays whatever reaches it) and multicast scouting is
    off (on by default, it finds peers and routers on the network)."""
    import json

    from service.settings import _endpoint_loopback

    def endpoints(key: str) -> list[str]:
        value = json.loads(conf.get_json(key))
        if isinstance(value, dict):  # one list per mode
            return [str(e) for v in value.values() for e in (v or [])]
        return [str(e) for e in (value or [])]

    listen, connect = endpoints("listen/endpoints"), endpoints("connect/endpoints")
    multicast = json.loads(conf.get_json("scouting/multicast/enabled"))
    return bool(listen) and all(_endpoint_loopback(e) for e in listen) and not connect and multicast is False
