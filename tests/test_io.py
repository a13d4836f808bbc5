"""Readers in ``service.core.io``: images, PCD clouds, intrinsics and frames."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pypcd4 import Encoding, PointCloud

import service.core.io as io
from service.core.frame import FloorPlane, Frame, FrameError, Intrinsics
from service.core.io import (
    decode_color_image,
    decode_depth_image,
    estimate_intrinsics,
    frame_from_files,
    frame_from_pcd,
    read_color_image,
    read_depth_image,
    read_pcd,
)

H, W = 6, 8
K = Intrinsics(570.3, 568.1, 311.2, 245.7)


def test_public_names():
    assert sorted(io.__all__) == [
        "PcdCloud",
        "decode_color_image",
        "decode_depth_image",
        "estimate_intrinsics",
        "frame_from_files",
        "frame_from_pcd",
        "read_color_image",
        "read_depth_image",
        "read_pcd",
    ]


# ---------------------------------------------------------------------------------------------
# synthetic PCD files
# ---------------------------------------------------------------------------------------------


def write_pcd(
    path: Path,
    points: np.ndarray,
    encoding: Encoding,
    packed: np.ndarray | None = None,
    field: str = "rgb",
    ftype: type = np.float32,
    extra_first: bool = False,
) -> None:
    """Write an organized (H, W) cloud with pypcd4; ``packed`` is uint32 0xAARRGGBB per point.

    pypcd4 prints every float field with ``%.10f`` in ASCII, which turns a float-packed colour
    (a denormal or a NaN) into 0 or ``nan``.  For that case the body is written as PCL does:
    the colour column as the decimal integer of its bits.
    """
    h, w = points.shape[:2]
    cols = [points[..., i].reshape(-1).astype(np.float32) for i in range(3)]
    fields, types = ["x", "y", "z"], [np.float32] * 3
    if packed is not None:
        bits = packed.reshape(-1).astype(np.uint32)
        cols.append(bits.view(np.float32) if ftype is np.float32 else bits)
        fields.append(field)
        types.append(ftype)
    if extra_first:
        cols.insert(0, np.arange(h * w, dtype=np.uint32))
        fields.insert(0, "label")
        types.insert(0, np.uint32)
    pc = PointCloud.from_points(cols, fields, types)
    pc.metadata = pc.metadata.derive(width=w, height=h)
    if encoding == Encoding.ASCII and packed is not None and ftype is np.float32:
        with open(path, "wb") as fp:
            fp.write(pc.metadata.compose_header(data=Encoding.ASCII).encode())
            table = [c.view(np.uint32) if f == field else c for c, f in zip(cols, fields, strict=True)]
            fmt = ["%u" if t.dtype == np.uint32 else "%.10f" for t in table]
            np.savetxt(fp, np.rec.fromarrays(table), fmt=fmt)
    else:
        pc.save(path, encoding=encoding)


def synthetic_points(rng: np.random.Generator, h: int = H, w: int = W) -> np.ndarray:
    """Coordinates on a 0.1 mm grid (exact through pypcd4's ``%.10f`` ASCII), some NaN, z > 0."""
    xy = rng.integers(-20000, 20000, size=(h, w, 2)) / 10000.0
    z = rng.integers(1, 80000, size=(h, w, 1)) / 10000.0
    pts = np.concatenate([xy, z], axis=-1).astype(np.float32)
    pts[rng.random((h, w)) < 0.2] = np.nan
    return pts


def expected_depth(z: np.ndarray) -> np.ndarray:
    mm = np.round(z.astype(np.float32) * np.float32(1000))
    ok = np.isfinite(mm) & (mm > 0) & (mm <= 65535)
    return np.where(ok, mm, 0).astype(np.uint16)


ENCODINGS = [Encoding.ASCII, Encoding.BINARY, Encoding.BINARY_COMPRESSED]
COLOURS = [None, ("rgb", np.float32), ("rgb", np.uint32), ("rgba", np.uint32), ("rgba", np.float32)]


@pytest.mark.parametrize("encoding", ENCODINGS, ids=lambda e: e.value)
@pytest.mark.parametrize("colour", COLOURS, ids=lambda c: "xyz" if c is None else f"{c[0]}-{c[1].__name__}")
def test_pcd_round_trip(tmp_path, encoding, colour):
    rng = np.random.default_rng(7)
    pts = synthetic_points(rng)
    rgb = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
    alpha = np.full((H, W), 255, np.uint32) if colour and colour[0] == "rgba" else np.zeros((H, W), np.uint32)
    packed = (
        (alpha << 24)
        | (rgb[..., 0].astype(np.uint32) << 16)
        | (rgb[..., 1].astype(np.uint32) << 8)
        | rgb[..., 2]
    )
    path = tmp_path / "cloud.pcd"
    if colour is None:
        write_pcd(path, pts, encoding)
    else:
        write_pcd(path, pts, encoding, packed, field=colour[0], ftype=colour[1], extra_first=True)

    cloud = read_pcd(path)
    assert cloud.shape == (H, W)
    assert cloud.points.dtype == np.float32 and cloud.points.shape == (H, W, 3)
    np.testing.assert_array_equal(cloud.points, pts)  # NaN == NaN for assert_array_equal
    assert cloud.depth.dtype == np.uint16
    np.testing.assert_array_equal(cloud.depth, expected_depth(pts[..., 2]))
    if colour is None:
        assert cloud.color is None
    else:
        assert cloud.color is not None and cloud.color.dtype == np.uint8
        np.testing.assert_array_equal(cloud.color, rgb)


def test_pcd_ascii_float_printed_rgb(tmp_path):
    """An ASCII writer that prints a float-packed rgb as a float (not PCL's integer) still works."""
    rng = np.random.default_rng(3)
    pts = synthetic_points(rng)
    rgb = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint32)
    packed = ((rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]).astype(np.uint32)
    pc = PointCloud.from_points(
        [*(pts[..., i].reshape(-1) for i in range(3)), packed.reshape(-1).view(np.float32)],
        ("x", "y", "z", "rgb"),
        (np.float32,) * 4,
    )
    pc.metadata = pc.metadata.derive(width=W, height=H)
    path = tmp_path / "c.pcd"
    with open(path, "wb") as fp:
        fp.write(pc.metadata.compose_header(data=Encoding.ASCII).encode())
        np.savetxt(fp, pc.pc_data, fmt=["%.10f"] * 3 + ["%.9g"])
    np.testing.assert_array_equal(read_pcd(path).color, rgb.astype(np.uint8))


