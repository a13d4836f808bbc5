"""ROS 2 over rmw_zenoh without ROS: real CDR from rosbags' typestore on rmw_zenoh keys.

A test peer plays the robot: it publishes ``sensor_msgs/CameraInfo`` and ``Image`` messages
(the office1 fixture, as a RealSense driver would: 16UC1 depth aligned to bgr8 colour) on
rmw_zenoh keys with attachments, to a real Zenoh front end with the ROS 2 front end on its
session (two peers on loopback, scouting off, a free port), and decodes what comes back as ROS
messages.  The detections must equal the detector's on the same frame.
"""

from __future__ import annotations

import json
import logging
import queue
import socket
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rosbags")

import zenoh
from fixture_frames import OFFICE_INTRINSICS, office_frame, person_frame
from servers import front_options

from client.ros_images import (
    ApproximateSync,
    RosImageError,
    camera_info_intrinsics,
    image_to_depth_mm,
    image_to_rgb,
)
from service.core.frame import Frame, Intrinsics
from service.core.loading import load_detector
from service.core.results import detection_to_dict
from service.live import LiveBoard
from service.metrics import ServiceMetrics
from service.ros2 import (
    Ros2Front,
    Ros2Options,
    keys,
)
from service.ros2.config import DEFAULT_TOPICS, parse_robot, robots_from_file
from service.ros2.messages import DETECTIONS_TYPE, DOMAINS_TYPE, decode, encode, typestore
from service.settings import Settings
from service.zenoh_front import ZenohFront, zenoh_config

pytestmark = pytest.mark.integration  # starts servers, sessions or commands


NO_SCOUTING = {"scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
WAIT = 20.0
STORE = typestore("jazzy")
T = STORE.types


# --------------------------------------------------------------------------------------------
# messages as a ROS 2 camera driver writes them
# --------------------------------------------------------------------------------------------


def header(stamp_ns: int, frame_id: str = "camera_color_optical_frame") -> Any:
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
    )


def image_msg(
    array: np.ndarray, encoding: str, stamp_ns: int, *, big_endian: bool = False, pad: int = 0
) -> Any:
    h, w = array.shape[:2]
    if big_endian:
        array = array.astype(array.dtype.newbyteorder(">"))
    rows = array.reshape(h, -1).view(np.uint8)
    if pad:
        rows = np.concatenate([rows, np.zeros((h, pad), np.uint8)], axis=1)
    return T["sensor_msgs/msg/Image"](
        header=header(stamp_ns),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=int(big_endian),
        step=rows.shape[1],
        data=np.ascontiguousarray(rows).reshape(-1),
    )


def info_msg(intrinsics: tuple[float, float, float, float], shape: tuple[int, int], stamp_ns: int) -> Any:
    fx, fy, cx, cy = intrinsics
    k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], np.float64)
    p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], np.float64)
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(stamp_ns),
        height=shape[0],
        width=shape[1],
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k,
        r=np.eye(3).reshape(-1),
        p=p,
        binning_x=0,
        binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


# --------------------------------------------------------------------------------------------
# units: keys, attachments, tokens, images, camera_info, pairing
# --------------------------------------------------------------------------------------------


