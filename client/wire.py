"""The binary wire format shared by the client and the service: one RGB-D frame, no pickle.

A frame is a fixed little-endian header, the UTF-8 frame id, zero padding to a multiple of 8
bytes, then the raw arrays: depth ``uint16`` (H, W) row-major, then, when present, colour
``uint8`` (H, W, 3) RGB row-major.  Nothing else follows.

====== ===== =========== ===========================================================
offset bytes type        field
====== ===== =========== ===========================================================
0      4     bytes       magic ``b"FCMP"``
4      2     uint16      format version (:data:`VERSION`, currently 1)
6      2     uint16      header length ``L``: offset of the depth array; a multiple of 8
8      4     uint32      H, rows (>= 1)
12     4     uint32      W, columns (>= 1)
16     1     uint8       depth dtype: 1 = ``uint16`` little-endian millimetres, 0 = no reading
17     1     uint8       colour: 0 = none, 1 = ``uint8`` RGB registered to the depth image
18     1     uint8       floor kind: 0 = none, 1 = plane, 2 = sensor pose
19     1     uint8       flags, reserved: must be 0
20     32    4 x float64 intrinsics fx, fy, cx, cy (pixels; finite, fx > 0, fy > 0)
52     32    4 x float64 floor: plane ``a, b, c, d`` (metres, camera frame) or sensor pose
                         ``height_m, pitch_deg, roll_deg, 0``; zeros when there is no floor
84     8     float64     timestamp, seconds (NaN = none)
92     2     uint16      frame id length ``n`` in bytes (<= :data:`MAX_FRAME_ID_BYTES`)
94     n     bytes       frame id, UTF-8
94+n   pad   bytes       zeros up to ``L = ceil((94 + n) / 8) * 8``
L      2HW   uint16      depth
L+2HW  3HW   uint8       colour, only when the colour byte is 1
====== ===== =========== ===========================================================

The total length is exactly ``L + 2HW (+ 3HW)``.  :func:`decode_frame` checks every field and
raises :class:`WireError` (a ``ValueError``; :class:`WireTooLarge` past the limits) naming the
field, what was expected and what was found, for truncated, oversized (``max_bytes``,
``max_pixels``) or inconsistent input.  It
returns plain arrays and numbers (:class:`WireFrame`); the service turns them into its own
``Frame`` type, which validates the rest (for instance the floor plane's geometry).

Results travel as UTF-8 JSON objects (:func:`encode_result` / :func:`decode_result`): the
detector's ``{"frame_id", "domains": [...], "timings": {...}}``, or an error
``{"error": {"code": ..., "message": ...}, "frame_id": ...}`` (:func:`error_payload`).

This module imports numpy only, so that robots can use it without the service's dependencies.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_MAX_BYTES",
    "DEFAULT_MAX_PIXELS",
    "MAGIC",
    "MAX_FRAME_ID_BYTES",
    "VERSION",
    "WireError",
    "WireFrame",
    "WireTooLarge",
    "decode_frame",
    "decode_result",
    "encode_error",
    "encode_frame",
    "encode_result",
    "error_payload",
    "frame_bytes_bound",
    "is_error",
]

MAGIC = b"FCMP"
VERSION = 1
MAX_FRAME_ID_BYTES = 1024
DEFAULT_MAX_PIXELS = 4096 * 4096
DEFAULT_MAX_BYTES = 16 * 1024 * 1024

_FIXED = struct.Struct("<4sHHIIBBBB4d4ddH")
assert _FIXED.size == 94


def frame_bytes_bound(max_pixels: int) -> int:
    """The size of the largest wire frame of at most ``max_pixels`` pixels: header with the
    longest frame id and its padding, 16-bit depth and 8-bit RGB colour."""
    return _padded(_FIXED.size + MAX_FRAME_ID_BYTES) + 5 * int(max_pixels)


_DEPTH_UINT16 = 1
_COLOR_NONE, _COLOR_RGB8 = 0, 1
_FLOOR_NONE, _FLOOR_PLANE, _FLOOR_POSE = 0, 1, 2
_FLOOR_NAMES = {_FLOOR_NONE: "none", _FLOOR_PLANE: "plane", _FLOOR_POSE: "sensor pose"}


class WireError(ValueError):
    """Bytes that are not a valid wire frame or result, or arguments that cannot be encoded."""


class WireTooLarge(WireError):
    """A well-formed start of a frame that exceeds ``max_bytes`` or ``max_pixels``."""


@dataclass(frozen=True, eq=False)
class WireFrame:
    """A decoded frame: plain arrays and numbers, no validation beyond the wire format's.

    ``depth`` is ``uint16`` (H, W) millimetres; ``color`` ``uint8`` (H, W, 3) RGB or None;
    ``intrinsics`` is ``(fx, fy, cx, cy)``; at most one of ``floor_plane`` ``(a, b, c, d)`` and
    ``sensor_pose`` ``(height_m, pitch_deg, roll_deg)`` is set.  The arrays are read-only views of
    the decoded bytes.
    """

    depth: np.ndarray
    intrinsics: tuple[float, float, float, float]
    color: np.ndarray | None = None
    floor_plane: tuple[float, float, float, float] | None = None
    sensor_pose: tuple[float, float, float] | None = None
    frame_id: str = ""
    timestamp: float | None = None

    def encode(self) -> bytes:
        """The wire bytes of this frame (see :func:`encode_frame`)."""
        return encode_frame(
            self.depth,
            intrinsics=self.intrinsics,
            color=self.color,
            floor_plane=self.floor_plane,
            sensor_pose=self.sensor_pose,
            frame_id=self.frame_id,
            timestamp=self.timestamp,
        )


def _finite(values: Any, count: int, what: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise WireError(f"{what}: expected {count} numbers, got {values!r}") from None
    if len(out) != count:
        raise WireError(f"{what}: expected {count} numbers, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise WireError(f"{what}: values must be finite, got {out}")
    return out


def _padded(length: int) -> int:
    return (length + 7) // 8 * 8


def encode_frame(
    depth: np.ndarray,
    *,
    intrinsics: Any,
    color: np.ndarray | None = None,
    floor_plane: Any = None,
    sensor_pose: Any = None,
    frame_id: str = "",
    timestamp: float | None = None,
) -> bytes:
    """Encode one frame.

    Parameters
    ----------
    depth : ndarray of uint16, shape (H, W)
        Depth in millimetres, 0 = no reading.
    intrinsics : sequence of 4 floats, or an object with ``as_tuple()``
        ``fx, fy, cx, cy`` in pixels.
    color : ndarray of uint8, shape (H, W, 3), optional
        RGB registered to the depth image.
    floor_plane : sequence of 4 floats, or an object with ``as_tuple()``, optional
        ``a, b, c, d`` of the floor plane in the camera frame (metres).
    sensor_pose : sequence of 3 floats, optional
        ``height_m, pitch_deg, roll_deg`` of the camera above the floor (instead of a plane).
    frame_id : str, optional
        At most :data:`MAX_FRAME_ID_BYTES` bytes of UTF-8.
    timestamp : float, optional
        Seconds (any epoch the sender chooses); None is sent as NaN.

    Returns
    -------
    bytes

    Raises
    ------
    WireError
        If an argument has the wrong shape, dtype or value.
    """
    # One copy of the pixels: bytes.join reads the C-contiguous little-endian arrays through the
    # buffer protocol (a ``tobytes()`` per array first would copy every pixel twice).
    parts = _frame_parts(
        depth,
        intrinsics=intrinsics,
        color=color,
        floor_plane=floor_plane,
        sensor_pose=sensor_pose,
        frame_id=frame_id,
        timestamp=timestamp,
    )
    return b"".join(parts)  # type: ignore[arg-type]  # ndarrays are buffers (typeshed: 3.12+)


def _frame_parts(
    depth: np.ndarray,
    *,
    intrinsics: Any,
    color: np.ndarray | None = None,
    floor_plane: Any = None,
    sensor_pose: Any = None,
    frame_id: str = "",
    timestamp: float | None = None,
) -> list[bytes | np.ndarray]:
    """The frame of :func:`encode_frame` as buffers, without joining them.

    ``[header, depth]`` or ``[header, depth, colour]``: the header (frame id and padding
    included) as bytes, then C-contiguous little-endian arrays, which are the caller's arrays
    themselves when they already are so (no copy).  Their concatenation is exactly
    :func:`encode_frame`'s bytes; for scatter/gather senders (``socket.sendmsg``) that need no
    joined copy.  Same arguments and errors as :func:`encode_frame`.
    """
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or depth.dtype != np.uint16:
        found = f"{depth.dtype} {depth.shape}" if isinstance(depth, np.ndarray) else type(depth).__name__
        raise WireError(f"depth: expected a uint16 array of shape (H, W), got {found}")
    h, w = depth.shape
    if h < 1 or w < 1:
        raise WireError(f"depth: expected at least one pixel, got shape {depth.shape}")
    if color is not None:
        if not isinstance(color, np.ndarray) or color.shape != (h, w, 3) or color.dtype != np.uint8:
            found = f"{color.dtype} {color.shape}" if isinstance(color, np.ndarray) else type(color).__name__
            raise WireError(f"color: expected a uint8 array of shape {(h, w, 3)}, got {found}")
    if hasattr(intrinsics, "as_tuple"):
        intrinsics = intrinsics.as_tuple()
    fx, fy, cx, cy = _finite(intrinsics, 4, "intrinsics (fx, fy, cx, cy)")
    if fx <= 0 or fy <= 0:
        raise WireError(f"intrinsics: fx and fy must be positive, got fx={fx}, fy={fy}")
    if floor_plane is not None and sensor_pose is not None:
        raise WireError("give the floor either as floor_plane or as sensor_pose, not both")
    if floor_plane is not None:
        if hasattr(floor_plane, "as_tuple"):
            floor_plane = floor_plane.as_tuple()
        kind, floor = _FLOOR_PLANE, _finite(floor_plane, 4, "floor_plane (a, b, c, d)")
    elif sensor_pose is not None:
        kind, floor = _FLOOR_POSE, (*_finite(sensor_pose, 3, "sensor_pose (height_m, pitch, roll)"), 0.0)
    else:
        kind, floor = _FLOOR_NONE, (0.0, 0.0, 0.0, 0.0)
    if timestamp is not None and not math.isfinite(float(timestamp)):
        raise WireError(f"timestamp must be finite or None, got {timestamp!r}")
    if not isinstance(frame_id, str):
        raise WireError(f"frame_id must be a str, got {type(frame_id).__name__}")
    fid = frame_id.encode("utf-8")
    if len(fid) > MAX_FRAME_ID_BYTES:
        raise WireError(f"frame_id: at most {MAX_FRAME_ID_BYTES} bytes of UTF-8, got {len(fid)}")
    header_length = _padded(_FIXED.size + len(fid))
    header = _FIXED.pack(
        MAGIC,
        VERSION,
        header_length,
        h,
        w,
        _DEPTH_UINT16,
        _COLOR_NONE if color is None else _COLOR_RGB8,
        kind,
        0,
        fx,
        fy,
        cx,
        cy,
        *floor,
        math.nan if timestamp is None else float(timestamp),
        len(fid),
    )
    parts: list[bytes | np.ndarray] = [b"".join((header, fid, bytes(header_length - _FIXED.size - len(fid))))]
    parts.append(np.ascontiguousarray(depth, dtype="<u2"))
    if color is not None:
        parts.append(np.ascontiguousarray(color))
    return parts


def decode_frame(
    data: bytes | bytearray | memoryview,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_pixels: int = DEFAULT_MAX_PIXELS,
) -> WireFrame:
    """Decode and check one wire frame (layout in the module docstring).

    Parameters
    ----------
    data : bytes-like
        The whole message.
    max_bytes : int, optional
        Longest message accepted.
    max_pixels : int, optional
        Largest ``H * W`` accepted.

    Returns
    -------
    WireFrame
        Its arrays are read-only views of ``data``.

    Raises
    ------
    WireError
        Naming the first field that is wrong: magic, version, header length, shape, dtype codes,
        flags, intrinsics, floor, timestamp, frame id, padding, or the total length.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError(f"wire frame: expected bytes, got {type(data).__name__}")
    buf = memoryview(data).cast("B")
    size = buf.nbytes
    if size > max_bytes:
        raise WireTooLarge(f"wire frame: {size} bytes is more than the limit of {max_bytes} bytes")
    if size < len(MAGIC):
        raise WireError(f"wire frame: truncated, {size} bytes (no header)")
    if bytes(buf[:4]) != MAGIC:
        raise WireError(
            f"wire frame: bad magic {bytes(buf[:4])!r}, expected {MAGIC!r} (not an fcm-people frame)"
        )
    if size < _FIXED.size:
        raise WireError(f"wire frame: truncated header, {size} bytes of at least {_FIXED.size}")
    (_, version, header_length, h, w, depth_code, color_code, floor_kind, flags, *numbers, fid_len) = (
        _FIXED.unpack_from(buf)
    )
    if version != VERSION:
        raise WireError(f"wire frame: unknown version {version}; this build reads version {VERSION}")
    if fid_len > MAX_FRAME_ID_BYTES:
        raise WireError(f"frame id: {fid_len} bytes is more than the limit of {MAX_FRAME_ID_BYTES}")
    if header_length != _padded(_FIXED.size + fid_len):
        raise WireError(
            f"wire frame: header length {header_length} does not match a {fid_len}-byte frame id "
            f"(expected {_padded(_FIXED.size + fid_len)})"
        )
    if h < 1 or w < 1:
        raise WireError(f"wire frame: shape must be at least 1 x 1, got H={h}, W={w}")
    if h * w > max_pixels:
        raise WireTooLarge(f"wire frame: {h} x {w} = {h * w} pixels is more than the limit of {max_pixels}")
    if depth_code != _DEPTH_UINT16:
        raise WireError(
            f"wire frame: unknown depth dtype code {depth_code}, expected {_DEPTH_UINT16} (uint16)"
        )
    if color_code not in (_COLOR_NONE, _COLOR_RGB8):
        raise WireError(f"wire frame: unknown colour code {color_code}, expected 0 (none) or 1 (uint8 RGB)")
    if floor_kind not in _FLOOR_NAMES:
        raise WireError(
            f"wire frame: unknown floor kind {floor_kind}, expected 0 (none), 1 (plane), 2 (pose)"
        )
    if flags != 0:
        raise WireError(f"wire frame: reserved flags byte is {flags}, expected 0")
    intrinsics = tuple(numbers[:4])
    floor = tuple(numbers[4:8])
    timestamp = numbers[8]
    if not all(math.isfinite(v) for v in intrinsics):
        raise WireError(f"wire frame: intrinsics must be finite, got {intrinsics}")
    if intrinsics[0] <= 0 or intrinsics[1] <= 0:
        raise WireError(f"wire frame: fx and fy must be positive, got fx={intrinsics[0]}, fy={intrinsics[1]}")
    used = {_FLOOR_NONE: 0, _FLOOR_PLANE: 4, _FLOOR_POSE: 3}[floor_kind]
    if not all(math.isfinite(v) for v in floor[:used]):
        raise WireError(
            f"wire frame: floor {_FLOOR_NAMES[floor_kind]} values must be finite, got {floor[:used]}"
        )
    if math.isinf(timestamp):
        raise WireError(f"wire frame: timestamp must be finite or NaN (none), got {timestamp}")
    depth_bytes = 2 * h * w
    color_bytes = 3 * h * w if color_code == _COLOR_RGB8 else 0
    expected = header_length + depth_bytes + color_bytes
    if size != expected:
        colour = " + colour" if color_bytes else ""
        problem = "truncated" if size < expected else "trailing bytes"
        raise WireError(f"wire frame: {problem}: {h} x {w} depth{colour} needs {expected} bytes, got {size}")
    if any(buf[_FIXED.size + fid_len : header_length]):
        raise WireError("wire frame: header padding must be zero bytes")
    try:
        frame_id = bytes(buf[_FIXED.size : _FIXED.size + fid_len]).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WireError(f"frame id: not valid UTF-8 ({exc.reason} at byte {exc.start})") from None
    depth = np.frombuffer(buf, dtype="<u2", count=h * w, offset=header_length).reshape(h, w)
    color = None
    if color_bytes:
        offset = header_length + depth_bytes
        color = np.frombuffer(buf, dtype=np.uint8, count=color_bytes, offset=offset).reshape(h, w, 3)
    return WireFrame(
        depth=depth.astype(np.uint16, copy=False),
        intrinsics=(intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]),
        color=color,
        floor_plane=(floor[0], floor[1], floor[2], floor[3]) if floor_kind == _FLOOR_PLANE else None,
        sensor_pose=(floor[0], floor[1], floor[2]) if floor_kind == _FLOOR_POSE else None,
        frame_id=frame_id,
        timestamp=None if math.isnan(timestamp) else timestamp,
    )


