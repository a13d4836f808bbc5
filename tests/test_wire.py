"""The wire format: round trips, and every truncation or corruption refused with a WireError."""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from client import wire
from client.wire import WireError, WireTooLarge, decode_frame, encode_frame

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-3, 1e5, allow_nan=False, allow_infinity=False)


@st.composite
def frames(draw: st.DrawFn) -> dict:
    h = draw(st.integers(1, 24))
    w = draw(st.integers(1, 24))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    depth = rng.integers(0, 65536, size=(h, w), dtype=np.uint16)
    color = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8) if draw(st.booleans()) else None
    floor = draw(st.sampled_from(["none", "plane", "pose"]))
    fields: dict = {
        "depth": depth,
        "color": color,
        "intrinsics": (draw(positive), draw(positive), draw(finite), draw(finite)),
        "frame_id": draw(st.text(max_size=40)),
        "timestamp": draw(st.none() | finite),
    }
    if floor == "plane":
        fields["floor_plane"] = tuple(draw(finite) for _ in range(4))
    elif floor == "pose":
        fields["sensor_pose"] = (draw(positive), draw(finite), draw(finite))
    return fields


def _sample(**overrides: object) -> bytes:
    fields: dict = {
        "depth": np.arange(12, dtype=np.uint16).reshape(3, 4),
        "color": np.arange(36, dtype=np.uint8).reshape(3, 4, 3),
        "intrinsics": (525.0, 525.0, 320.0, 240.0),
        "sensor_pose": (0.74, 5.0, 0.0),
        "frame_id": "robot-1/42",
        "timestamp": 1.5,
    }
    fields.update(overrides)
    return encode_frame(fields.pop("depth"), **fields)


@given(frames())
@settings(max_examples=200, deadline=None)
def test_round_trip(fields: dict) -> None:
    data = encode_frame(fields["depth"], **{k: v for k, v in fields.items() if k != "depth"})
    out = decode_frame(data)
    np.testing.assert_array_equal(out.depth, fields["depth"])
    assert out.depth.dtype == np.uint16
    if fields["color"] is None:
        assert out.color is None
    else:
        np.testing.assert_array_equal(out.color, fields["color"])
    assert out.intrinsics == fields["intrinsics"]
    assert out.floor_plane == fields.get("floor_plane")
    assert out.sensor_pose == fields.get("sensor_pose")
    assert out.frame_id == fields["frame_id"]
    assert out.timestamp == fields["timestamp"]
    assert out.encode() == data


def test_layout_matches_the_documented_table() -> None:
    data = _sample(frame_id="é", color=None)
    magic, version, header_length, h, w = struct.unpack_from("<4sHHII", data)
    assert (magic, version, h, w) == (b"FCMP", 1, 3, 4)
    assert header_length == 96 and header_length % 8 == 0  # 94 + 2 bytes of "é", padded to 8
    assert data[16:20] == bytes([1, 0, 2, 0])  # uint16 depth, no colour, sensor pose, flags
    assert struct.unpack_from("<4d", data, 20) == (525.0, 525.0, 320.0, 240.0)
    assert struct.unpack_from("<3d", data, 52) == (0.74, 5.0, 0.0)
    assert struct.unpack_from("<dH", data, 84) == (1.5, 2)
    assert data[94:96].decode("utf-8") == "é"
    assert np.frombuffer(data, "<u2", offset=96).tolist() == list(range(12))


def test_no_timestamp_is_nan_on_the_wire() -> None:
    data = _sample(timestamp=None)
    assert math.isnan(struct.unpack_from("<d", data, 84)[0])
    assert decode_frame(data).timestamp is None


def test_every_prefix_is_refused() -> None:
    data = _sample()
    for n in range(len(data)):
        with pytest.raises(WireError):
            decode_frame(data[:n])


def test_truncation_message_is_precise() -> None:
    data = _sample()
    with pytest.raises(WireError, match=rf"truncated: 3 x 4 depth \+ colour needs {len(data)} bytes, got"):
        decode_frame(data[:-1])
    with pytest.raises(WireError, match="trailing bytes"):
        decode_frame(data + b"\0")


@given(st.data())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_corrupted_header_bytes_never_crash(data: st.DataObject) -> None:
    frame = bytearray(_sample())
    for _ in range(data.draw(st.integers(1, 4))):
        frame[data.draw(st.integers(0, 103))] = data.draw(st.integers(0, 255))
    try:
        out = decode_frame(bytes(frame))
    except WireError:
        return
    assert out.depth.shape == (3, 4)  # a flip in a value field (intrinsics, floor, id) may still decode