def test_pcd_depth_rules(tmp_path):
    pts = np.full((2, 3, 3), 0.5, np.float32)
    pts[0, :, 2] = [np.nan, -1.0, 0.0]
    pts[1, :, 2] = [65.535, 65.536, 1.2344]
    write_pcd(tmp_path / "d.pcd", pts, Encoding.BINARY)
    np.testing.assert_array_equal(read_pcd(tmp_path / "d.pcd").depth, [[0, 0, 0], [65535, 0, 1234]])


# ---------------------------------------------------------------------------------------------
# intrinsics
# ---------------------------------------------------------------------------------------------


def pinhole_cloud(k: Intrinsics, h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = rng.uniform(0.5, 6.0, size=(h, w))
    pts = np.stack([(u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z], axis=-1).astype(np.float32)
    pts[rng.random((h, w)) < 0.3] = np.nan
    return pts


@settings(max_examples=25, deadline=None)
@given(
    fx=st.floats(200, 1500),
    fy=st.floats(200, 1500),
    cx=st.floats(-50, 150),
    cy=st.floats(-50, 150),
    seed=st.integers(0, 2**32 - 1),
)
def test_estimate_intrinsics_recovers_known(fx, fy, cx, cy, seed):
    k = Intrinsics(fx, fy, cx, cy)
    got = estimate_intrinsics(pinhole_cloud(k, 60, 80, np.random.default_rng(seed)))
    np.testing.assert_allclose(got.as_tuple(), k.as_tuple(), rtol=1e-5, atol=1e-3)


def test_frame_from_pcd_estimates_intrinsics(tmp_path):
    pts = pinhole_cloud(K, 48, 64, np.random.default_rng(1))
    write_pcd(tmp_path / "k.pcd", pts, Encoding.BINARY_COMPRESSED)
    frame = frame_from_pcd(tmp_path / "k.pcd", frame_id="f1", floor=FloorPlane.from_sensor_pose(0.74))
    assert isinstance(frame, Frame) and frame.frame_id == "f1" and frame.color is None
    np.testing.assert_allclose(frame.intrinsics.as_tuple(), K.as_tuple(), rtol=1e-5)
    given_k = Intrinsics(500, 500, 32, 24)
    assert frame_from_pcd(tmp_path / "k.pcd", intrinsics=given_k).intrinsics == given_k


def test_estimate_intrinsics_too_few_points():
    pts = pinhole_cloud(K, 48, 64, np.random.default_rng(2))
    pts[10:] = np.nan
    pts[:, 9:] = np.nan
    with pytest.raises(FrameError, match=r"at least 100 valid points, found \d+"):
        estimate_intrinsics(pts)


def test_estimate_intrinsics_not_pinhole():
    pts = np.random.default_rng(4).uniform(0.5, 3.0, size=(40, 50, 3)).astype(np.float32)
    with pytest.raises(FrameError, match="not a pinhole projection"):
        estimate_intrinsics(pts)


def test_estimate_intrinsics_mirrored_and_degenerate():
    pts = pinhole_cloud(K, 40, 50, np.random.default_rng(5))
    mirrored = pts.copy()
    mirrored[..., 0] *= -1
    with pytest.raises(FrameError, match="non-positive focal"):
        estimate_intrinsics(mirrored)
    flat = pts.copy()
    flat[..., 0] = 0.0
    with pytest.raises(FrameError, match="degenerate"):
        estimate_intrinsics(flat)
    with pytest.raises(FrameError, match=r"shape \(H, W, 3\)"):
        estimate_intrinsics(pts.reshape(-1, 3))


# ---------------------------------------------------------------------------------------------
# images
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".png", ".tiff"])
def test_depth_round_trip(tmp_path, ext):
    depth = np.random.default_rng(0).integers(0, 65536, size=(30, 40), dtype=np.uint16)
    path = tmp_path / f"d{ext}"
    assert cv2.imwrite(str(path), depth)
    got = read_depth_image(path)
    assert got.dtype == np.uint16
    np.testing.assert_array_equal(got, depth)
    np.testing.assert_array_equal(decode_depth_image(path.read_bytes()), depth)


