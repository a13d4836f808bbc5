"""PNG files with numpy and zlib only: 16-bit depth and 8-bit RGB, exactly.

The recorder writes, and the replay source reads, PNGs without OpenCV or Pillow so that a
robot can record and replay sessions with the client's own dependencies.

:func:`write_png` writes one IDAT with every row filtered "Up" (type 2), which compresses depth
well and decodes with one vectorised cumulative sum.  :func:`read_png` reads any non-interlaced
PNG of 8 or 16 bits per sample in gray, gray + alpha, RGB or RGBA (alpha is dropped), and 8-bit
palette images; filters None, Sub and Up are vectorised, Average and Paeth (what most other
writers use) take a Python loop over the pixels of their rows (about a second per VGA image).
Interlaced images, and bit depths below 8, are refused with :class:`PngError`.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

__all__ = ["PngError", "decode_png", "encode_png", "read_png", "write_png"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


class PngError(ValueError):
    """Not a PNG this module reads (the message says why)."""


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def encode_png(image: np.ndarray, *, level: int = 1) -> bytes:
    """PNG bytes of a ``uint16`` (H, W) gray, ``uint8`` (H, W) gray or ``uint8`` (H, W, 3) RGB image."""
    if image.ndim == 2 and image.dtype in (np.uint8, np.uint16):
        color_type = 0
    elif image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8:
        color_type = 2
    else:
        raise PngError(
            f"PNG: expected uint16/uint8 (H, W) or uint8 (H, W, 3), got {image.dtype} {image.shape}"
        )
    h, w = image.shape[:2]
    depth = 8 * image.dtype.itemsize
    big = np.ascontiguousarray(image, dtype=image.dtype.newbyteorder(">"))
    rows = big.view(np.uint8).reshape(h, -1)
    filtered = np.empty((h, rows.shape[1] + 1), dtype=np.uint8)
    filtered[:, 0] = 2  # Up
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])  # uint8 arithmetic wraps mod 256
    header = struct.pack(">IIBBBBB", w, h, depth, color_type, 0, 0, 0)
    return b"".join(
        [
            _SIGNATURE,
            _chunk(b"IHDR", header),
            _chunk(b"IDAT", zlib.compress(filtered.tobytes(), level)),
            _chunk(b"IEND", b""),
        ]
    )


def write_png(path: str | os.PathLike[str], image: np.ndarray, *, level: int = 1) -> None:
    """Write :func:`encode_png` bytes to ``path``."""
    Path(path).write_bytes(encode_png(image, level=level))


def _unfilter(raw: np.ndarray, h: int, stride: int, bpp: int) -> np.ndarray:
    lines = raw.reshape(h, stride + 1)
    kinds = lines[:, 0]
    data = lines[:, 1:].copy()
    if np.all(kinds == 2):
        return np.cumsum(data, axis=0, dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.uint8)
    for y in range(h):
        kind, row = int(kinds[y]), data[y]
        if kind == 1:
            pixels = row.reshape(-1, bpp)
            row[:] = np.cumsum(pixels, axis=0, dtype=np.uint8).reshape(-1)
        elif kind == 2:
            row += prev
        elif kind == 3:
            r, p = row.astype(np.int32), prev.astype(np.int32)
            for x in range(stride):
                left = r[x - bpp] if x >= bpp else 0
                r[x] = (r[x] + ((left + p[x]) >> 1)) & 0xFF
            row[:] = r
        elif kind == 4:
            r, p = row.astype(np.int32), prev.astype(np.int32)
            for x in range(stride):
                a = r[x - bpp] if x >= bpp else 0
                c = p[x - bpp] if x >= bpp else 0
                b = p[x]
                est = a + b - c
                pa, pb, pc = abs(est - a), abs(est - b), abs(est - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                r[x] = (r[x] + pred) & 0xFF
            row[:] = r
        elif kind != 0:
            raise PngError(f"PNG: unknown filter type {kind} in row {y}")
        prev = row
    return data


def decode_png(data: bytes, name: str = "PNG") -> np.ndarray:
    """Decode PNG bytes to ``uint8``/``uint16`` (H, W) gray or (H, W, 3) RGB."""
    if data[:8] != _SIGNATURE:
        raise PngError(f"{name}: not a PNG file (bad signature)")
    pos, header, palette, idat = 8, None, None, []
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if len(body) != length:
            raise PngError(f"{name}: truncated {kind.decode('latin-1')} chunk")
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"PLTE":
            palette = np.frombuffer(body, dtype=np.uint8).reshape(-1, 3)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if header is None or not idat:
        raise PngError(f"{name}: no IHDR or IDAT chunk")
    w, h, bits, color_type, _, _, interlace = header
    if color_type not in _CHANNELS or bits not in (8, 16) or (color_type == 3 and bits != 8):
        raise PngError(f"{name}: unsupported PNG (colour type {color_type}, {bits} bits per sample)")
    if interlace:
        raise PngError(f"{name}: interlaced PNGs are not supported")
    channels = _CHANNELS[color_type]
    bpp = channels * bits // 8
    stride = w * bpp
    try:
        raw = np.frombuffer(zlib.decompress(b"".join(idat)), dtype=np.uint8)
    except zlib.error as exc:
        raise PngError(f"{name}: corrupt image data ({exc})") from None
    if raw.size != h * (stride + 1):
        raise PngError(f"{name}: image data has {raw.size} bytes, expected {h * (stride + 1)}")
    pixels = _unfilter(raw, h, stride, bpp)
    dtype = np.dtype(">u2") if bits == 16 else np.dtype(np.uint8)
    image = pixels.reshape(-1).view(dtype).reshape(h, w, channels).astype(dtype.newbyteorder("="))
    if color_type == 3:
        if palette is None:
            raise PngError(f"{name}: palette image without a PLTE chunk")
        return palette[image[:, :, 0]]
    if channels in (1, 2):
        return np.ascontiguousarray(image[:, :, 0])
    return np.ascontiguousarray(image[:, :, :3])


def read_png(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a PNG file (see :func:`decode_png`)."""
    return decode_png(Path(path).read_bytes(), os.fspath(path))
