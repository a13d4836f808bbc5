"""ROS bag replay (``rosbag:PATH``): bags written by ``rosbags`` from real frames.

The bags carry what realsense-ros publishes (16UC1 depth aligned to bgr8 colour, its
camera_info), as rosbag2 ``.db3`` and ``.mcap`` and as a ROS 1 ``.bag``.  Replayed through
``fcm-people send`` to a running Zenoh front end, the results must equal ``fcm-people detect
--json`` on the same frames (timings and frame ids aside).  The office1 fixture always runs;
frames of people from ``../shared/data`` (uc3m_people_rgbd) run when it is there.
"""

from __future__ import annotations

import contextlib
import io
import json
import socket
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")

from fixture_frames import FIXTURES, OFFICE_INTRINSICS, office_frame
from servers import front_options, zenoh_config_file

from client.capture import open_source
from client.capture.rosbag import RosbagSource
from client.errors import CaptureError
from service.core.frame import Frame

pytestmark = pytest.mark.integration  # starts servers, sessions or commands


DEPTH = "/camera/camera/aligned_depth_to_color/image_raw"
COLOR = "/camera/camera/color/image_raw"
INFO = "/camera/camera/aligned_depth_to_color/camera_info"
PERIOD_NS = 33_333_333


def _ros2_store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _messages(store: Any, frames: Sequence[Frame], *, info_first: bool = True) -> list[tuple[str, int, Any]]:
    """(topic, stamp ns, message) in recorded order: camera_info, then depth and colour per frame."""
    t = store.types
    ros1 = "std_msgs/msg/Header" in t and "seq" in t["std_msgs/msg/Header"].__dataclass_fields__

    def header(stamp: int) -> Any:
        sec, nsec = divmod(stamp, 1_000_000_000)
        time_ = t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if ros1:
            return t["std_msgs/msg/Header"](seq=0, stamp=time_, frame_id="camera_color_optical_frame")
        return t["std_msgs/msg/Header"](stamp=time_, frame_id="camera_color_optical_frame")

    def image(array: np.ndarray, encoding: str, stamp: int) -> Any:
        rows = np.ascontiguousarray(array).reshape(array.shape[0], -1).view(np.uint8)
        return t["sensor_msgs/msg/Image"](
            header=header(stamp),
            height=array.shape[0],
            width=array.shape[1],
            encoding=encoding,
            is_bigendian=0,
            step=rows.shape[1],
            data=rows.reshape(-1),
        )

    fx, fy, cx, cy = frames[0].intrinsics.as_tuple()
    k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], np.float64)
    p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], np.float64)
    h, w = frames[0].shape
    fields = (
        {"D": np.zeros(5), "K": k, "R": np.eye(3).reshape(-1), "P": p}
        if ros1
        else {"d": np.zeros(5), "k": k, "r": np.eye(3).reshape(-1), "p": p}
    )
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    start = 1_700_000_000_000_000_000
    info = t["sensor_msgs/msg/CameraInfo"](
        header=header(start),
        height=h,
        width=w,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=roi,
        **fields,
    )
    out: list[tuple[str, int, Any]] = [(INFO, start, info)] if info_first else []
    for i, frame in enumerate(frames):
        stamp = start + i * PERIOD_NS
        out.append((DEPTH, stamp, image(frame.depth, "16UC1", stamp)))
        if frame.color is not None:  # realsense-ros stamps them apart by about a millisecond
            out.append((COLOR, stamp + 1_000_000, image(frame.color[:, :, ::-1], "bgr8", stamp + 1_000_000)))
    if not info_first:
        out.append((INFO, start + len(frames) * PERIOD_NS, info))
    return out


def write_bag(path: Path, frames: Sequence[Frame], *, kind: str = "db3", info_first: bool = True) -> Path:
    """A bag of ``frames`` (all of one size, one intrinsics) as realsense-ros records them."""
    if kind == "bag":
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS1_NOETIC)
        with Writer1(path) as writer:
            conns: dict[str, Any] = {}
            for topic, stamp, msg in _messages(store, frames, info_first=info_first):
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=store)
                writer.write(conns[topic], stamp, store.serialize_ros1(msg, msg.__msgtype__))
        return path
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _ros2_store()
    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, stamp, msg in _messages(store, frames, info_first=info_first):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=store)
            writer.write(conns[topic], stamp, bytes(store.serialize_cdr(msg, msg.__msgtype__)))
    return path


@pytest.mark.parametrize("kind", ["db3", "mcap", "bag"])
def test_every_bag_format_replays_the_frames(tmp_path: Path, kind: str) -> None:
    frame = office_frame()
    frames = [
        frame,
        Frame(depth=frame.depth[::-1].copy(), intrinsics=frame.intrinsics, color=frame.color[::-1].copy()),
    ]
    bag = write_bag(tmp_path / f"walk.{kind}" if kind == "bag" else tmp_path / "walk", frames, kind=kind)
    if kind != "bag":  # the storage file alone, as pyrealsense2's recorder leaves it, reads too
        bag = next(bag.glob(f"*.{kind}"))
    with open_source(f"rosbag:{bag}", depth_topic=DEPTH, color_topic=COLOR, realtime=False) as source:
        got = list(source)
    assert len(got) == 2
    for captured, want in zip(got, frames, strict=True):
        assert np.array_equal(captured.depth, want.depth) and np.array_equal(captured.color, want.color)
        assert captured.intrinsics.as_tuple() == OFFICE_INTRINSICS.as_tuple()
    assert got[0].frame_id == "1700000000.000000000" and got[1].timestamp == pytest.approx(1.7e9 + 1 / 30)
    with RosbagSource(bag, depth_topic=DEPTH, realtime=False, loop=True, frames=3) as depth_only:
        again = list(depth_only)
    assert [f.frame_id for f in again][2] == "1700000000.000000000@1" and again[0].color is None