@pytest.mark.parametrize("ext", [".png", ".tiff", ".bmp"])
def test_color_round_trip_is_rgb(tmp_path, ext):
    rgb = np.random.default_rng(0).integers(0, 256, size=(30, 40, 3), dtype=np.uint8)
    path = tmp_path / f"c{ext}"
    assert cv2.imwrite(str(path), rgb[..., ::-1])  # OpenCV writes BGR
    np.testing.assert_array_equal(read_color_image(path), rgb)
    np.testing.assert_array_equal(decode_color_image(path.read_bytes()), rgb)


def test_color_gray_and_bgra():
    gray = np.arange(12, dtype=np.uint8).reshape(3, 4)
    got = decode_color_image(cv2.imencode(".png", gray)[1].tobytes())
    np.testing.assert_array_equal(got, np.repeat(gray[..., None], 3, axis=2))
    bgra = np.zeros((3, 4, 4), np.uint8)
    bgra[..., 0], bgra[..., 2], bgra[..., 3] = 10, 200, 7
    got = decode_color_image(cv2.imencode(".png", bgra)[1].tobytes())
    assert got.shape == (3, 4, 3)
    np.testing.assert_array_equal(got[0, 0], [200, 0, 10])


def test_color_jpeg_decodes():
    rgb = np.full((16, 16, 3), (250, 10, 10), np.uint8)
    got = decode_color_image(cv2.imencode(".jpg", rgb[..., ::-1])[1].tobytes(), name="upload.jpg")
    assert got.shape == (16, 16, 3) and got[8, 8, 0] > 200 and got[8, 8, 2] < 50


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------

