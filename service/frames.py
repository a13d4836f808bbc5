"""Frames crossing the service's boundary: wire bytes and uploaded files -> ``Frame``.

Shared by the HTTP and Zenoh front ends, so that both accept and refuse exactly the same input.
Errors are :class:`FrameTooLarge` (answer 413, or count as ``payload_too_large``) and
:class:`~service.core.frame.FrameError` (400, ``bad_frame``), each with a message saying what was
expected and what was found.
"""

from __future__ import annotations

import struct

import numpy as np

from client.wire import MAX_FRAME_ID_BYTES, WireError, WireFrame, WireTooLarge, decode_frame, encode_frame
from service.core.frame import FloorPlane, Frame, FrameError, Intrinsics, parse_floats

__all__ = ["FrameTooLarge", "frame_from_upload", "frame_from_wire", "frame_to_wire", "wire_to_frame"]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class FrameTooLarge(FrameError):
    """The frame, or an image of it, has more pixels (or bytes) than the service accepts."""


def wire_to_frame(wire: WireFrame) -> Frame:
    """The validated ``Frame`` of a decoded wire frame."""
    floor = None
    if wire.floor_plane is not None:
        floor = FloorPlane(*wire.floor_plane)
    elif wire.sensor_pose is not None:
        floor = FloorPlane.from_sensor_pose(*wire.sensor_pose)
    return Frame(
        depth=wire.depth,
        intrinsics=Intrinsics(*wire.intrinsics),
        color=wire.color,
        floor=floor,
        frame_id=wire.frame_id,
        timestamp=wire.timestamp,
    )


def frame_from_wire(data: bytes, *, max_bytes: int, max_pixels: int) -> Frame:
    """Decode wire bytes (:mod:`client.wire`) into a validated ``Frame``.

    Raises
    ------
    FrameTooLarge
        Past ``max_bytes`` or ``max_pixels``.
    FrameError
        For any other malformed frame (``WireError`` messages are kept as they are), with
        ``frame_id`` set once the header decoded.
    """
    try:
        wire = decode_frame(data, max_bytes=max_bytes, max_pixels=max_pixels)
    except WireTooLarge as exc:
        raise FrameTooLarge(str(exc)) from None
    except WireError as exc:
        raise FrameError(str(exc)) from None
    try:
        return wire_to_frame(wire)
    except FrameError as exc:
        exc.frame_id = wire.frame_id  # type: ignore[attr-defined]
        raise


def frame_to_wire(frame: Frame) -> bytes:
    """The wire bytes of ``frame`` (its floor as a plane)."""
    return encode_frame(
        frame.depth,
        intrinsics=frame.intrinsics.as_tuple(),
        color=frame.color,
        floor_plane=None if frame.floor is None else frame.floor.as_tuple(),
        frame_id=frame.frame_id,
        timestamp=frame.timestamp,
    )


def _png_pixels(data: bytes) -> int | None:
    """``W * H`` from a PNG's IHDR without decoding it, None for other formats."""
    if len(data) >= 24 and data[:8] == _PNG_SIGNATURE and data[12:16] == b"IHDR":
        width, height = struct.unpack(">II", data[16:24])
        return int(width) * int(height)
    return None


def _check_pixels(name: str, pixels: int, max_pixels: int, shape: str = "") -> None:
    if pixels > max_pixels:
        raise FrameTooLarge(f"{name}: {shape}{pixels} pixels is more than the limit of {max_pixels}")


def _decode_image(data: bytes, name: str, max_pixels: int, *, depth: bool) -> np.ndarray:
    from service.core.io import decode_color_image, decode_depth_image

    pixels = _png_pixels(data)
    if pixels is not None:
        _check_pixels(name, pixels, max_pixels)
    try:
        image = decode_depth_image(data, name) if depth else decode_color_image(data, name)
    except FrameError as exc:
        if "CV_IO_MAX_IMAGE_PIXELS" in str(exc):  # OpenCV's own limit (set by the service)
            raise FrameTooLarge(f"{name}: image is larger than the limit of {max_pixels} pixels") from None
        raise
    h, w = image.shape[:2]
    _check_pixels(name, h * w, max_pixels, f"{h} x {w} = ")
    return image


def _optional_float(text: str | None, what: str) -> float | None:
    if text is None or str(text).strip() == "":
        return None
    return parse_floats(text, 1, what)[0]


def frame_from_upload(
    depth: bytes,
    color: bytes | None = None,
    *,
    intrinsics: str | None,
    floor_plane: str | None = None,
    sensor_height: str | None = None,
    pitch: str | None = None,
    roll: str | None = None,
    frame_id: str | None = None,
    max_pixels: int,
) -> Frame:
    """A frame from uploaded image bytes and the text fields of a form (as ``fcm-people detect``).

    ``depth`` is a 16-bit PNG or TIFF in millimetres, ``color`` an 8-bit image registered to it,
    ``intrinsics`` ``"fx,fy,cx,cy"``; the floor is ``floor_plane`` ``"a,b,c,d"`` or
    ``sensor_height`` metres (+ ``pitch``, ``roll`` degrees), not both.
    """
    if intrinsics is None or not str(intrinsics).strip():
        raise FrameError("intrinsics: required, as 'fx,fy,cx,cy' in pixels (for example '525,525,320,240')")
    if frame_id is not None and len(frame_id.encode("utf-8", "surrogatepass")) > MAX_FRAME_ID_BYTES:
        raise FrameError(
            f"frame_id: at most {MAX_FRAME_ID_BYTES} bytes of UTF-8 (as in the wire format), "
            f"got {len(frame_id.encode('utf-8', 'surrogatepass'))}"
        )
    camera = Intrinsics.parse(intrinsics)
    height = _optional_float(sensor_height, "sensor_height (metres)")
    pitch_deg = _optional_float(pitch, "pitch (degrees)")
    roll_deg = _optional_float(roll, "roll (degrees)")
    has_plane = floor_plane is not None and str(floor_plane).strip() != ""
    if has_plane and height is not None:
        raise FrameError("give the floor either as floor_plane or as sensor_height (+ pitch, roll), not both")
    floor = None
    if has_plane:
        floor = FloorPlane.parse(str(floor_plane))
    elif height is not None:
        floor = FloorPlane.from_sensor_pose(height, pitch_deg or 0.0, roll_deg or 0.0)
    elif pitch_deg is not None or roll_deg is not None:
        raise FrameError("pitch and roll need sensor_height")
    depth_image = _decode_image(depth, "depth", max_pixels, depth=True)
    color_image = None if color is None else _decode_image(color, "color", max_pixels, depth=False)
    if color_image is not None and color_image.shape[:2] != depth_image.shape:
        raise FrameError(
            "color: must be registered to depth with the same size, got depth "
            f"{depth_image.shape} (H, W) and color {color_image.shape[:2]} (H, W)"
        )
    return Frame(
        depth=depth_image,
        intrinsics=camera,
        color=color_image,
        floor=floor,
        frame_id=frame_id or "",
    )
