"""The service's API token on the client side (``service.auth`` checks it).

Over HTTP it travels as ``Authorization: Bearer <token>``, over Zenoh as the attachment
``Bearer <token>`` of a query or a frame.  Without an explicit token the client reads
``$FCM_PEOPLE_API_TOKEN`` (the variable the service reads its own from).
"""

from __future__ import annotations

import os

__all__ = ["TOKEN_ENV", "attachment", "auth_headers", "default_token"]

TOKEN_ENV = "FCM_PEOPLE_API_TOKEN"


def default_token(token: str | None = None) -> str | None:
    """``token``, else ``$FCM_PEOPLE_API_TOKEN`` when set and not empty, else None."""
    if token is None:
        token = os.environ.get(TOKEN_ENV, "").strip() or None
    return token


def auth_headers(token: str | None = None) -> dict[str, str]:
    """``{"Authorization": "Bearer <token>"}`` for :func:`default_token`, or ``{}``."""
    token = default_token(token)
    return {} if token is None else {"Authorization": f"Bearer {token}"}


def attachment(token: str | None = None) -> bytes | None:
    """The Zenoh attachment ``Bearer <token>`` for :func:`default_token`, or None."""
    token = default_token(token)
    return None if token is None else f"Bearer {token}".encode()