EXPECTED_DEPTH = re.escape("16-bit single-channel PNG or TIFF, millimetres")


def test_depth_8bit_png(tmp_path):
    path = tmp_path / "d8.png"
    cv2.imwrite(str(path), np.zeros((5, 6), np.uint8))
    with pytest.raises(FrameError, match=rf"d8\.png: expected {EXPECTED_DEPTH}, found a 1-channel 8-bit"):
        read_depth_image(path)


def test_depth_given_rgb_image(tmp_path):
    path = tmp_path / "rgb.png"
    cv2.imwrite(str(path), np.zeros((5, 6, 3), np.uint8))
    with pytest.raises(
        FrameError, match=rf"rgb\.png: expected {EXPECTED_DEPTH}, found a 3-channel 8-bit.*colour"
    ):
        read_depth_image(path)


def test_depth_16bit_colour_and_float():
    data = cv2.imencode(".png", np.zeros((5, 6, 3), np.uint16))[1].tobytes()
    with pytest.raises(FrameError, match=rf"up: expected {EXPECTED_DEPTH}, found a 3-channel 16-bit"):
        decode_depth_image(data, name="up")
    data = cv2.imencode(".tiff", np.ones((5, 6), np.float32))[1].tobytes()
    with pytest.raises(FrameError, match=r"found a 1-channel float32 .*metres"):
        decode_depth_image(data)


def test_color_16bit_refused():
    data = cv2.imencode(".png", np.zeros((5, 6, 3), np.uint16))[1].tobytes()
    with pytest.raises(FrameError, match=r"color: expected 8-bit .*found a 3-channel 16-bit"):
        decode_color_image(data)


