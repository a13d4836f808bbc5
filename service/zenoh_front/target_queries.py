"""The targets queryable: list, enrol and delete target persons over Zenoh.

``<prefix>/targets`` lists (as ``GET /v1/targets``), ``<prefix>/targets/<name>/enrol`` enrols
from an enrolment payload (``client.enrolment.encode_enrolment``) or, by reference, from a JSON
object (first non-blank byte ``{``) as ``POST /v1/targets`` takes it, and
``<prefix>/targets/<name>/delete`` deletes.  Enrolling and deleting need the API token in the
query's attachment, ``Bearer <token>`` (:mod:`service.auth`).  Replies are JSON; refusals are
``reply_err`` with the error payload and an :class:`~client.errors.ErrorCode`.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from typing import Any

import zenoh

from service.auth import check_token, token_of
from service.errors import ErrorCode, ServiceFault, fault_of
from service.frames import frame_from_wire
from service.targets import (
    DEFAULT_THRESHOLD,
    TargetRegistry,
    decode_enrolment,
    enrolment_to_dict,
    parse_reference_body,
    target_info,
)

from .options import ZenohOptions
from .replies import JSON, reply_err

__all__ = ["TargetQueries", "target_of"]

log = logging.getLogger("service.zenoh_front")


def target_of(prefix: str, key_expr: Any) -> tuple[str, str] | None:
    """``(name, action)`` of ``<prefix>/targets/<name>/<action>``, ``("", "list")`` for
    ``<prefix>/targets``, ``("", "")`` for another key below it, None for any other key."""
    key = str(key_expr)
    head = f"{prefix}/targets"
    if key == head:
        return "", "list"
    if not key.startswith(head + "/"):
        return None
    parts = key[len(head) + 1 :].split("/")
    return (parts[0], parts[1]) if len(parts) == 2 else ("", "")


class TargetQueries:
    """Answers the queries on ``<prefix>/targets/**`` from a :class:`TargetRegistry`.

    ``count_error(robot, code)`` and ``count_answered()`` are the front end's counters.
    """

    def __init__(
        self,
        registry: TargetRegistry | None,
        options: ZenohOptions,
        count_error: Callable[[str, str], None],
        count_answered: Callable[[], None],
    ) -> None:
        self.registry = registry
        self.options = options
        # whether the session can be reached from this machine only (set by the front end once it
        # knows its configuration): without a token, the only case target changes are open
        self.loopback = False
        self._count_error = count_error
        self._count_answered = count_answered

    def answer(self, query: zenoh.Query, name: str, action: str) -> None:
        """Reply to one targets query (the caller finalises it)."""
        try:
            reply = self._reply(query, name, action)
        except Exception as exc:
            fault = fault_of(exc)
            if fault is None:
                raise
            self._count_error("_targets", fault.code)
            log.warning("rejected targets query %s: %s: %s", query.key_expr, fault.code, fault.message)
            reply_err(query, fault)
            return
        query.reply(str(query.key_expr), reply, encoding=JSON)
        self._count_answered()

    def _reply(self, query: zenoh.Query, name: str, action: str) -> bytes:
        opts, registry = self.options, self.registry
        if registry is None or action not in ("list", "enrol", "delete"):
            raise ServiceFault(
                ErrorCode.BAD_REQUEST,
                f"expected {opts.prefix}/targets, {opts.prefix}/targets/<name>/enrol or "
                f".../delete, got {query.key_expr}",
            )
        if action in ("enrol", "delete"):
            check_token(
                opts.api_token,
                token_of(None if query.attachment is None else query.attachment.to_bytes()),
                action=f"{action} of target {name!r} over Zenoh",
                loopback=self.loopback,
            )
        if action == "list":
            listing = [target_info(model, fixed) for model, fixed in registry.profiles()]
            return json.dumps({"targets": listing}).encode()
        if action == "delete":
            registry.delete(name)
            return json.dumps({"deleted": name}).encode()
        payload = query.payload
        if payload is None:
            raise ServiceFault(
                ErrorCode.BAD_REQUEST, "the query carries no payload: send an enrolment payload"
            )
        if len(payload) > opts.max_frame_bytes:
            raise ServiceFault(
                ErrorCode.PAYLOAD_TOO_LARGE,
                f"enrolment of {len(payload)} bytes exceeds the limit of {opts.max_frame_bytes} bytes",
            )

        def decode(data: bytes) -> Any:
            return frame_from_wire(data, max_bytes=opts.max_frame_bytes, max_pixels=opts.max_frame_pixels)

        data = payload.to_bytes()
        command = f"zenoh {opts.prefix}/targets/{name}/enrol"
        if data.lstrip()[:1] == b"{":  # by reference: JSON (the upload starts with b"FCME")
            refs, threshold = parse_reference_body(data)
            result = registry.enrol_references(name, refs, threshold=threshold, command=command)
        else:
            examples, given = decode_enrolment(data, decode)
            result = registry.enrol(
                name,
                examples,
                threshold=DEFAULT_THRESHOLD if given is None else given,
                command=command,
            )
        return json.dumps(enrolment_to_dict(result)).encode()