def test_pacing_missing_topics_and_camera_info(tmp_path: Path) -> None:
    frame = office_frame()
    bag = write_bag(tmp_path / "late_info", [frame] * 3, info_first=False)
    with RosbagSource(bag, depth_topic=DEPTH, realtime=False) as source:
        assert list(source) == [] and source.skipped_no_info == 3  # never before a camera_info
    bag = write_bag(tmp_path / "paced", [frame] * 3)
    start = time.monotonic()
    with RosbagSource(bag, depth_topic=DEPTH, color_topic=COLOR) as source:  # by the stamps
        assert len(list(source)) == 3
    assert time.monotonic() - start >= 2 * PERIOD_NS / 1e9 * 0.9
    with pytest.raises(CaptureError, match=r"no depth image topic /nope.*aligned_depth_to_color/image_raw"):
        RosbagSource(bag, depth_topic="/nope").open()
    with pytest.raises(CaptureError, match="no camera_info for"):
        RosbagSource(bag, depth_topic=COLOR).open()
    with pytest.raises(CaptureError, match="depth topic"):
        RosbagSource(bag, depth_topic=None)
    with pytest.raises(CaptureError, match="does not exist"):
        RosbagSource(tmp_path / "nothing.db3", depth_topic=DEPTH).open()


# --------------------------------------------------------------------------------------------
# through a running service, against `fcm-people detect --json`
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def zenoh_service() -> Iterator[str]:
    from service.core.loading import load_detector
    from service.zenoh_front import ZenohFront

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    # every frame fitted on its own, as the CLI the results are compared with
    options = front_options(endpoint, floor_tracking=False)
    with ZenohFront(load_detector(), options):
        yield endpoint


def _cli(*args: str) -> tuple[int, str]:
    from service import cli

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = cli.main(list(args))
    return status, out.getvalue()


def _detect_json(frame: Frame, folder: Path, name: str) -> dict[str, Any]:
    depth, rgb = folder / f"{name}_depth.png", folder / f"{name}_rgb.png"
    assert cv2.imwrite(str(depth), frame.depth) and frame.color is not None
    assert cv2.imwrite(str(rgb), frame.color[:, :, ::-1])
    intrinsics = ",".join(repr(v) for v in frame.intrinsics.as_tuple())
    status, out = _cli(
        "detect", "--depth", str(depth), "--color", str(rgb), "--intrinsics", intrinsics, "--json"
    )
    assert status == 0
    return json.loads(out)


def _replay_matches_detect(frames: Sequence[Frame], tmp_path: Path, endpoint: str, kind: str) -> None:
    expected = [_detect_json(f, tmp_path, f"f{i}") for i, f in enumerate(frames)]
    bag = write_bag(tmp_path / ("walk.bag" if kind == "bag" else "walk"), frames, kind=kind)
    status, out = _cli(
        "send",
        "--source",
        f"rosbag:{bag}",
        "--depth-topic",
        DEPTH,
        "--color-topic",
        COLOR,
        "--no-realtime",
        "--request",
        "--to",
        "zenoh",
        "--robot",
        f"bag-{kind}",
        "--mode",
        "peer",
        "--connect",
        endpoint,
        "--config",
        str(zenoh_config_file(tmp_path)),
        "--json",
        "--timeout",
        "30",
    )
    assert status == 0
    results = [json.loads(line) for line in out.splitlines() if line.strip()]
    assert len(results) == len(frames)

    def comparable(result: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in result.items() if k not in ("timings", "frame_id", "latency_ms")}

    for got, want in zip(results, expected, strict=True):
        assert "error" not in got
        assert comparable(got) == comparable(want)


@pytest.mark.parametrize("kind", ["db3", "bag"])
def test_fixture_bag_through_the_service_equals_detect(tmp_path: Path, zenoh_service: str, kind: str) -> None:
    frame = office_frame()
    flipped = Frame(
        depth=frame.depth[:, ::-1].copy(), intrinsics=frame.intrinsics, color=frame.color[:, ::-1].copy()
    )
    _replay_matches_detect([frame, flipped], tmp_path, zenoh_service, kind)
    assert (FIXTURES / "office1_depth_mm.png").exists()


@pytest.mark.shared_data
def test_people_bag_through_the_service_equals_detect(
    tmp_path: Path, zenoh_service: str, data_root: Path
) -> None:
    from service.datasets import uc3m_scenes

    wanted = ("uc3m:depth/alberto1", "uc3m:depth/david_arnaud1", "uc3m:depth/juggling1")
    frames = [s.load() for s in uc3m_scenes(data_root) if s.name in wanted]
    assert len(frames) == 3 and all(f.color is not None for f in frames)
    _replay_matches_detect(frames, tmp_path, zenoh_service, "mcap")