def test_truncated_png(tmp_path):
    full = cv2.imencode(".png", np.arange(600, dtype=np.uint16).reshape(20, 30))[1].tobytes()
    path = tmp_path / "cut.png"
    path.write_bytes(full[: len(full) // 2])
    with pytest.raises(
        FrameError, match=rf"cut\.png: expected {EXPECTED_DEPTH}, found \d+ bytes .*truncated"
    ):
        read_depth_image(path)


@pytest.mark.parametrize("reader", [read_depth_image, read_color_image, read_pcd])
def test_missing_file(tmp_path, reader):
    with pytest.raises(FrameError, match=r"nope\.\w+: file not found"):
        reader(tmp_path / ("nope.pcd" if reader is read_pcd else "nope.png"))


@pytest.mark.parametrize("data", [b"", b"garbage bytes, not an image", bytes(range(256)) * 4])
@pytest.mark.parametrize("decoder", [decode_depth_image, decode_color_image])
def test_garbage_bytes(decoder, data):
    with pytest.raises(FrameError, match=r"^(depth|color): expected "):
        decoder(data)


def test_unorganized_pcd(tmp_path):
    pc = PointCloud.from_xyz_points(np.ones((10, 3), np.float32))
    pc.save(tmp_path / "u.pcd", encoding=Encoding.BINARY)
    with pytest.raises(FrameError, match=r"u\.pcd: organized PCD expected \(height > 1.*10 points"):
        read_pcd(tmp_path / "u.pcd")


def test_pcd_without_z(tmp_path):
    pc = PointCloud.from_points([np.ones(12, np.float32)] * 2, ("x", "y"), (np.float32,) * 2)
    pc.metadata = pc.metadata.derive(width=4, height=3)
    pc.save(tmp_path / "noz.pcd", encoding=Encoding.BINARY)
    with pytest.raises(FrameError, match=r"noz\.pcd: PCD fields x y z required, missing z"):
        read_pcd(tmp_path / "noz.pcd")


def test_pcd_garbage(tmp_path):
    (tmp_path / "g.pcd").write_bytes(b"this is not a point cloud\n" * 20)
    with pytest.raises(FrameError, match=r"g\.pcd: cannot parse as a PCD file"):
        read_pcd(tmp_path / "g.pcd")


def test_frame_from_files(tmp_path):
    depth = np.full((12, 16), 1500, np.uint16)
    rgb = np.zeros((12, 16, 3), np.uint8)
    rgb[..., 0] = 255
    cv2.imwrite(str(tmp_path / "d.png"), depth)
    cv2.imwrite(str(tmp_path / "c.png"), rgb[..., ::-1])
    frame = frame_from_files(tmp_path / "d.png", tmp_path / "c.png", intrinsics=K, frame_id="x")
    np.testing.assert_array_equal(frame.depth, depth)
    np.testing.assert_array_equal(frame.color, rgb)
    assert frame.intrinsics == K and frame.frame_id == "x" and frame.floor is None
    assert frame_from_files(tmp_path / "d.png", intrinsics=K).color is None


def test_frame_from_files_shape_mismatch(tmp_path):
    cv2.imwrite(str(tmp_path / "d.png"), np.zeros((12, 16), np.uint16))
    cv2.imwrite(str(tmp_path / "c.png"), np.zeros((24, 32, 3), np.uint8))
    with pytest.raises(FrameError, match=r"depth \(12, 16\) \(H, W\) and colour \(24, 32\)"):
        frame_from_files(tmp_path / "d.png", tmp_path / "c.png", intrinsics=K)


# ---------------------------------------------------------------------------------------------
# real data (../shared/data)
# ---------------------------------------------------------------------------------------------


@pytest.mark.shared_data
def test_person_pcd_matches_png(data_root):
    base = data_root / "pcl_data_repo_samples"
    cloud = read_pcd(base / "person" / "person.pcd")
    assert cloud.shape == (480, 640) and cloud.color is None
    np.testing.assert_array_equal(cloud.depth, read_depth_image(base / "derived" / "person_depth_mm.png"))
    k = estimate_intrinsics(cloud.points)
    np.testing.assert_allclose(k.as_tuple(), (525, 525, 319.5, 239.5), atol=1e-3)


@pytest.mark.shared_data
def test_office1_pcd_matches_pngs(data_root):
    base = data_root / "pcl_kinect_scenes"
    frame = frame_from_pcd(base / "office1.pcd")
    np.testing.assert_array_equal(frame.depth, read_depth_image(base / "derived" / "office1_depth_mm.png"))
    np.testing.assert_array_equal(frame.color, read_color_image(base / "derived" / "office1_rgb.png"))
    # This cloud was projected with the principal point at the image centre (320, 240).
    np.testing.assert_allclose(frame.intrinsics.as_tuple(), (525, 525, 320, 240), atol=1e-3)


@pytest.mark.shared_data
def test_grabber_tiff_pair_matches_pcd(data_root):
    base = data_root / "pcl_kinect_scenes" / "grabber_sequences"
    stem = "frame_20121214T142255.814212"
    frame = frame_from_files(
        base / "tiff" / f"{stem}_depth.tiff", base / "tiff" / f"{stem}_rgb.tiff", intrinsics=K
    )
    assert frame.shape == (480, 640) and frame.depth.max() > 1000
    cloud = read_pcd(base / "pcd" / f"{stem}.pcd")
    np.testing.assert_array_equal(frame.depth, cloud.depth)
    np.testing.assert_array_equal(frame.color, cloud.color)


@pytest.mark.shared_data
def test_mosd_rgba_pcd(data_root):
    frame = frame_from_pcd(data_root / "pcl_data_repo_samples" / "mosd" / "test" / "test0.pcd")
    assert frame.color is not None and frame.color.std() > 10
    np.testing.assert_allclose(frame.intrinsics.as_tuple(), (525, 525, 319.5, 239.5), atol=1e-3)
