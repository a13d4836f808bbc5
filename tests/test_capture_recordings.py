"""Playback of each camera SDK's recording format, from the library and from the CLI.

Each recording is made by the SDK's own writer in the test (RealSense: a software device
through ``rs.recorder``; OpenNI2: its ``Dummy`` device through ``openni2.Recorder``) or is a
real one in ``../shared/data`` (``pyk4a_recording``: an Azure Kinect ``.mkv``).  Tests skip
when the driver is not installed or cannot load, or when the data is absent.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from client import cli
from client.capture import CapturedFrame, CaptureError, SessionSource, open_source
from client.capture.k4a import ColourToDepth

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

REPO = Path(__file__).resolve().parents[1]


def _driver(module: str) -> Any:
    try:
        return importlib.import_module(module)
    except Exception as exc:  # not installed, a missing system library, a NumPy ABI mismatch
        pytest.skip(f"{module} does not load here ({type(exc).__name__}: {str(exc).splitlines()[0][:80]})")


def _record_cli(spec: str, out: Path, *extra: str) -> str:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        status = cli.main(["record", "--source", spec, "--out", str(out), *extra])
    assert status == 0, err.getvalue()
    return err.getvalue()


# --------------------------------------------------------------------------------------------
# RealSense: .db3 (rosbag2) written by pyrealsense2's recorder from a software device
# --------------------------------------------------------------------------------------------

W, H = 64, 48
RS_INTRINSICS = (50.0, 51.0, 31.5, 23.5)


def _rs_intrinsics(rs: Any) -> Any:
    intr = rs.intrinsics()
    intr.width, intr.height = W, H
    intr.fx, intr.fy, intr.ppx, intr.ppy = RS_INTRINSICS
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    return intr


def record_realsense(
    path: Path, depths: list[np.ndarray], colours: list[np.ndarray], depth_unit_m: float
) -> Path:
    """A recording of ``depths``/``colours`` written by ``rs.recorder`` (librealsense's own writer)."""
    rs = _driver("pyrealsense2")
    device = rs.software_device()
    depth_sensor, colour_sensor = device.add_sensor("Depth"), device.add_sensor("Color")
    profiles = []
    for sensor, kind, uid, bpp, fmt in (
        (depth_sensor, rs.stream.depth, 0, 2, rs.format.z16),
        (colour_sensor, rs.stream.color, 1, 3, rs.format.rgb8),
    ):
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid = kind, 0, uid
        stream.width, stream.height, stream.fps, stream.bpp, stream.fmt = W, H, 30, bpp, fmt
        stream.intrinsics = _rs_intrinsics(rs)
        profiles.append(sensor.add_video_stream(stream))
    depth_sensor.add_read_only_option(rs.option.depth_units, depth_unit_m)
    identity = rs.extrinsics()
    identity.rotation, identity.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    profiles[0].register_extrinsics_to(profiles[1], identity)
    device.create_matcher(rs.matchers.default)
    recorder = rs.recorder(str(path), device)
    queue = rs.frame_queue(16)
    for sensor, profile in zip((depth_sensor, colour_sensor), profiles, strict=True):
        sensor.open(profile)
        sensor.start(queue)
    for i, (depth, colour) in enumerate(zip(depths, colours, strict=True)):
        for sensor, profile, image, bpp in (
            (depth_sensor, profiles[0], depth, 2),
            (colour_sensor, profiles[1], colour, 3),
        ):
            frame = rs.software_video_frame()
            frame.pixels, frame.stride, frame.bpp = image, W * bpp, bpp
            frame.timestamp, frame.frame_number = 1000.0 + i * 1000.0 / 30, i
            frame.domain = rs.timestamp_domain.hardware_clock
            frame.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(frame)
        time.sleep(0.02)
    for sensor in (depth_sensor, colour_sensor):
        sensor.stop()
        sensor.close()
    del recorder  # closes the file
    return path


@pytest.fixture(scope="module")
def rs_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(7)
    depths = [rng.integers(0, 6000, size=(H, W), dtype=np.uint16) for _ in range(4)]
    colours = [rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8) for _ in range(4)]
    path = record_realsense(tmp_path_factory.mktemp("rs") / "walk.db3", depths, colours, 0.001)
    return path, depths, colours