# ------------------------------------------------------------------------------------------
# results
# ------------------------------------------------------------------------------------------


def encode_result(result: dict[str, Any]) -> bytes:
    """A result (or error) object as compact UTF-8 JSON; NaN and infinity are refused."""
    if not isinstance(result, dict):
        raise WireError(f"result: expected a dict, got {type(result).__name__}")
    try:
        return json.dumps(result, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")
    except (TypeError, ValueError) as exc:
        raise WireError(f"result: not JSON-serialisable ({exc})") from None


def decode_result(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Parse a result or error message; see :func:`is_error` to tell them apart."""
    try:
        value = json.loads(bytes(data).decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise WireError(f"result: not UTF-8 ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise WireError(f"result: not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise WireError(f"result: expected a JSON object, got {type(value).__name__}")
    return value


def error_payload(code: str, message: str, frame_id: str | None = None) -> dict[str, Any]:
    """``{"error": {"code": code, "message": message}, "frame_id": frame_id}``."""
    return {"error": {"code": str(code), "message": str(message)}, "frame_id": frame_id}


def encode_error(code: str, message: str, frame_id: str | None = None) -> bytes:
    """:func:`error_payload` as UTF-8 JSON."""
    return encode_result(error_payload(code, message, frame_id))


def is_error(result: dict[str, Any]) -> bool:
    """True for an error payload, False for a detection result."""
    return isinstance(result.get("error"), dict)
