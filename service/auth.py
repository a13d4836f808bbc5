"""Who may change targets (and, by setting, detect): the API token.

With ``api_token`` set, enrolling and deleting targets need it: over HTTP as
``Authorization: Bearer <token>``, over Zenoh as the query's attachment ``Bearer <token>``
(UTF-8).  With ``token_for_detect`` detection needs it too (HTTP ``/v1/detect``; Zenoh frames
and detect queries, in their attachment).  Listing targets, health, readiness, models and metrics
stay open.  A missing token is ``unauthorized`` (401), a wrong one ``forbidden`` (403).

Without a token, target changes are open only on a front end that is loopback-only (HTTP bound
to 127.0.0.1 / ::1; Zenoh listening on loopback endpoints only, connecting to none and with
multicast scouting off: :func:`service.zenoh_front.options.loopback_only`, read from the
session's own configuration): elsewhere they are refused with ``forbidden``, and the service says
so when it starts (:func:`startup_warnings` for HTTP, the Zenoh front end for Zenoh).
Tokens are compared in constant time (``hmac.compare_digest``).

Browsers: a page of another site must not drive the service through the operator's browser (a
form POST needs no CORS preflight, a WebSocket none at all), so :func:`check_browser_request`
refuses a request whose ``Origin`` is not the service's own ``Host``, and, on a loopback service
without a token, a ``Host`` that is not a loopback name (DNS rebinding).  Programs that send no
``Origin`` (curl, the client library) are not affected.
"""

from __future__ import annotations

import hmac

from service.errors import ErrorCode, ServiceFault
from service.settings import Settings

__all__ = ["BEARER", "check_token", "configured_token", "startup_warnings", "token_of"]

BEARER = "Bearer "


def token_of(value: str | bytes | None) -> str | None:
    """The token of an ``Authorization`` value or a Zenoh attachment ``Bearer <token>``, None
    without one (an empty or other value gives ``""``: presented, and wrong)."""
    if value is None:
        return None
    if isinstance(value, bytes):
        try:
            value = value.decode("utf-8")
        except UnicodeDecodeError:
            return ""
    value = value.strip()
    if not value:
        return None
    if value[: len(BEARER)].lower() != BEARER.lower():
        return ""
    return value[len(BEARER) :].strip()


def check_token(token: str | None, presented: str | None, *, action: str, loopback: bool) -> None:
    """Refuse ``action`` (e.g. ``"POST /v1/targets/red"``) unless ``presented`` is ``token``.

    ``token`` is the configured token (None: none); ``loopback`` says whether the front end
    asked is loopback-only: without a token, it is the only place ``action`` is open.
    Raises :class:`ServiceFault`.
    """
    if token is None:
        if loopback:
            return
        raise ServiceFault(
            ErrorCode.FORBIDDEN,
            f"{action} is refused: the service is reachable from the network and has no API token; "
            "start it with FCM_PEOPLE_API_TOKEN (or --api-token-file) and send the token",
        )
    if presented is None:
        raise ServiceFault(ErrorCode.UNAUTHORIZED, f"{action} needs the API token ('Bearer <token>')")
    if not hmac.compare_digest(presented.encode("utf-8", "surrogatepass"), token.encode("utf-8")):
        raise ServiceFault(ErrorCode.FORBIDDEN, f"{action}: the API token is wrong")


def configured_token(settings: Settings) -> str | None:
    """The settings' API token in clear, or None."""
    return None if settings.api_token is None else settings.api_token.get_secret_value()


def startup_warnings(settings: Settings) -> list[str]:
    """What an operator should know at start-up about who may change targets."""
    if settings.api_token is not None:
        return []
    warnings = []
    if not settings.http_loopback:
        warnings.append(
            f"HTTP listens on {settings.host} without an API token: enrolling and deleting targets "
            "over HTTP is refused; set FCM_PEOPLE_API_TOKEN (or --api-token-file) to allow it"
        )
    return warnings  # Zenoh's is logged by the front end, which knows its session's configuration


_LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1", "[::1]"})


def check_browser_request(host: str | None, origin: str | None, *, loopback_without_token: bool) -> None:
    """Refuse a cross-site browser request (``Origin`` not ``Host``) and, with
    ``loopback_without_token``, a ``Host`` that is not a loopback name; ``forbidden`` either way."""
    from urllib.parse import urlsplit

    host = (host or "").strip().lower()
    if origin is not None and (origin == "null" or urlsplit(origin.strip()).netloc.lower() != host):
        raise ServiceFault(
            ErrorCode.FORBIDDEN,
            f"cross-site request refused: Origin {origin!r} is not this service ({host or 'no Host'})",
        )
    name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
    if loopback_without_token and host and name not in _LOOPBACK_NAMES:
        raise ServiceFault(
            ErrorCode.FORBIDDEN,
            f"Host {host!r} is not a loopback name: without an API token this service only answers "
            "target changes and the live view addressed to localhost / 127.0.0.1 / [::1]",
        )