def test_pyrealsense2s_recorder_refuses_bag_and_writes_db3(tmp_path: Path) -> None:
    rs = _driver("pyrealsense2")
    with pytest.raises(RuntimeError, match=r"\.db3"):
        rs.recorder(str(tmp_path / "walk.bag"), rs.software_device())


def _recorded_index(frame: CapturedFrame) -> int:
    """Which recorded frame this is (the depth frame number, in the frame id ``rs-N``)."""
    assert frame.frame_id.startswith("rs-")
    return int(frame.frame_id.removeprefix("rs-"))


# librealsense's pipeline plays a recording into a one-frame queue and re-emits frames around a
# pause, so a frame can be lost (a stall longer than a frame period, the start).  What is
# asserted holds whatever the timing: every frame delivered is a recorded one, once, in order,
# exactly, with its own colour and the recording's intrinsics, the last one included.


@pytest.mark.parametrize("spec", ["realsense:{}", "replay:{}"])
def test_a_realsense_recording_plays_back_its_frames_exactly(
    rs_recording: tuple[Path, list[np.ndarray], list[np.ndarray]], spec: str
) -> None:
    path, depths, _ = rs_recording
    with open_source(spec.format(path), realtime=False, color=False) as source:
        assert not source.live
        frames = list(source)
    indices = [_recorded_index(f) for f in frames]
    assert frames and indices == sorted(set(indices)) and indices[-1] == len(depths) - 1
    for frame, index in zip(frames, indices, strict=True):
        assert np.array_equal(frame.depth, depths[index]) and frame.color is None
        assert frame.intrinsics == RS_INTRINSICS  # from the recording
        assert frame.timestamp == pytest.approx(1.0 + index / 30, abs=1e-6)


def test_a_realsense_recording_with_colour_pairs_each_depth_frame_with_its_colour(
    rs_recording: tuple[Path, list[np.ndarray], list[np.ndarray]],
) -> None:
    path, depths, colours = rs_recording
    with open_source(f"realsense:{path}", realtime=False) as source:
        frames = list(source)
    indices = [_recorded_index(f) for f in frames]
    assert frames and indices == sorted(set(indices))
    for frame, index in zip(frames, indices, strict=True):
        assert np.array_equal(frame.color, colours[index])
        # rs.align resamples depth even onto the same geometry (pixel footprints, a z-buffer):
        # measured 85 % of these random pixels unchanged
        assert np.mean(frame.depth == depths[index]) > 0.8


def test_a_realsense_recording_in_tenths_of_a_millimetre_is_converted(tmp_path: Path) -> None:
    depth = np.full((H, W), 12345, np.uint16)  # D405-like units: 0.1 mm
    path = record_realsense(tmp_path / "fine.db3", [depth], [np.zeros((H, W, 3), np.uint8)], 0.0001)
    with open_source(f"realsense:{path}", realtime=False, color=False) as source:
        (frame,) = list(source)
    assert frame.color is None and np.all(frame.depth == 1234)  # rint(1234.5) to even


def test_the_cli_records_a_realsense_recording_into_a_session(
    rs_recording: tuple[Path, list[np.ndarray], list[np.ndarray]], tmp_path: Path
) -> None:
    path, depths, colours = rs_recording
    message = _record_cli(f"realsense:{path}", tmp_path / "session")
    assert message.startswith("recorded ")
    with SessionSource(tmp_path / "session", realtime=False) as session:
        frames = list(session)
    assert frames and message.startswith(f"recorded {len(frames)} frames")
    for frame in frames:
        index = _recorded_index(frame)
        assert frame.intrinsics == RS_INTRINSICS and np.array_equal(frame.color, colours[index])
        assert np.mean(frame.depth == depths[index]) > 0.8


