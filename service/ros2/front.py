"""The ROS 2 front end: camera topics in over rmw_zenoh, detections out as ROS 2 messages.

For every robot (:mod:`service.ros2.config`) the front end, on the service's own Zenoh session
(opened by :class:`service.zenoh_front.ZenohFront`):

1. subscribes to the depth image, the optional registered colour image and the camera_info
   topics on their rmw_zenoh keys (any type hash: Humble and later);
2. keeps the robot's latest ``CameraInfo``: its ``K`` gives the intrinsics.  Until one has
   arrived no frame is detected (intrinsics are never guessed): the depth images are dropped
   and counted (metrics reason ``no_camera_info``) and the service logs it once per robot;
3. pairs depth and colour by header stamp within ``slop`` (:class:`client.ros_images.
   ApproximateSync`, message_filters' ApproximateTime for two streams).  When the colour stream
   is silent for ``color_timeout_s`` while depth flows, depth frames are detected alone (no
   target membership) and that is logged once, until colour comes back;
4. hands the pair to the robot's latest-frame-wins slot (:class:`service.zenoh_front.
   LatestFrameSlots`: one pending frame per robot, older ones dropped and counted); worker
   threads detect it through :func:`service.pipeline.run_detection` (the seam HTTP and
   Zenoh use: the same detector, detection processes, recent frames and floor tracking);
5. publishes a ``vision_msgs/msg/Detection2DArray`` and a ``fcm_people_msgs/msg/
   PersonDomainArray`` (:mod:`service.ros2.messages`) on the robot's output topics, with the
   rmw_zenoh attachment, and announces a node (``fcm_people`` in the robot's namespace), its
   publishers and subscriptions with liveliness tokens (:mod:`service.ros2.keys`).

Zenoh callbacks copy the payload and decode the CDR header (a view, ~0.03 ms for a VGA image);
pixel conversion and detection happen in the workers.  Bad input -- malformed CDR, an
unsupported encoding, an image whose data does not fill ``height * step``, a camera_info whose
size differs from the depth image, colour of another size than depth -- is logged (once per
robot and reason until it changes) and counted with ``metrics.error(robot, reason)``, never
raised: reasons ``bad_message``, ``bad_encoding``, ``bad_camera_info``, ``size_mismatch``,
``bad_frame`` and ``internal``.

With ``discover``, robots are also found from the graph's liveliness tokens: any publisher of
``sensor_msgs/msg/Image`` on ``<namespace>/<depth topic>`` (the settings' relative depth topic)
becomes a robot named after its namespace (``/robot1`` -> ``robot1``, the root -> ``ros2``).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from client.ros_images import (
    ApproximateSync,
    RosImageError,
    camera_info_intrinsics,
    image_to_depth_mm,
    image_to_rgb,
    stamp_ns,
)
from service.core.detector import Detector
from service.core.frame import FloorPlane, Frame, FrameError, Intrinsics
from service.errors import fault_of
from service.pipeline import run_detection
from service.ros2 import keys
from service.ros2.config import Ros2Options, Ros2Robot
from service.ros2.messages import (
    CAMERA_INFO_TYPE,
    DETECTIONS_TYPE,
    DOMAINS_TYPE,
    IMAGE_TYPE,
    decode,
    detection_messages,
    encode,
    typestore,
)
from service.targets import FixedDetector, TargetRegistry
from service.zenoh_front import LatestFrameSlots, Offer

__all__ = ["Ros2Front"]

log = logging.getLogger(__name__)

_SENSOR_QOS = keys.qos_string(reliable=False, depth=5)  # what image_transport subscribers ask for
_RESULT_QOS = keys.qos_string(depth=10)


@dataclass
class _Pending:
    depth: Any  # sensor_msgs/Image
    color: Any | None
    stamp: int
    intrinsics: tuple[float, float, float, float]
    info_shape: tuple[int, int]
    received: float


@dataclass
class _Publisher:
    publisher: Any
    gid: bytes
    sequence: int = 0


@dataclass
class _Robot:
    config: Ros2Robot
    node_id: int
    sync: ApproximateSync[Any] | None
    lock: threading.Lock = field(default_factory=threading.Lock)
    intrinsics: tuple[float, float, float, float] | None = None
    info_shape: tuple[int, int] = (0, 0)
    last_color: float | None = None
    first_depth: float | None = None
    depth_alone: bool = False
    reported: dict[str, str] = field(default_factory=dict)  # reason -> last message logged
    entities: list[Any] = field(default_factory=list)  # subscribers and tokens
    publishers: dict[str, _Publisher] = field(default_factory=dict)


class Ros2Front:
    """Subscriptions, workers and publishers of the ROS 2 robots, on an open Zenoh session.

    Parameters
    ----------
    session : zenoh.Session
        The service's session (``ZenohFront.session``); the front end never closes it.
    source : TargetRegistry or Detector
        As :class:`service.zenoh_front.ZenohFront` takes it: a registry is read once per frame
        (and keeps the recent frames), a detector is used as it is.
    options : Ros2Options
    metrics : ServiceMetrics, optional
    processes, floors
        As :class:`service.zenoh_front.ZenohFront` takes them (its ``floors`` can be shared).
    """

    def __init__(
        self,
        session: zenoh.Session,
        source: TargetRegistry | Detector,
        options: Ros2Options,
        metrics: Any = None,
        *,
        processes: Any = None,
        floors: Any = None,
        live: Any = None,
    ) -> None:
        self.session = session
        self.live = live  # service.live.LiveBoard: each robot's latest frame for the live view
        self._source = source if isinstance(source, TargetRegistry) else FixedDetector(source)
        self.options = options
        self.metrics = metrics
        self.processes = processes
        self.floors = floors
        self.store = typestore(options.distro)
        self.type_hashes = {
            t: (keys.HUMBLE_TYPE_HASH if options.distro == "humble" else self.store.hash_rihs01(t))
            for t in (DETECTIONS_TYPE, DOMAINS_TYPE, IMAGE_TYPE, CAMERA_INFO_TYPE)
        }
        self.zid = str(session.zid())
        self.robots: dict[str, _Robot] = {}
        self._slots = LatestFrameSlots(max(options.max_robots, len(options.robots)))
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._discovery: Any = None
        self._discovered: dict[str, str] = {}  # namespace -> robot name
        self.stats: dict[str, int] = {"frames": 0, "published": 0, "dropped": 0}

    @property
    def detector(self) -> Detector:
        """The detector the next frame is detected with."""
        return self._source.detector

    # -- life cycle --------------------------------------------------------------------------

    def start(self) -> Ros2Front:
        for robot in self.options.robots:
            self.add_robot(robot)
        for i in range(self.options.workers):
            thread = threading.Thread(target=self._worker, name=f"ros2-frames-{i}", daemon=True)
            thread.start()
            self._threads.append(thread)
        if self.options.discover:
            key = f"@ros2_lv/{self.options.domain_id}/**"
            self._discovery = self.session.liveliness().declare_subscriber(key, self._on_token, history=True)
        log.info(
            "ROS 2 front end up: domain %d, %s, robots: %s%s",
            self.options.domain_id,
            self.options.distro,
            ", ".join(self.robots) or "none yet",
            " (discovering)" if self.options.discover else "",
        )
        return self

    def close(self, timeout: float = 5.0) -> None:
        """Undeclare everything and stop the workers (the session stays open); idempotent."""
        with self._lock:
            if self._closing.is_set():
                return
            self._closing.set()
            entities = [self._discovery] if self._discovery is not None else []
            for robot in self.robots.values():
                entities += robot.entities + [p.publisher for p in robot.publishers.values()]
            self._discovery = None
        for entity in entities:
            try:
                entity.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._slots.close()
        deadline = time.monotonic() + timeout
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        log.info("ROS 2 front end closed")

    def __enter__(self) -> Ros2Front:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- robots ------------------------------------------------------------------------------

    def _key(self, topic: str, ros_type: str) -> str:
        return keys.topic_key(self.options.domain_id, topic, ros_type, "*")

    def add_robot(self, config: Ros2Robot) -> None:
        """Subscribe to a robot's camera topics, declare its publishers and tokens."""
        with self._lock:
            if self._closing.is_set() or config.name in self.robots:
                return
            sync: ApproximateSync[Any] | None = None
            if config.color_topic is not None:
                name = config.name

                def on_drop(item: Any, reason: str) -> None:
                    self._dropped(name, reason)

                sync = ApproximateSync(round(self.options.slop_s * 1e9), on_drop=on_drop)
            robot = _Robot(config, node_id=len(self.robots), sync=sync)
            self.robots[config.name] = robot
        opts, session = self.options, self.session
        ns, node = config.node_namespace, opts.node_name
        entity_id = 0

        def token(
            kind: str, topic: str | None = None, ros_type: str | None = None, qos: str | None = None
        ) -> str:
            nonlocal entity_id
            entity_id += 1
            return keys.liveliness_token(
                domain_id=opts.domain_id,
                zid=self.zid,
                node_id=robot.node_id,
                entity_id=robot.node_id if kind == "NN" else entity_id,
                kind=kind,
                namespace=ns,
                node=node,
                topic=topic,
                ros_type=ros_type,
                type_hash=None if ros_type is None else self.type_hashes[ros_type],
                qos=qos,
            )

        liveliness = session.liveliness()
        robot.entities.append(liveliness.declare_token(token("NN")))
        subscriptions: list[tuple[str, str, Callable[[zenoh.Sample], None]]] = [
            (config.depth_topic, IMAGE_TYPE, lambda s: self._on_depth(robot, s)),
            (config.camera_info_topic, CAMERA_INFO_TYPE, lambda s: self._on_info(robot, s)),
        ]
        if config.color_topic is not None:
            subscriptions.append((config.color_topic, IMAGE_TYPE, lambda s: self._on_color(robot, s)))
        for topic, ros_type, callback in subscriptions:
            robot.entities.append(session.declare_subscriber(self._key(topic, ros_type), callback))
            robot.entities.append(liveliness.declare_token(token("MS", topic, ros_type, _SENSOR_QOS)))
        for name, topic, ros_type in (
            ("detections", config.detections_topic, DETECTIONS_TYPE),
            ("domains", config.domains_topic, DOMAINS_TYPE),
        ):
            announced = token("MP", topic, ros_type, _RESULT_QOS)
            key = keys.topic_key(opts.domain_id, topic, ros_type, self.type_hashes[ros_type])
            publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            robot.publishers[name] = _Publisher(publisher, keys.gid_of(announced))
            robot.entities.append(liveliness.declare_token(announced))
        log.info(
            "ROS 2 robot %s: depth %s, colour %s, camera_info %s -> %s",
            config.name,
            config.depth_topic,
            config.color_topic or "none",
            config.camera_info_topic,
            ", ".join(str(p.publisher.key_expr) for p in robot.publishers.values()),
        )

    def _on_token(self, sample: zenoh.Sample) -> None:
        """A liveliness token: a new depth publisher in some namespace becomes a robot."""
        try:
            if sample.kind != zenoh.SampleKind.PUT or self._closing.is_set():
                return
            parts = str(sample.key_expr).split("/")
            if len(parts) < 13 or parts[5] != "MP" or keys.ros_type_of_dds(parts[10]) != IMAGE_TYPE:
                return
            topic = parts[9].replace("%", "/")
            suffix = "/" + str(self.options.topics["depth_topic"]).strip("/")
            if str(self.options.topics["depth_topic"]).startswith("/") or not topic.endswith(suffix):
                return
            namespace = topic[: -len(suffix)] or "/"
            with self._lock:
                if namespace in self._discovered or any(
                    r.config.namespace.strip("/") == namespace.strip("/") for r in self.robots.values()
                ):
                    return
                if len(self.robots) >= self.options.max_robots:
                    log.warning("ROS 2 discovery: %s ignored, already %d robots", namespace, len(self.robots))
                    return
                name = namespace.strip("/").replace("/", "_") or "ros2"
                self._discovered[namespace] = name
            # declaring inside a zenoh callback is allowed; it runs once per robot
            self.add_robot(self.options.robot(name, namespace))
        except Exception:
            log.exception("ROS 2 discovery failed on %s", sample.key_expr)

    # -- callbacks (zenoh threads) ----------------------------------------------------------

    def _report(self, robot: _Robot, reason: str, message: str, *, level: int = logging.ERROR) -> None:
        """Count an error and log it once per robot and reason until its message changes."""
        if self.metrics is not None:
            self.metrics.error(robot.config.name, reason)
        with robot.lock:
            if robot.reported.get(reason) == message:
                return
            robot.reported[reason] = message
        log.log(
            level,
            "ROS 2 robot %s: %s",
            robot.config.name,
            message,
            extra={"robot": robot.config.name, "reason": reason},
        )

    def _dropped(self, name: str, reason: str) -> None:
        self.stats["dropped"] += 1
        if self.metrics is not None:
            self.metrics.frame_dropped(name)

    def _decode(self, robot: _Robot, sample: zenoh.Sample, msgtype: str, what: str) -> Any | None:
        data = sample.payload.to_bytes()
        if len(data) > self.options.max_frame_bytes:
            self._report(
                robot,
                "bad_message",
                f"{what}: {len(data)} bytes exceed the limit of {self.options.max_frame_bytes}",
            )
            return None
        try:
            return decode(data, msgtype, self.store)
        except ValueError as exc:
            self._report(robot, "bad_message", f"{what} on {sample.key_expr}: {exc}")
            return None

    def _on_info(self, robot: _Robot, sample: zenoh.Sample) -> None:
        try:
            msg = self._decode(robot, sample, CAMERA_INFO_TYPE, "camera_info")
            if msg is None:
                return
            try:
                intrinsics, shape = camera_info_intrinsics(msg)
            except RosImageError as exc:
                self._report(robot, "bad_camera_info", str(exc))
                return
            with robot.lock:
                first = robot.intrinsics is None
                changed = robot.intrinsics != intrinsics or robot.info_shape != shape
                robot.intrinsics, robot.info_shape = intrinsics, shape
                robot.reported.pop("bad_camera_info", None)
            if first or changed:
                log.info(
                    "ROS 2 robot %s: camera_info %d x %d, fx %.2f fy %.2f cx %.2f cy %.2f",
                    robot.config.name,
                    shape[1],
                    shape[0],
                    *intrinsics,
                )
        except Exception:
            log.exception("ROS 2 camera_info callback failed")

    def _on_color(self, robot: _Robot, sample: zenoh.Sample) -> None:
        try:
            msg = self._decode(robot, sample, IMAGE_TYPE, "colour image")
            if msg is None or robot.sync is None:
                return
            with robot.lock:
                robot.last_color = time.monotonic()
                if robot.depth_alone:
                    robot.depth_alone = False
                    log.info(
                        "ROS 2 robot %s: colour is back on %s", robot.config.name, robot.config.color_topic
                    )
                pairs = robot.sync.push_secondary(stamp_ns(msg.header), msg)
            for stamp, depth, color in pairs:
                self._offer(robot, depth, color, stamp)
        except Exception:
            log.exception("ROS 2 colour callback failed")

    def _on_depth(self, robot: _Robot, sample: zenoh.Sample) -> None:
        try:
            name = robot.config.name
            if self.metrics is not None:
                self.metrics.frame_received(name)
            self.stats["frames"] += 1
            msg = self._decode(robot, sample, IMAGE_TYPE, "depth image")
            if msg is None:
                return
            stamp = stamp_ns(msg.header)
            now = time.monotonic()
            with robot.lock:
                if robot.first_depth is None:
                    robot.first_depth = now
                if robot.intrinsics is None:
                    missing = True
                else:
                    missing = False
                    if robot.sync is None:
                        pairs: list[tuple[int, Any, Any]] = [(stamp, msg, None)]
                    else:
                        pairs = robot.sync.push_primary(stamp, msg)
                        silent_since = robot.last_color if robot.last_color is not None else robot.first_depth
                        if now - silent_since > self.options.color_timeout_s:
                            if not robot.depth_alone:
                                robot.depth_alone = True
                                log.warning(
                                    "ROS 2 robot %s: no colour on %s for %.1f s: detecting depth alone "
                                    "(no target membership) until it comes",
                                    name,
                                    robot.config.color_topic,
                                    self.options.color_timeout_s,
                                )
                            pairs += [(s, d, None) for s, d in robot.sync.take_primary_alone()]
            if missing:
                self._dropped(name, "no_camera_info")
                self._report(
                    robot,
                    "no_camera_info",
                    f"no camera_info on {robot.config.camera_info_topic} yet: depth images are dropped "
                    "until one arrives (intrinsics are never guessed)",
                    level=logging.WARNING,
                )
                return
            for s, depth, color in pairs:
                self._offer(robot, depth, color, s)
        except Exception:
            log.exception("ROS 2 depth callback failed")

    def _offer(self, robot: _Robot, depth: Any, color: Any | None, stamp: int) -> None:
        with robot.lock:
            assert robot.intrinsics is not None
            pending = _Pending(depth, color, stamp, robot.intrinsics, robot.info_shape, time.perf_counter())
        outcome = self._slots.offer(robot.config.name, pending)
        if outcome is Offer.REPLACED:
            self._dropped(robot.config.name, "replaced")
        elif outcome is Offer.REFUSED:
            self._report(robot, "too_many_robots", "too many robots hold a frame slot; frame dropped")

    # -- workers -----------------------------------------------------------------------------

    def _worker(self) -> None:
        while True:
            got = self._slots.take()
            if got is None:
                return
            name, pending = got
            robot = self.robots[name]
            try:
                self._process(robot, pending)
            except Exception:
                log.exception("ROS 2 frame worker: unexpected error", extra={"robot": name})
                if self.metrics is not None:
                    self.metrics.error(name, "internal")
            finally:
                self._slots.done(name)

    def _frame(self, robot: _Robot, pending: _Pending) -> Frame:
        """The ``Frame`` of a pending pair; raises ``RosImageError`` with the reason's code."""
        depth = image_to_depth_mm(pending.depth)
        if depth.shape != pending.info_shape:
            raise _Bad(
                "size_mismatch",
                f"camera_info describes {pending.info_shape[1]} x {pending.info_shape[0]} pixels but the "
                f"depth image on {robot.config.depth_topic} has {depth.shape[1]} x {depth.shape[0]}: dropped "
                "(is the camera_info topic the depth image's?)",
            )
        color = None
        if pending.color is not None:
            try:
                color = image_to_rgb(pending.color)
            except RosImageError as exc:
                self._report(robot, "bad_encoding", f"{exc}: detecting depth alone")
            else:
                if color.shape[:2] != depth.shape:
                    self._report(
                        robot,
                        "size_mismatch",
                        f"colour on {robot.config.color_topic} is {color.shape[1]} x {color.shape[0]}, depth "
                        f"{depth.shape[1]} x {depth.shape[0]}: colour must be registered to depth "
                        "(aligned_depth_to_color); detecting depth alone",
                    )
                    color = None
        floor = None
        if robot.config.sensor_pose is not None:
            floor = FloorPlane.from_sensor_pose(*robot.config.sensor_pose)
        sec, nsec = divmod(pending.stamp, 1_000_000_000)
        return Frame(
            depth=depth,
            intrinsics=Intrinsics(*pending.intrinsics),
            color=color,
            floor=floor,
            frame_id=f"{sec}.{nsec:09d}",
            timestamp=pending.stamp / 1e9,
        )

    def _process(self, robot: _Robot, pending: _Pending) -> None:
        name = robot.config.name
        try:
            frame = self._frame(robot, pending)
        except _Bad as exc:
            self._report(robot, exc.code, exc.message)
            return
        except RosImageError as exc:
            self._report(robot, "bad_encoding", f"{exc}; frame dropped")
            return
        except FrameError as exc:
            self._report(robot, "bad_frame", f"{exc}; frame dropped")
            return
        source = self._source
        try:
            outcome = run_detection(
                lambda: frame,
                name,
                detector=source.detector,  # read once: an enrolment may swap it
                recent=source.recent,
                processes=self.processes,
                max_bytes=self.options.max_frame_bytes,
                max_pixels=self.options.max_frame_pixels,
                floors=self.floors,
            )
        except Exception as exc:  # the service's one mapping to an error code
            fault = fault_of(exc)
            if fault is None:
                raise
            self._report(robot, fault.code, f"{fault.message}; frame dropped")
            return
        if self.live is not None:  # stores references, never waits
            self.live.offer(name, lambda: frame, outcome.result)
        result = json.loads(outcome.result)
        header = pending.depth.header
        detections, domains = detection_messages(
            result, stamp_ns=pending.stamp, frame_id=str(header.frame_id), shape=frame.shape, store=self.store
        )
        now_ns = time.time_ns()
        for key, msg in (("detections", detections), ("domains", domains)):
            self._put(robot.publishers[key], encode(msg, self.store), now_ns)
        self.stats["published"] += 1
        if self.metrics is not None:
            waited = (time.perf_counter() - pending.received) * 1000.0
            self.metrics.result_published(name, {**outcome.timings, "zenoh_wait_ms": waited})

    def _put(self, publisher: _Publisher, payload: bytes, now_ns: int) -> None:
        publisher.sequence += 1
        attachment = keys.encode_attachment(publisher.sequence, now_ns, publisher.gid)
        try:
            publisher.publisher.put(payload, attachment=attachment)
        except zenoh.ZError:
            if not self._closing.is_set():
                raise


class _Bad(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code, self.message = code, message
