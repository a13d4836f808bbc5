"""Decoding enrolment inputs that arrive as bytes: the Zenoh enrolment payload and mask images."""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np

from client.enrolment import ENROL_HEAD, ENROL_MAGIC, ENROL_VERSION
from service.core.frame import Frame
from service.targets.enrolment import MAX_EXAMPLES, EnrolmentError, Example

# The layout and the encoder are the client's (client/enrolment.py), as the wire frame's are in
# client/wire.py: one codec for both sides.


def decode_enrolment(
    data: bytes, frame_from_wire: Callable[[bytes], Frame]
) -> tuple[list[Example], float | None]:
    """Parse :func:`client.enrolment.encode_enrolment` bytes; frames go through
    ``frame_from_wire`` (which enforces the service's limits).  Raises :class:`EnrolmentError`
    (``bad_request``) on malformed bytes and whatever ``frame_from_wire`` raises on a bad frame."""

    def bad(message: str) -> EnrolmentError:
        return EnrolmentError(f"enrolment payload: {message}", code="bad_request")

    if len(data) < ENROL_HEAD.size:
        raise bad(f"{len(data)} bytes is shorter than the {ENROL_HEAD.size}-byte preamble")
    magic, version, _, n_header = ENROL_HEAD.unpack_from(data)
    if magic != ENROL_MAGIC:
        raise bad(f"expected magic {ENROL_MAGIC!r}, got {magic!r}")
    if version != ENROL_VERSION:
        raise bad(f"unsupported version {version}; this build reads {ENROL_VERSION}")
    offset = ENROL_HEAD.size
    try:
        header = json.loads(data[offset : offset + n_header])
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise bad(f"header is not JSON ({exc})") from None
    offset += n_header
    if not isinstance(header, dict) or not isinstance(header.get("examples"), list):
        raise bad('header must be {"examples": [...], "threshold": ...}')
    threshold = header.get("threshold")
    if threshold is not None and not isinstance(threshold, (int, float)):
        raise bad(f"threshold must be a number or null, got {threshold!r}")
    if len(header["examples"]) > MAX_EXAMPLES:
        raise bad(f"{len(header['examples'])} examples is more than the limit of {MAX_EXAMPLES}")
    examples: list[Example] = []
    for i, entry in enumerate(header["examples"]):
        if not isinstance(entry, dict):
            raise bad(f"example {i}: expected an object")
        role, n_frame, n_mask, domain_id = (entry.get(k) for k in ("role", "frame", "mask", "domain_id"))
        if role not in ("positive", "negative"):
            raise bad(f"example {i}: role must be 'positive' or 'negative', got {role!r}")
        if not (isinstance(n_frame, int) and isinstance(n_mask, int) and n_frame > 0 and n_mask >= 0):
            raise bad(f"example {i}: 'frame' and 'mask' must be byte counts")
        if domain_id is not None and (isinstance(domain_id, bool) or not isinstance(domain_id, int)):
            raise bad(f"example {i}: domain_id must be an integer or null")
        if offset + n_frame + n_mask > len(data):
            raise bad(f"example {i}: the payload ends before its {n_frame + n_mask} bytes")
        frame = frame_from_wire(data[offset : offset + n_frame])
        offset += n_frame
        mask = None
        if n_mask:
            if n_mask != frame.depth.size:
                raise bad(f"example {i}: mask of {n_mask} bytes, the frame has {frame.depth.size} pixels")
            mask = np.frombuffer(data, np.uint8, n_mask, offset).reshape(frame.shape)
            offset += n_mask
        examples.append(Example(frame, mask, domain_id, role))
    if offset != len(data):
        raise bad(f"{len(data) - offset} bytes after the last example")
    return examples, None if threshold is None else float(threshold)



def decode_mask(data: bytes, name: str = "mask") -> np.ndarray:
    """A mask image (PNG or TIFF, 8 or 16 bit, grey or colour) -> bool H x W, True where nonzero
    (colour: where any of R, G, B is; an alpha channel is ignored, as the client's reader drops it,
    so an opaque RGBA mask is not the whole image)."""
    import cv2

    from service.core.frame import FrameError

    image = None
    if data:
        try:
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:
            raise FrameError(f"{name}: not a decodable image ({exc})") from None
    if image is None:
        raise FrameError(f"{name}: not a decodable image; expected a PNG (nonzero pixels mark the person)")
    if image.ndim == 3:  # colour: any of B, G, R nonzero; alpha is not part of the drawing
        return np.asarray(image[:, :, :3].any(axis=2))
    return np.asarray(image != 0)

