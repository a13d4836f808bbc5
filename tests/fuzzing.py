"""Seeded mutations of valid requests, as a broken robot or an attacker would send them.

Every generator takes a ``numpy.random.Generator`` and yields ``(label, payload)`` pairs, where
``label`` names the mutation (for the failure message) so that a failing case can be replayed
from its seed and index.  Used by ``tests/test_fuzz.py`` (a few seconds, in the suite) and
``bench/fuzz_service.py`` (minutes, with memory figures).

Mutations of a wire frame (:mod:`client.wire`): bit flips, truncation, extension, a header
field (shape, dtype, colour, floor kind, flags, header length, frame id length) overwritten with
an edge value, the intrinsics and floor floats overwritten with extreme or degenerate values
(0, ±huge, subnormal, NaN, ±inf, a unit axis), and random bytes.  Mutations of a multipart form:
the text fields with the same extreme values in text, image bytes flipped or truncated, fields
repeated, missing or unknown.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np

from client.wire import encode_frame
from service.core.frame import Frame, Intrinsics

__all__ = ["EXTREME_FLOATS", "base_frames", "form_cases", "small_office", "two_people", "wire_cases"]

EXTREME_FLOATS = (
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e-320,
    -1e-320,
    1e-9,
    1e155,
    -1e155,
    1e200,
    1e308,
    -1e308,
    float("inf"),
    float("-inf"),
    float("nan"),
    3.4e38,
    65535.0,
    1e6,
    -1e6,
)

# offsets of the fixed header (client.wire's table)
_U16 = {"version": 4, "header_length": 6, "id_length": 92}
_U32 = {"rows": 8, "cols": 12}
_U8 = {"dtype": 16, "color": 17, "floor_kind": 18, "flags": 19}
_F64 = {
    **{f"intrinsics[{i}]": 20 + 8 * i for i in range(4)},
    **{f"floor[{i}]": 52 + 8 * i for i in range(4)},
    "timestamp": 84,
}
_EDGE_INTS = (0, 1, 2, 3, 7, 8, 255, 256, 65535, 1 << 16, (1 << 31) - 1, (1 << 32) - 1)


def small_office(scale: float = 0.25) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """The office fixture (depth mm, RGB, intrinsics) shrunk by ``scale``: a real scene with people
    that detects in a few milliseconds."""
    from pathlib import Path

    from service.core.io import read_color_image, read_depth_image

    fixtures = Path(__file__).resolve().parent / "fixtures"
    depth = read_depth_image(fixtures / "office1_depth_mm.png")
    color = read_color_image(fixtures / "office1_rgb.png")
    h, w = depth.shape
    size = (round(w * scale), round(h * scale))
    depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)
    color = cv2.resize(color, size, interpolation=cv2.INTER_AREA)
    intrinsics = (525.0 * scale, 525.0 * scale, 320.0 * scale, 240.0 * scale)
    return depth, color, intrinsics


def two_people() -> Frame:
    """A rendered 320 x 240 scene with two people and a chair (``synthetic_scenes``), its floor
    given, and a colour image (people red and blue on grey): every stage of detection runs."""
    from synthetic_scenes import Scene

    scene = Scene(shape=(240, 320), intrinsics=Intrinsics(262.5, 262.5, 159.5, 119.5))
    scene.person(-0.8, 3.0)
    scene.person(0.8, 3.5)
    scene.chair(0.0, 2.5)
    frame = scene.frame(with_floor=True)
    color = np.full((*frame.shape, 3), 128, dtype=np.uint8)
    color[:, :160] = (200, 30, 30)
    color[:, 160:] = (30, 30, 200)
    return Frame(frame.depth, frame.intrinsics, color, frame.floor)


def base_frames() -> list[bytes]:
    """Valid wire frames to mutate: two people (with colour and a plane, and with a pose), and
    the shrunk office (no floor; with colour)."""
    people = two_people()
    depth, color, k = small_office()
    assert people.floor is not None and people.color is not None
    return [
        encode_frame(
            people.depth,
            intrinsics=people.intrinsics.as_tuple(),
            color=people.color,
            floor_plane=people.floor.as_tuple(),
            frame_id="fuzz-a",
        ),
        encode_frame(people.depth, intrinsics=people.intrinsics.as_tuple(), sensor_pose=(1.0, 0.0, 0.0)),
        encode_frame(depth, intrinsics=k, color=color, frame_id="fuzz-b"),
    ]


def _set(data: bytearray, fmt: str, offset: int, value: Any) -> None:
    if offset + struct.calcsize(fmt) <= len(data):
        struct.pack_into(fmt, data, offset, value)


def _mutate_wire(rng: np.random.Generator, base: bytes) -> tuple[str, bytes]:
    data = bytearray(base)
    kind = int(rng.integers(9))
    if kind == 0:  # bit flips anywhere, biased to the header
        n = int(rng.integers(1, 9))
        for _ in range(n):
            limit = 128 if rng.random() < 0.7 else len(data)
            pos = int(rng.integers(limit))
            data[pos] ^= 1 << int(rng.integers(8))
        return f"flip x{n}", bytes(data)
    if kind == 1:  # truncated
        cut = int(rng.integers(len(data)))
        return f"truncate {cut}", bytes(data[:cut])
    if kind == 2:  # extended
        extra = int(rng.integers(1, 64))
        return f"extend {extra}", bytes(data) + rng.bytes(extra)
    if kind == 3:
        name, offset = list(_U16.items())[int(rng.integers(len(_U16)))]
        value = int(rng.choice(_EDGE_INTS)) & 0xFFFF
        _set(data, "<H", offset, value)
        return f"{name}={value}", bytes(data)
    if kind == 4:
        name, offset = list(_U32.items())[int(rng.integers(len(_U32)))]
        value = int(rng.choice(_EDGE_INTS))
        _set(data, "<I", offset, value)
        return f"{name}={value}", bytes(data)
    if kind == 5:
        name, offset = list(_U8.items())[int(rng.integers(len(_U8)))]
        value = int(rng.integers(256)) if rng.random() < 0.5 else int(rng.integers(4))
        _set(data, "<B", offset, value)
        return f"{name}={value}", bytes(data)
    if kind in (6, 7):  # one or several floats: intrinsics, floor, timestamp
        names = list(_F64)
        picked = rng.choice(len(names), size=int(rng.integers(1, 4)), replace=False)
        parts = []
        for i in picked:
            value = float(rng.choice(EXTREME_FLOATS)) if rng.random() < 0.8 else float(rng.normal(0, 1e3))
            _set(data, "<d", _F64[names[i]], value)
            parts.append(f"{names[i]}={value!r}")
        if kind == 7 and rng.random() < 0.5:  # a floor kind to go with it
            _set(data, "<B", _U8["floor_kind"], int(rng.integers(1, 3)))
            parts.append("floor_kind set")
        return " ".join(parts), bytes(data)
    return "random", rng.bytes(int(rng.integers(0, 256)))


def wire_cases(
    rng: np.random.Generator, count: int, bases: list[bytes] | None = None
) -> Iterator[tuple[str, bytes]]:
    """``count`` mutated wire frames (each from one of ``bases``)."""
    bases = bases or base_frames()
    for i in range(count):
        base = bases[int(rng.integers(len(bases)))]
        label, data = _mutate_wire(rng, base)
        yield f"#{i} {label}", data


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", image)
    assert ok
    return data.tobytes()


def _text_number(rng: np.random.Generator) -> str:
    choice = int(rng.integers(6))
    if choice == 0:
        return repr(float(rng.choice(EXTREME_FLOATS)))
    if choice == 1:
        return str(rng.choice(["", " ", "abc", "1e999", "-1e999", "0x10", "1_0", "٣", "nan", "inf", "1,2"]))
    if choice == 2:
        return "9" * int(rng.integers(1, 400))
    return repr(float(rng.normal(0, 10 ** int(rng.integers(0, 6)))))


def _numbers(rng: np.random.Generator, count: int) -> str:
    n = count if rng.random() < 0.8 else int(rng.integers(0, 7))
    return ",".join(_text_number(rng) for _ in range(n))


def form_cases(rng: np.random.Generator, count: int) -> Iterator[tuple[str, dict[str, Any], dict[str, str]]]:
    """``count`` mutated multipart forms ``(label, files, data)`` for ``httpx``'s ``files=``/``data=``."""
    depth, color, k = small_office()
    depth_png, color_png = _png(depth), _png(cv2.cvtColor(color, cv2.COLOR_RGB2BGR))
    for i in range(count):
        files: dict[str, Any] = {
            "depth": ("d.png", depth_png, "image/png"),
            "color": ("c.png", color_png, "image/png"),
        }
        data: dict[str, str] = {"intrinsics": ",".join(str(v) for v in k)}
        kind = int(rng.integers(7))
        if kind == 0:
            data["intrinsics"] = _numbers(rng, 4)
            label = f"intrinsics={data['intrinsics'][:60]!r}"
        elif kind == 1:
            data["floor_plane"] = _numbers(rng, 4)
            label = f"floor_plane={data['floor_plane'][:60]!r}"
        elif kind == 2:
            for name in ("sensor_height", "pitch", "roll"):
                if rng.random() < 0.7:
                    data[name] = _text_number(rng)
            label = "pose " + " ".join(
                f"{n}={data.get(n, '')[:20]!r}" for n in ("sensor_height", "pitch", "roll")
            )
        elif kind == 3:  # damaged image bytes
            name = "depth" if rng.random() < 0.6 else "color"
            raw = bytearray(depth_png if name == "depth" else color_png)
            if rng.random() < 0.5:
                raw = raw[: int(rng.integers(len(raw)))]
            else:
                for _ in range(int(rng.integers(1, 16))):
                    pos = int(rng.integers(min(len(raw), 64) if rng.random() < 0.5 else len(raw)))
                    raw[pos] ^= 1 << int(rng.integers(8))
            files[name] = (f"{name}.png", bytes(raw), "image/png")
            label = f"{name} image damaged"
        elif kind == 4:  # another image entirely
            shape = (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
            dtype = rng.choice([np.uint8, np.uint16])
            channels = int(rng.choice([1, 3, 4]))
            image = rng.integers(0, 255, size=(*shape, channels) if channels > 1 else shape).astype(dtype)
            name = "depth" if rng.random() < 0.5 else "color"
            files[name] = (f"{name}.png", _png(image), "image/png")
            label = f"{name} = {dtype.__name__} {shape}x{channels}"
        elif kind == 5:  # missing, unknown or repeated fields
            choice = int(rng.integers(4))
            if choice == 0:
                del files["depth"]
                label = "no depth"
            elif choice == 1:
                data.pop("intrinsics")
                label = "no intrinsics"
            elif choice == 2:
                data["unexpected"] = "1"
                label = "unknown field"
            else:
                data["frame_id"] = "x" * int(rng.integers(0, 2000))
                label = f"frame_id of {len(data['frame_id'])}"
        else:
            data["floor_plane"] = _numbers(rng, 4)
            data["sensor_height"] = _text_number(rng)
            label = "plane and pose"
        yield f"#{i} {label}", files, data
