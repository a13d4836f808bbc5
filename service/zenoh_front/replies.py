"""Answering Zenoh queries with an error, and finalising them."""

from __future__ import annotations

import logging

import zenoh

from client import wire
from service.errors import ServiceFault

__all__ = ["JSON", "drop", "error_payload", "reply_err"]

log = logging.getLogger("service.zenoh_front")

JSON = zenoh.Encoding.APPLICATION_JSON


def error_payload(fault: ServiceFault) -> bytes:
    """The error payload ``{"error": {"code", "message"}, "frame_id"}`` of ``fault``, as JSON."""
    return wire.encode_error(fault.code, fault.message, fault.frame_id)


def reply_err(query: zenoh.Query, fault: ServiceFault) -> None:
    """Answer ``query`` with ``reply_err`` and the error payload, then finalise it."""
    try:
        query.reply_err(error_payload(fault), encoding=JSON)
    except Exception:
        log.debug("reply_err failed", exc_info=True)
    finally:
        drop(query)


def drop(query: zenoh.Query) -> None:
    """Finalise a query (the querier waits until every queryable instance is dropped)."""
    try:
        query.drop()
    except Exception:  # already dropped
        pass