@pytest.mark.parametrize(
    ("offset", "value", "message"),
    [
        (0, b"GIF8", "bad magic"),
        (4, struct.pack("<H", 2), "unknown version 2"),
        (6, struct.pack("<H", 200), "header length 200"),
        (16, b"\x02", "depth dtype code 2"),
        (17, b"\x07", "colour code 7"),
        (18, b"\x05", "floor kind 5"),
        (19, b"\x01", "reserved flags"),
        (20, struct.pack("<d", math.nan), "intrinsics must be finite"),
        (28, struct.pack("<d", -1.0), "fx and fy must be positive"),
        (52, struct.pack("<d", math.inf), "floor sensor pose values must be finite"),
        (84, struct.pack("<d", math.inf), "timestamp"),
        (92, struct.pack("<H", 5000), "frame id: 5000 bytes"),
        (94, b"\xff", "not valid UTF-8"),
        (8, struct.pack("<I", 0), "at least 1 x 1"),
        (12, struct.pack("<I", 5), "truncated"),
    ],
)
def test_inconsistent_headers(offset: int, value: bytes, message: str) -> None:
    data = bytearray(_sample())
    data[offset : offset + len(value)] = value
    with pytest.raises(WireError, match=message):
        decode_frame(bytes(data))


def test_padding_must_be_zero() -> None:
    data = bytearray(_sample(frame_id="a"))  # 95 bytes of header, padded to 96
    data[95] = 1
    with pytest.raises(WireError, match="padding"):
        decode_frame(bytes(data))


def test_limits_raise_wire_too_large() -> None:
    data = _sample()
    with pytest.raises(WireTooLarge, match="more than the limit of 100 bytes"):
        decode_frame(data, max_bytes=100)
    huge = bytearray(data)
    huge[8:16] = struct.pack("<II", 100_000, 100_000)
    with pytest.raises(WireTooLarge, match="10000000000 pixels"):
        decode_frame(bytes(huge))
    assert issubclass(WireTooLarge, WireError) and issubclass(WireError, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"depth": np.zeros((2, 2), np.float32)}, "depth: expected a uint16"),
        ({"depth": np.zeros((2, 2, 1), np.uint16)}, "depth: expected a uint16"),
        ({"color": np.zeros((2, 2, 3), np.uint8)}, "color: expected a uint8 array of shape"),
        ({"intrinsics": (1, 2, 3)}, "expected 4 numbers"),
        ({"intrinsics": (0, 1, 1, 1)}, "positive"),
        ({"floor_plane": (0, -1, 0, 1)}, "not both"),
        ({"sensor_pose": (math.nan, 0, 0)}, "finite"),
        ({"frame_id": "x" * 1025}, "at most 1024 bytes"),
        ({"timestamp": math.inf}, "timestamp"),
    ],
)
def test_encode_refuses_bad_arguments(kwargs: dict, message: str) -> None:
    with pytest.raises(WireError, match=message):
        _sample(**kwargs)


def test_big_endian_depth_is_sent_little_endian() -> None:
    depth = np.arange(6, dtype=">u2").reshape(2, 3)
    out = decode_frame(encode_frame(depth.astype(np.uint16), intrinsics=(1, 1, 0, 0)))
    np.testing.assert_array_equal(out.depth, depth)


def test_results_and_errors() -> None:
    result = {"frame_id": "ü", "domains": [{"id": 0, "human": 0.5}], "timings": {"total_ms": 1.0}}
    data = wire.encode_result(result)
    assert wire.decode_result(data) == result and not wire.is_error(result)
    error = wire.decode_result(wire.encode_error("bad_frame", "depth: expected ...", "f1"))
    assert error == {"error": {"code": "bad_frame", "message": "depth: expected ..."}, "frame_id": "f1"}
    assert wire.is_error(error)
    for bad in (b"\xff", b"[1]", b"{"):
        with pytest.raises(WireError):
            wire.decode_result(bad)
    with pytest.raises(WireError, match="JSON"):
        wire.encode_result({"x": math.nan})


def test_client_imports_without_the_service() -> None:
    code = (
        "import sys, client, client.wire; "
        "bad = [m for m in ('scipy', 'cv2', 'pydantic', 'fastapi', 'service', 'zenoh') if m in sys.modules]; "
        "assert not bad, bad; assert not hasattr(client, 'wire') or client.wire"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_public_names() -> None:
    assert set(wire.__all__) == {n for n in dir(wire) if not n.startswith("_") and n.isidentifier()} - {
        "annotations",
        "json",
        "math",
        "struct",
        "np",
        "dataclass",
        "Any",
    }
