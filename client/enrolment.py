"""Enrolling target persons: the upload payload shared with the service, and the client's examples.

An enrolment teaches the service one person's clothes (README, "Searching for a person").  The
senders take examples in one form (:meth:`client.http.HttpClient.enrol`,
:meth:`client.zenoh_sender.ZenohSender.enrol`):

- an **example** is ``(frame, mask)`` with ``frame`` a :class:`~client.capture.base.CapturedFrame`
  with colour and ``mask`` an H x W array registered to its depth (nonzero pixels mark the
  person; a rough box is enough), or ``(frame, domain_id)`` with the person's domain id in that
  frame's detection result;
- a **reference** is ``(robot, frame_id, domain_id)``: a domain of a frame the service detected
  recently (robot ``"http"`` for ``/v1/detect`` calls), sent as the JSON of
  :func:`reference_body`; nothing is uploaded.

The upload payload (Zenoh ``<prefix>/targets/<name>/enrol``; ``service.targets.decode_enrolment``
reads it), little-endian:

====== ===== ======= ============================================================================
offset bytes type    field
====== ===== ======= ============================================================================
0      4     bytes   magic ``b"FCME"`` (:data:`ENROL_MAGIC`)
4      2     uint16  version (:data:`ENROL_VERSION`, 1)
6      2     uint16  reserved, 0
8      4     uint32  header length ``n``
12     n     UTF-8   JSON ``{"threshold": t | null, "examples": [{"role", "frame", "mask",
                     "domain_id"}]}``: role ``positive``/``negative``, byte counts of the frame
                     and of the mask (0 without one), the domain id or null
12+n   ...   bytes   per example, in order: its wire frame (:mod:`client.wire`), then its mask as
                     ``uint8`` 0/1, H x W row-major (absent with a domain id)
====== ===== ======= ============================================================================
"""

from __future__ import annotations

import json
import operator
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .capture.base import CapturedFrame

__all__ = [
    "ENROL_HEAD",
    "ENROL_MAGIC",
    "ENROL_VERSION",
    "EnrolExample",
    "Example",
    "Reference",
    "check_target_name",
    "encode_enrolment",
    "enrol_examples",
    "reference_body",
]

ENROL_MAGIC = b"FCME"
ENROL_VERSION = 1
ENROL_HEAD = struct.Struct("<4sHHI")  # magic, version, reserved (0), header length

Role = Literal["positive", "negative"]
Example = tuple[CapturedFrame, np.ndarray | int]  # (frame, mask or domain id)
Reference = tuple[str, str, int]  # (robot, frame_id, domain_id)

_NOT_IN_A_NAME = frozenset("*$?#/")


def encode_enrolment(
    examples: Sequence[tuple[bytes, np.ndarray | None, int | None, Role]],
    *,
    threshold: float | None = None,
) -> bytes:
    """The enrolment payload (layout in the module docstring).

    ``examples`` are ``(wire_frame_bytes, mask, domain_id, role)`` with ``mask`` an H x W array
    (nonzero = the person; sent as uint8 0/1, row-major) or None when ``domain_id`` is given.
    """
    entries: list[dict[str, Any]] = []
    blobs: list[bytes] = []
    for frame_bytes, mask, domain_id, role in examples:
        mask_bytes = b"" if mask is None else (np.asarray(mask) != 0).astype(np.uint8).tobytes()
        entries.append(
            {"role": role, "frame": len(frame_bytes), "mask": len(mask_bytes), "domain_id": domain_id}
        )
        blobs += [frame_bytes, mask_bytes]
    header = json.dumps({"threshold": threshold, "examples": entries}).encode()
    return ENROL_HEAD.pack(ENROL_MAGIC, ENROL_VERSION, 0, len(header)) + header + b"".join(blobs)


@dataclass(frozen=True, eq=False)
class EnrolExample:
    """One example as the senders encode it: a mask (bool H x W) or a domain id, and its role."""

    frame: CapturedFrame
    mask: np.ndarray | None
    domain_id: int | None
    role: Role


def check_target_name(name: str) -> str:
    """``name`` if it can be sent (one key chunk / path segment); the service checks the rest.

    Raises ``ValueError`` for a non-string, an empty name, ``/`` or a Zenoh wildcard: sent as
    they are they would address other keys or routes than the target's.
    """
    if not isinstance(name, str) or not name or _NOT_IN_A_NAME & set(name):
        raise ValueError(f"target name must be a non-empty string without '/' or wildcards, got {name!r}")
    return name


def _domain_id(value: Any, what: str) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{what}: a domain id must be an integer, got {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{what}: a domain id must be an integer, got {value!r}") from None


def enrol_examples(examples: Sequence[Example], negatives: Sequence[Example] = ()) -> list[EnrolExample]:
    """The positives then the negatives, checked for what the client itself must know.

    Raises ``ValueError`` when there is no positive example, an entry is not ``(CapturedFrame,
    mask or domain id)``, or a mask is not two-dimensional.  Whether the example is usable
    (colour, mask size and overlap, the domain existing) is the service's to say.
    """
    if not examples:
        raise ValueError("give at least one example: (frame, mask) or (frame, domain_id)")
    out: list[EnrolExample] = []
    roles: tuple[tuple[Role, Sequence[Example]], ...] = (("positive", examples), ("negative", negatives))
    for role, entries in roles:
        for i, entry in enumerate(entries):
            what = f"{role} example {i}"
            try:
                frame, chosen = entry
            except (TypeError, ValueError):
                raise ValueError(
                    f"{what}: expected (frame, mask) or (frame, domain_id), got {entry!r}"
                ) from None
            if not isinstance(frame, CapturedFrame):
                raise ValueError(f"{what}: expected a CapturedFrame, got {type(frame).__name__}")
            if isinstance(chosen, (int, np.integer)) and not isinstance(chosen, (bool, np.bool_)):
                out.append(EnrolExample(frame, None, int(chosen), role))
                continue
            mask = np.asarray(chosen)
            if mask.ndim != 2:
                raise ValueError(
                    f"{what}: expected a mask of shape (H, W) (nonzero = the person) or a domain id, "
                    f"got {mask.dtype} {mask.shape}"
                )
            out.append(EnrolExample(frame, mask != 0, None, role))
    return out


def reference_body(
    examples: Sequence[Reference], negatives: Sequence[Reference] = (), threshold: float | None = None
) -> dict[str, Any]:
    """The JSON of an enrolment by reference: ``{"examples": [{"robot", "frame_id", "domain_id"}],
    "negatives": [...], "threshold": t}`` (the last two only when given).

    Raises ``ValueError`` when there is no example or an entry is not a 3-sequence with an
    integer domain id; robots and frame ids are the service's to check.
    """
    if not examples:
        raise ValueError("give at least one reference (robot, frame_id, domain_id)")

    def refs(entries: Sequence[Reference], key: str) -> list[dict[str, Any]]:
        out = []
        for i, entry in enumerate(entries):
            what = f"{key}[{i}]"
            try:
                robot, frame_id, domain_id = entry
            except (TypeError, ValueError):
                raise ValueError(f"{what}: expected (robot, frame_id, domain_id), got {entry!r}") from None
            out.append({"robot": robot, "frame_id": frame_id, "domain_id": _domain_id(domain_id, what)})
        return out

    body: dict[str, Any] = {"examples": refs(examples, "examples")}
    if negatives:
        body["negatives"] = refs(negatives, "negatives")
    if threshold is not None:
        body["threshold"] = float(threshold)
    return body