def test_keys_and_attachment_follow_rmw_zenoh() -> None:
    assert keys.topic_key(0, "/robot1/camera/depth", "sensor_msgs/msg/Image", "*") == (
        "0/robot1/camera/depth/sensor_msgs::msg::dds_::Image_/*"
    )
    assert keys.ros_type_of_dds("vision_msgs::msg::dds_::Detection2DArray_") == DETECTIONS_TYPE
    assert STORE.hash_rihs01("std_msgs/msg/String") == (  # the hash rmw_zenoh's talker shows
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    gid = bytes(range(16))
    data = keys.encode_attachment(7, 1_700_000_000_123_456_789, gid)
    assert len(data) == keys.ATTACHMENT_SIZE == 33 and data[16] == 16
    back = keys.decode_attachment(data)
    assert (back.sequence, back.source_timestamp_ns, back.gid) == (7, 1_700_000_000_123_456_789, gid)
    for bad in (None, data[:-1], data[:16] + b"\x0f" + data[17:]):
        with pytest.raises(ValueError):
            keys.decode_attachment(bad)
    assert keys.qos_string() == "::,:,:,:,,"  # reliable, volatile, keep last 42: all defaults
    assert keys.qos_string(reliable=False, depth=5) == "2::,5:,:,:,,"
    token = keys.liveliness_token(
        domain_id=0,
        zid="abc",
        node_id=0,
        entity_id=3,
        kind="MP",
        namespace="/robot1",
        node="fcm_people",
        topic="/robot1/fcm_people/detections",
        ros_type=DETECTIONS_TYPE,
        type_hash="RIHS01_x",
        qos="::,10:,:,:,,",
    )
    assert token == (
        "@ros2_lv/0/abc/0/3/MP/%/%robot1/fcm_people/%robot1%fcm_people%detections/"
        "vision_msgs::msg::dds_::Detection2DArray_/RIHS01_x/::,10:,:,:,,"
    )
    assert (
        keys.liveliness_token(
            domain_id=2, zid="abc", node_id=1, entity_id=1, kind="NN", namespace="/", node="fcm_people"
        )
        == "@ros2_lv/2/abc/1/1/NN/%/%/fcm_people"
    )


def test_robot_topics_resolve_in_their_namespace(tmp_path: Path) -> None:
    robot = parse_robot("tb4=/robot1", dict(DEFAULT_TOPICS))
    assert robot.depth_topic == "/robot1/camera/camera/aligned_depth_to_color/image_raw"
    assert robot.detections_topic == "/robot1/fcm_people/detections"
    assert parse_robot("r", {**DEFAULT_TOPICS, "color_topic": None}).color_topic is None
    assert parse_robot("r", {**DEFAULT_TOPICS, "depth_topic": "/abs/depth"}).depth_topic == "/abs/depth"
    with pytest.raises(ValueError, match="robot name"):
        parse_robot("a/b", dict(DEFAULT_TOPICS))
    path = tmp_path / "robots.json"
    path.write_text(
        json.dumps({"robots": [{"name": "a", "namespace": "/a", "color_topic": None, "sensor_height": 0.3}]})
    )
    (a,) = robots_from_file(path, dict(DEFAULT_TOPICS))
    assert a.color_topic is None and a.sensor_pose == (0.3, 0.0, 0.0) and a.node_namespace == "/a"
    path.write_text(json.dumps({"robots": [{"name": "a", "colour": "x"}]}))
    with pytest.raises(ValueError, match="unknown keys"):
        robots_from_file(path, dict(DEFAULT_TOPICS))


def test_depth_encodings_per_rep_118() -> None:
    mm = np.array([[0, 1000], [65535, 1234]], np.uint16)
    assert np.array_equal(image_to_depth_mm(image_msg(mm, "16UC1", 1)), mm)
    assert np.array_equal(image_to_depth_mm(image_msg(mm, "16UC1", 1, big_endian=True, pad=3)), mm)
    metres = np.array([[np.nan, 1.0], [np.inf, 1.2344], [-1.0, 0.0]], np.float32)
    assert image_to_depth_mm(image_msg(metres, "32FC1", 1)).tolist() == [[0, 1000], [0, 1234], [0, 0]]
    bgr = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    assert np.array_equal(image_to_rgb(image_msg(bgr, "bgr8", 1, pad=2)), bgr[:, :, ::-1])
    assert np.array_equal(image_to_rgb(image_msg(bgr, "rgb8", 1)), bgr)
    with pytest.raises(RosImageError, match="not a depth image"):
        image_to_depth_mm(image_msg(bgr, "bgr8", 1))
    with pytest.raises(RosImageError, match="not supported"):
        image_to_rgb(image_msg(mm, "16UC1", 1))
    short = image_msg(mm, "16UC1", 1)
    short.data = short.data[:-1]
    with pytest.raises(RosImageError, match="bytes of data"):
        image_to_depth_mm(short)
    intrinsics, shape = camera_info_intrinsics(info_msg((600.0, 601.0, 320.5, 240.5), (480, 640), 1))
    assert intrinsics == (600.0, 601.0, 320.5, 240.5) and shape == (480, 640)
    with pytest.raises(RosImageError, match="not calibrated"):
        camera_info_intrinsics(info_msg((0.0, 0.0, 0.0, 0.0), (480, 640), 1))


def test_pairs_by_stamp_within_the_slop() -> None:
    drops: list[tuple[str, str]] = []
    sync: ApproximateSync[str] = ApproximateSync(5, on_drop=lambda item, why: drops.append((item, why)))
    assert sync.push_primary(100, "d100") == []  # no colour yet
    assert sync.push_secondary(100, "c100") == [(100, "d100", "c100")]  # equal stamps: at once
    assert sync.push_secondary(131, "c131") == []
    assert sync.push_primary(133, "d133") == []  # a later colour could be nearer
    assert sync.push_secondary(164, "c164") == [(133, "d133", "c131")]
    assert sync.push_primary(150, "d150") == []  # nothing within 5 of 150 and c164 > 155
    assert ("d150", "unmatched") in drops
    assert sync.push_primary(120, "late") == [] and ("late", "late") in drops
    assert sync.push_primary(166, "d166") == []  # c164 is within the slop, a later colour may be nearer
    assert sync.push_secondary(170, "c170") == [(166, "d166", "c164")]
    small: ApproximateSync[int] = ApproximateSync(0, queue_size=2)
    for i in range(5):
        small.push_primary(i, i)
    assert small.pending() == (2, 0)


# --------------------------------------------------------------------------------------------
# the front end on real Zenoh sessions
# --------------------------------------------------------------------------------------------


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Recorder(ServiceMetrics):
    def __init__(self) -> None:
        super().__init__()
        self.errors: list[tuple[str, str]] = []

    def error(self, robot: str, reason: str) -> None:
        self.errors.append((robot, reason))
        super().error(robot, reason)


@pytest.fixture(scope="module")
def detector() -> Any:
    return load_detector()


@pytest.fixture(scope="module")
def service(detector: Any) -> Iterator[tuple[str, Ros2Front, Recorder]]:
    endpoint = free_endpoint()
    metrics = Recorder()
    options = front_options(endpoint, floor_tracking=False)
    robots = (
        parse_robot("tb4=/robot1", dict(DEFAULT_TOPICS)),
        parse_robot("bare=/robot2", {**DEFAULT_TOPICS, "color_topic": None}),  # depth only
    )
    with ZenohFront(detector, options, metrics) as front:
        assert front.session is not None
        ros2_options = replace(Ros2Options.from_settings(Settings(ros2_slop_s=0.01)), robots=robots)
        board = LiveBoard()  # the live view's board, fed as the service feeds it
        ros2 = Ros2Front(front.session, detector, ros2_options, metrics, live=board)
        try:
            with ros2:
                yield endpoint, ros2, metrics
        finally:
            board.close()


@pytest.fixture(scope="module")
def robot(service: tuple[str, Ros2Front, Recorder]) -> Iterator[zenoh.Session]:
    conf = zenoh_config(mode="peer", connect=[service[0]], overrides=NO_SCOUTING)
    with zenoh.open(conf) as session:
        yield session


class Topic:
    """A subscription to one of the service's output topics: (payload, attachment) pairs."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.queue: queue.Queue[tuple[bytes, bytes | None]] = queue.Queue()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        att = sample.attachment
        self.queue.put((sample.payload.to_bytes(), None if att is None else att.to_bytes()))

    def next(self, timeout: float = WAIT) -> tuple[bytes, bytes | None]:
        try:
            return self.queue.get(timeout=timeout)
        except queue.Empty:
            raise AssertionError(f"no message within {timeout} s") from None


def publish(session: zenoh.Session, topic: str, msg: Any, sequence: int, gid: bytes = b"\x01" * 16) -> None:
    key = keys.topic_key(0, topic, msg.__msgtype__, STORE.hash_rihs01(msg.__msgtype__))
    session.put(key, encode(msg, STORE), attachment=keys.encode_attachment(sequence, time.time_ns(), gid))


def wait_for_subscribers(session: zenoh.Session, topic: str) -> None:
    """The service's subscription token on ``topic``: its subscriber is declared (graph as ROS sees it)."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        replies = list(session.liveliness().get("@ros2_lv/0/*/*/*/MS/**", timeout=2.0))
        if any(keys.mangle(topic) in str(r.ok.key_expr) for r in replies if r.ok is not None):
            return
        time.sleep(0.05)
    raise AssertionError(f"no subscription token for {topic}")


def expected(detector: Any, frame_id: str) -> dict[str, Any]:
    frame = office_frame(frame_id)
    return detection_to_dict(detector.detect(frame))


def check_detections(array: Any, want: dict[str, Any]) -> None:
    humans = [d for d in want["domains"] if d["is_human"]]
    assert len(array.detections) == len(humans)
    for det, d in zip(array.detections, humans, strict=True):
        x0, _, x1, _ = d["bbox"]
        assert det.id == str(d["id"]) and det.results[0].hypothesis.class_id == "person"
        assert det.results[0].hypothesis.score == pytest.approx(d["human"])
        assert (det.bbox.center.position.x, det.bbox.size_x) == ((x0 + x1) / 2, x1 - x0 + 1)
        assert det.results[0].pose.pose.position.z == pytest.approx(d["centroid_m"][2])
        assert det.header == array.header


def test_camera_topics_in_detections_out(
    service: tuple[str, Ros2Front, Recorder],
    robot: zenoh.Session,
    detector: Any,
    caplog: pytest.LogCaptureFixture,
) -> None:
    _, ros2, metrics = service
    cfg = ros2.robots["tb4"].config
    wait_for_subscribers(robot, cfg.depth_topic)
    frame = office_frame()
    hashes = {t: STORE.hash_rihs01(t) for t in (DETECTIONS_TYPE, DOMAINS_TYPE)}
    # an rmw_zenoh subscriber's exact keys (the type hash of vision_msgs 4.x), not a wildcard
    dets = Topic(robot, keys.topic_key(0, cfg.detections_topic, DETECTIONS_TYPE, hashes[DETECTIONS_TYPE]))
    doms = Topic(robot, keys.topic_key(0, cfg.domains_topic, DOMAINS_TYPE, hashes[DOMAINS_TYPE]))
    stamp = 1_700_000_000_250_000_000
    depth = image_msg(frame.depth, "16UC1", stamp)
    colour = image_msg(np.ascontiguousarray(frame.color[:, :, ::-1]), "bgr8", stamp + 2_000_000)

    with caplog.at_level(logging.WARNING, logger="service.ros2.front"):
        for i in range(3):  # before any camera_info: dropped, logged once
            publish(robot, cfg.depth_topic, image_msg(frame.depth, "16UC1", stamp - 10**9 + i), i + 1)
        deadline = time.monotonic() + WAIT
        while metrics.errors.count(("tb4", "no_camera_info")) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert metrics.errors.count(("tb4", "no_camera_info")) == 3
    assert sum("no camera_info" in r.getMessage() for r in caplog.records) == 1
    assert dets.queue.empty()

    publish(robot, cfg.camera_info_topic, info_msg(OFFICE_INTRINSICS.as_tuple(), frame.shape, stamp), 1)
    time.sleep(0.2)  # camera_info is its own subscription: let it land before the images
    publish(robot, cfg.depth_topic, depth, 10)
    publish(robot, cfg.color_topic, colour, 1)  # 2 ms later, within the 10 ms slop
    publish(robot, cfg.color_topic, image_msg(frame.color, "rgb8", stamp + 40_000_000), 2)  # settles the pair

    payload, attachment = dets.next()
    assert attachment is not None and len(attachment) == 33
    att = keys.decode_attachment(attachment)
    assert att.sequence == 1 and abs(att.source_timestamp_ns - time.time_ns()) < 60 * 10**9
    array = decode(payload, DETECTIONS_TYPE, STORE)
    full = decode(doms.next()[0], DOMAINS_TYPE, STORE)
    want = expected(detector, f"{stamp // 10**9}.{stamp % 10**9:09d}")
    assert array.header.frame_id == "camera_color_optical_frame"
    assert (array.header.stamp.sec, array.header.stamp.nanosec) == divmod(stamp, 10**9)
    check_detections(array, want)
    assert full.frame_id == want["frame_id"] and (full.height, full.width) == frame.shape
    assert len(full.domains) == len(want["domains"])
    for got, d in zip(full.domains, want["domains"], strict=True):
        assert [got.x0, got.y0, got.x1, got.y1] == d["bbox"] and got.human == pytest.approx(d["human"])
        assert got.contour.reshape(-1, 2).tolist() == d["contour"]
        assert got.is_human == d["is_human"] and got.pixel_count == d["pixel_count"]
    assert full.floor_source == want["floor"]["source"]

    # colour falls silent: after color_timeout_s depth is detected alone
    time.sleep(1.1)
    publish(robot, cfg.depth_topic, image_msg(frame.depth, "16UC1", stamp + 10**9), 11)
    later = decode(doms.next()[0], DOMAINS_TYPE, STORE)
    assert ros2.robots["tb4"].depth_alone and all(not d.targets for d in later.domains)
    assert keys.decode_attachment(dets.next()[1]).sequence == 2

    # the graph as `ros2 node list` / `ros2 topic info` read it
    tokens = [
        str(r.ok.key_expr) for r in robot.liveliness().get("@ros2_lv/0/**", timeout=2.0) if r.ok is not None
    ]
    zid = str(ros2.session.zid())
    assert f"@ros2_lv/0/{zid}/0/0/NN/%/%robot1/fcm_people" in tokens
    assert any(
        t.startswith(f"@ros2_lv/0/{zid}/0/")
        and "/MP/" in t
        and keys.mangle(cfg.detections_topic) in t
        and t.endswith(f"vision_msgs::msg::dds_::Detection2DArray_/{hashes[DETECTIONS_TYPE]}/::,10:,:,:,,")
        for t in tokens
    )

    # the service passes its live view's board to the ROS 2 front end, as to the Zenoh one
    deadline = time.monotonic() + WAIT
    while not any(s.robot == "tb4" for s in ros2.live.snapshots()) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert any(s.robot == "tb4" for s in ros2.live.snapshots())


def wait_for_camera_info(ros2: Ros2Front, name: str, shape: tuple[int, int]) -> None:
    """Until the front end holds ``name``'s camera_info for images of ``shape``."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        robot = ros2.robots[name]
        if robot.intrinsics is not None and tuple(robot.info_shape) == tuple(shape):
            return
        time.sleep(0.01)
    raise AssertionError(f"no camera_info of {shape} for {name} within {WAIT} s")


def test_bad_input_is_logged_never_fatal(
    service: tuple[str, Ros2Front, Recorder], robot: zenoh.Session, detector: Any
) -> None:
    _, ros2, metrics = service
    cfg = ros2.robots["bare"].config
    wait_for_subscribers(robot, cfg.depth_topic)
    frame = office_frame()
    dets = Topic(robot, keys.topic_key(0, cfg.detections_topic, DETECTIONS_TYPE, "*"))
    stamp = 1_700_000_100_000_000_000
    publish(robot, cfg.camera_info_topic, info_msg(OFFICE_INTRINSICS.as_tuple(), frame.shape, stamp), 1)
    wait_for_camera_info(ros2, "bare", frame.shape)  # else a depth image could come first
    key = keys.topic_key(
        0, cfg.depth_topic, "sensor_msgs/msg/Image", "TypeHashNotSupported"
    )  # a Humble robot
    robot.put(key, b"\x00\x01\x00\x00garbage")  # malformed CDR, no attachment
    time.sleep(0.2)
    publish(robot, cfg.depth_topic, image_msg(frame.color, "rgb8", stamp), 2)  # wrong encoding for depth
    # one at a time: a robot's newest pair replaces a pending one (latest wins)
    deadline = time.monotonic() + WAIT
    while ("bare", "bad_encoding") not in set(metrics.errors) and time.monotonic() < deadline:
        time.sleep(0.01)
    publish(
        robot, cfg.depth_topic, image_msg(frame.depth[:100], "16UC1", stamp + 1), 3
    )  # not camera_info's size
    deadline = time.monotonic() + WAIT
    want = {("bare", "bad_message"), ("bare", "bad_encoding"), ("bare", "size_mismatch")}
    while not want <= set(metrics.errors) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert want <= set(metrics.errors)
    assert dets.queue.empty()
    # then a good frame still gets its detections: the person
    person = person_frame()
    publish(robot, cfg.camera_info_topic, info_msg(person.intrinsics.as_tuple(), person.shape, stamp), 5)
    wait_for_camera_info(ros2, "bare", person.shape)
    publish(robot, cfg.depth_topic, image_msg(person.depth, "16UC1", stamp + 10**9), 4)
    array = decode(dets.next()[0], DETECTIONS_TYPE, STORE)
    frame_id = f"{(stamp + 10**9) // 10**9}.{(stamp + 10**9) % 10**9:09d}"
    want = detection_to_dict(
        detector.detect(
            Frame(depth=person.depth, intrinsics=Intrinsics(*person.intrinsics), frame_id=frame_id)
        )
    )
    assert any(d["is_human"] for d in want["domains"])
    check_detections(array, want)


def test_robots_are_discovered_from_liveliness(detector: Any) -> None:
    endpoint = free_endpoint()
    options = front_options(endpoint, floor_tracking=False)
    with (
        ZenohFront(detector, options) as front,
        zenoh.open(zenoh_config(mode="peer", connect=[endpoint], overrides=NO_SCOUTING)) as peer,
    ):
        assert front.session is not None
        camera = keys.liveliness_token(
            domain_id=0,
            zid=str(peer.zid()),
            node_id=0,
            entity_id=5,
            kind="MP",
            namespace="/robot3/camera",
            node="camera",
            topic="/robot3/" + DEFAULT_TOPICS["depth_topic"],
            ros_type="sensor_msgs/msg/Image",
            type_hash=STORE.hash_rihs01("sensor_msgs/msg/Image"),
            qos="2::,5:,:,:,,",
        )
        token = peer.liveliness().declare_token(camera)
        discover = Ros2Options.from_settings(Settings(ros2_discover=True))
        with Ros2Front(front.session, detector, discover) as ros2:
            deadline = time.monotonic() + WAIT
            while "robot3" not in ros2.robots and time.monotonic() < deadline:
                time.sleep(0.02)
            assert ros2.robots["robot3"].config.detections_topic == "/robot3/fcm_people/detections"
        token.undeclare()


def test_settings_and_serve_flags() -> None:
    from service.cli import build_parser

    settings = Settings(ros2="tb4=/robot1,tb5", ros2_color_topic="", zenoh_enabled=True)
    opts = Ros2Options.from_settings(settings)
    assert [r.name for r in opts.robots] == ["tb4", "tb5"] and opts.robots[0].color_topic is None
    assert settings.ros2_enabled and not Settings().ros2_enabled
    with pytest.raises(ValueError, match="drop --no-zenoh"):
        Settings(ros2=["tb4"], zenoh_enabled=False)
    args = build_parser().parse_args(["serve", "--ros2", "a=/x", "--ros2", "b", "--ros2-domain-id", "3"])
    assert args.ros2 == ["a=/x", "b"] and args.ros2_domain_id == 3 and args.ros2_discover is None


def test_serve_runs_the_ros2_front_end(tmp_path: Path) -> None:
    from servers import ServeProcess, zenoh_config_file

    args = [
        "--listen",
        free_endpoint(),
        "--config",
        str(zenoh_config_file(tmp_path)),
        "--ros2",
        "tb4=/robot1",
    ]
    with ServeProcess(args) as server:
        pass
    assert server.returncode == 0, server.output
    assert "ROS 2 robot tb4: depth /robot1/camera/camera/aligned_depth_to_color/image_raw" in server.output
    assert "0/robot1/fcm_people/detections/vision_msgs::msg::dds_::Detection2DArray_/RIHS01_" in server.output
    assert "ROS 2 front end closed" in server.output