def test_what_follows_realsense_colon_is_a_recording_or_a_serial(tmp_path: Path) -> None:
    from client.capture.realsense import RealSenseSource

    source = open_source("realsense:123622270123")
    assert isinstance(source, RealSenseSource) and source.serial == "123622270123" and source.live
    for name in ("walk.bag", "walk.db3", "WALK.DB3"):
        with pytest.raises(CaptureError, match=re.escape(f"realsense: recording {name} not found")):
            open_source(f"realsense:{name}").open()
    (tmp_path / "walk.mkv").write_bytes(b"")
    with pytest.raises(CaptureError, match=r"not a realsense recording \(expected \.bag or \.db3\)"):
        open_source(f"realsense:{tmp_path / 'walk.mkv'}")
    with pytest.raises(CaptureError, match="is a directory"):
        open_source(f"realsense:{tmp_path}")


def test_a_file_that_is_no_realsense_recording_is_one_clear_error(tmp_path: Path) -> None:
    _driver("pyrealsense2")
    (tmp_path / "junk.db3").write_bytes(b"not a database" * 100)
    with pytest.raises(CaptureError, match=r"^realsense: cannot play .*junk\.db3") as info:
        open_source(f"realsense:{tmp_path / 'junk.db3'}").open()
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------------------------
# Azure Kinect: a real .mkv (../shared/data/pyk4a_recording)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mkv(data_root: Path) -> Path:
    path = data_root / "pyk4a_recording" / "recording.mkv"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return path


def test_an_azure_kinect_recording_plays_back_with_its_calibration(mkv: Path) -> None:
    k4a = _driver("pyk4a")
    playback = k4a.PyK4APlayback(mkv)
    playback.open()
    matrix = playback.calibration.get_camera_matrix(k4a.CalibrationType.DEPTH)
    playback.close()
    with open_source(f"k4a:{mkv}") as source:
        assert not source.live
        frames = list(source)
    assert len(frames) == 1  # the recording holds one capture (0.46 s at 5 fps)
    frame = frames[0]
    assert frame.shape == (576, 640)  # NFOV unbinned
    assert frame.intrinsics == (matrix[0, 0], matrix[1, 1], matrix[0, 2], matrix[1, 2])
    assert 0.7 < np.mean(frame.depth > 0) < 0.8 and frame.depth.max() < 4000  # a desk scene within 4 m
    assert frame.color is not None and frame.color.shape == (576, 640, 3)
    coloured = frame.color.any(axis=2)
    assert not coloured[frame.depth == 0].any()  # colour only where there is depth
    assert np.mean(coloured[frame.depth > 0]) > 0.9
    with open_source(f"replay:{mkv}", color=False) as source:
        (depth_only,) = list(source)
    assert depth_only.color is None and np.array_equal(depth_only.depth, frame.depth)


def test_the_cpu_colour_mapping_agrees_with_the_sdks_calibration_functions(mkv: Path) -> None:
    # The SDK's own per-point functions (k4a_calibration_2d_to_3d / 3d_to_2d, no GPU needed)
    # at random depth pixels against the vectorised mapping used when the GPU engine is absent.
    k4a = _driver("pyk4a")
    playback = k4a.PyK4APlayback(mkv)
    playback.open()
    try:
        capture = playback.get_next_capture()
        calibration = playback.calibration
        depth = capture.depth
        mapping = ColourToDepth.from_calibration(calibration, k4a, depth.shape)
        u, v = mapping.colour_pixels(depth)
        rows, cols = np.nonzero(depth > 0)
        pick = np.random.default_rng(3).choice(len(rows), 200, replace=False)
        errors = []
        for row, col in zip(rows[pick], cols[pick], strict=True):
            point = calibration.convert_2d_to_3d(
                (float(col), float(row)),
                float(depth[row, col]),
                k4a.CalibrationType.DEPTH,
                k4a.CalibrationType.COLOR,
            )
            su, sv = calibration.convert_3d_to_2d(point, k4a.CalibrationType.COLOR)
            errors.append(np.hypot(su - u[row, col], sv - v[row, col]))
    finally:
        playback.close()
    assert max(errors) < 0.01  # pixels (measured: 2e-4, the SDK computing in float32)


def test_the_cli_records_an_azure_kinect_recording(
    mkv: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    _driver("pyk4a")
    message = _record_cli(f"k4a:{mkv}", tmp_path / "session")
    assert message.startswith("recorded 1 frames")
    assert "[error]" not in capfd.readouterr().out  # the SDK's log kept off stdout


def test_k4a_colon_takes_a_device_number_or_a_recording() -> None:
    from client.capture.k4a import K4ASource

    source = open_source("k4a:1")
    assert isinstance(source, K4ASource) and source.device_id == 1 and source.live
    with pytest.raises(CaptureError, match=r"k4a: recording walk\.mkv not found"):
        open_source("k4a:walk.mkv").open()
    with pytest.raises(CaptureError, match="expected a device number"):
        open_source("k4a:front")


# --------------------------------------------------------------------------------------------
# OpenNI2: a .oni written by openni2.Recorder from OpenNI2's Dummy device
# --------------------------------------------------------------------------------------------


_RECORD_ONI = r"""
import os
import sys
from openni import openni2
from client.capture.openni import _library_dirs

openni2.initialize(_library_dirs())
try:
    device = openni2.Device.open_file(b"Dummy")  # OpenNI2's test driver (libDummyDevice)
except openni2.OpenNIError:
    sys.exit(3)
depth = device.create_depth_stream()
depth.start()
recorder = openni2.Recorder(sys.argv[1].encode())
recorder.attach(depth)
recorder.start()
for _ in range(5):
    depth.read_frame()
recorder.stop()
recorder._close()  # writes the file's index
depth.stop()
device.close()
# how many frames the recorder wrote (4 or 5: it records while the frames above are read),
# as OpenNI2's own player counts them
played = openni2.Device.open_file(sys.argv[1].encode())
print(played.playback.get_number_of_frames(played.create_depth_stream()))
sys.stdout.flush()
os._exit(0)  # not openni2.unload(): Debian 12's oniShutdown crashes after a recording
"""


@pytest.fixture(scope="module")
def oni(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A .oni written by OpenNI2's recorder, in a child process (a driver crash skips, not kills)."""
    from client.capture.openni import _library_dirs

    _driver("openni")
    openni2 = _driver("openni.openni2")
    try:
        openni2.initialize(_library_dirs())
    except Exception as exc:
        pytest.skip(f"the OpenNI2 library does not load here ({str(exc).splitlines()[-1].strip()[:80]})")
    path = tmp_path_factory.mktemp("oni") / "walk.oni"
    child = subprocess.run(
        [sys.executable, "-c", _RECORD_ONI, str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    if child.returncode == 3:
        pytest.skip("OpenNI2's Dummy device driver is not installed")
    assert child.returncode == 0 and path.is_file(), child.stderr[-500:]
    (path.parent / "frames").write_text(child.stdout.strip())  # the recording's frame count
    return path


def test_an_oni_without_fields_of_view_asks_for_intrinsics(oni: Path) -> None:
    with pytest.raises(CaptureError) as info:
        open_source(f"openni:{oni}").open()
    message = str(info.value)
    assert message.startswith(f"openni: {oni} reports no field of view") and "--intrinsics" in message
    assert "OniStatus" not in message and "b'" not in message  # no raw status tuple


def test_an_oni_opens_with_given_intrinsics(oni: Path) -> None:
    # Debian 12's OpenNI2 2.2.0.33 player opens this recording (4 or 5 depth frames, 320x240) but
    # delivers no frame from it: the source then says so after timeout_s instead of blocking.
    from client.capture.openni import OpenNISource

    source = open_source(f"openni:{oni}", intrinsics="300,300,160,120")
    assert isinstance(source, OpenNISource) and not source.live
    source.timeout_s = 1.0
    with source:
        recorded = int((oni.parent / "frames").read_text())
        assert recorded in (4, 5) and source._device.playback.get_number_of_frames(source._depth) == recorded
        try:
            frame = source.read()
        except CaptureError as exc:
            assert str(exc) == f"openni: no depth frame within 1.0 s from {oni} (its player delivered none)"
        else:
            assert (
                frame is not None and frame.shape == (240, 320) and frame.intrinsics == (300, 300, 160, 120)
            )


def test_a_missing_oni_is_named_before_any_driver_is_loaded() -> None:
    with pytest.raises(CaptureError, match=r"^openni: recording walk\.oni not found$"):
        open_source("openni:walk.oni").open()
