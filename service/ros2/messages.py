"""ROS 2 message types: the camera messages read, the detection messages written (CDR).

Everything goes through one ``rosbags`` typestore per ROS distribution (:func:`typestore`):
``sensor_msgs``, ``std_msgs`` and ``geometry_msgs`` come with ``rosbags``; ``vision_msgs``
(not in its stores) and this project's ``fcm_people_msgs`` are registered from the message
definitions below.  Payloads are CDR with the 4-byte encapsulation header (little endian), as
rmw_zenoh and rosbag2 carry them.

What is published (see ``docs/ros2.md``)
----------------------------------------
``vision_msgs/msg/Detection2DArray`` (vision_msgs 4.x, Humble and later), one per detected
frame, ``header`` = the depth image's header (its stamp and optical frame).  One
``Detection2D`` per domain judged human: ``id`` the domain id (per frame, not a track),
``bbox`` centre and size in depth-image pixels (the inclusive box ``[x0, y0, x1, y1]`` has
centre ``((x0 + x1) / 2, (y0 + y1) / 2)`` and size ``(x1 - x0 + 1, y1 - y0 + 1)``), and
``results``: ``class_id "person"`` with the human membership as ``score`` and the domain's
mean 3D point (metres, camera optical frame) as ``pose.pose.position``; then, for every loaded
target that scored the domain, ``class_id "target/<name>"`` with its membership as score.

``fcm_people_msgs/msg/PersonDomainArray`` (:data:`FCM_PEOPLE_MSGS`), with every gated domain,
human or not, its contour and all target memberships: the full result, as JSON results carry it.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "DETECTIONS_TYPE",
    "DISTROS",
    "DOMAINS_TYPE",
    "FCM_PEOPLE_MSGS",
    "VISION_MSGS",
    "decode",
    "detection_messages",
    "encode",
    "typestore",
]

DISTROS = ("humble", "jazzy", "kilted", "rolling")
DETECTIONS_TYPE = "vision_msgs/msg/Detection2DArray"
DOMAINS_TYPE = "fcm_people_msgs/msg/PersonDomainArray"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
IMAGE_TYPE = "sensor_msgs/msg/Image"

# vision_msgs 4.x (ros-perception/vision_msgs, the ROS 2 branch released for Humble, Jazzy and
# Kilted), comments dropped: they do not enter the CDR layout nor the RIHS01 type hash.
VISION_MSGS: dict[str, str] = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/Detection2D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nstring id\n"
    ),
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}

# This project's messages: every gated domain of a frame, as the JSON result carries it.
FCM_PEOPLE_MSGS: dict[str, str] = {
    "fcm_people_msgs/msg/TargetMembership": (
        "# one loaded target's verdict on a domain (eq 8 membership to its clothes)\n"
        "string name\n"
        "float64 membership\n"
        "bool is_target\n"
    ),
    "fcm_people_msgs/msg/PersonDomain": (
        "# one gated domain: pixels of the depth image (x right, y down), metres in the camera frame\n"
        "uint32 id\n"
        "int32 x0        # inclusive bounding box, pixels\n"
        "int32 y0\n"
        "int32 x1\n"
        "int32 y1\n"
        "geometry_msgs/Point centroid  # mean 3D point of the domain, metres (x right, y down, z forward)\n"
        "float64 height_m  # extents used by the size gate\n"
        "float64 width_m\n"
        "uint32 pixel_count\n"
        "float64 human     # membership to the human cluster, 0..1\n"
        "bool is_human\n"
        "fcm_people_msgs/TargetMembership[] targets  # empty: no colour, not human, or no target\n"
        "int32[] contour   # the outer boundary, x0, y0, x1, y1, ... pixels\n"
    ),
    "fcm_people_msgs/msg/PersonDomainArray": (
        "std_msgs/Header header  # the depth image's\n"
        "string frame_id         # the service's frame id (for enrolment by reference)\n"
        "uint32 height           # depth image size, pixels\n"
        "uint32 width\n"
        "float64[] floor_plane   # a, b, c, d of the floor removed (camera frame, metres), or empty\n"
        "string floor_source     # given, refined, fitted or none\n"
        "fcm_people_msgs/PersonDomain[] domains\n"
    ),
}

_STORES: dict[str, Any] = {}
_LOCK = threading.Lock()


def typestore(distro: str = "jazzy") -> Any:
    """The ``rosbags`` typestore of ``distro`` with ``vision_msgs`` and ``fcm_people_msgs`` added."""
    if distro not in DISTROS:
        raise ValueError(f"ROS 2 distribution must be one of {', '.join(DISTROS)}, got {distro!r}")
    with _LOCK:
        store = _STORES.get(distro)
        if store is None:
            from rosbags.typesys import Stores, get_types_from_msg, get_typestore

            name = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED}
            store = get_typestore(name.get(distro, Stores.LATEST))
            types: dict[str, Any] = {}
            for msgtype, text in {**VISION_MSGS, **FCM_PEOPLE_MSGS}.items():
                types.update(get_types_from_msg(text, msgtype))
            store.register(types)
            _STORES[distro] = store
        return store


def decode(data: bytes, msgtype: str, store: Any) -> Any:
    """CDR bytes -> message object; any malformed payload raises ``ValueError``."""
    try:
        return store.deserialize_cdr(data, msgtype)
    except Exception as exc:  # rosbags raises struct.error, IndexError, ValueError, ...
        raise ValueError(
            f"malformed CDR for {msgtype} ({len(data)} bytes): {type(exc).__name__}: {exc}"
        ) from None


def encode(msg: Any, store: Any) -> bytes:
    """Message object -> CDR bytes (little endian, with the encapsulation header)."""
    return bytes(store.serialize_cdr(msg, msg.__msgtype__))


def _header(store: Any, stamp_ns: int, frame_id: str) -> Any:
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](
        sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000)
    )
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def detection_messages(
    result: Mapping[str, Any], *, stamp_ns: int, frame_id: str, shape: Sequence[int], store: Any
) -> tuple[Any, Any]:
    """``(Detection2DArray, PersonDomainArray)`` of one JSON result (``detection_to_dict``).

    ``stamp_ns`` and ``frame_id`` are the depth image header's; ``shape`` its ``(H, W)``.
    """
    t = store.types
    header = _header(store, stamp_ns, frame_id)
    point, quat = t["geometry_msgs/msg/Point"], t["geometry_msgs/msg/Quaternion"]
    zero_cov = np.zeros(36, dtype=np.float64)
    detections = []
    domains = []
    for d in result.get("domains", ()):
        x0, y0, x1, y1 = (int(v) for v in d["bbox"])
        cx, cy, cz = (float(v) for v in d["centroid_m"])
        centroid = point(x=cx, y=cy, z=cz)
        targets = d.get("targets") or {}
        domains.append(
            t["fcm_people_msgs/msg/PersonDomain"](
                id=int(d["id"]),
                x0=x0,
                y0=y0,
                x1=x1,
                y1=y1,
                centroid=centroid,
                height_m=float(d["height_m"]),
                width_m=float(d["width_m"]),
                pixel_count=int(d["pixel_count"]),
                human=float(d["human"]),
                is_human=bool(d["is_human"]),
                targets=[
                    t["fcm_people_msgs/msg/TargetMembership"](
                        name=str(name), membership=float(m["membership"]), is_target=bool(m["is_target"])
                    )
                    for name, m in targets.items()
                ],
                contour=np.asarray(d.get("contour", ()), dtype=np.int32).reshape(-1),
            )
        )
        if not d["is_human"]:
            continue

        def hypothesis(class_id: str, score: float, centroid: Any = centroid) -> Any:
            pose = t["geometry_msgs/msg/Pose"](
                position=centroid, orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0)
            )
            return t["vision_msgs/msg/ObjectHypothesisWithPose"](
                hypothesis=t["vision_msgs/msg/ObjectHypothesis"](class_id=class_id, score=score),
                pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=zero_cov),
            )

        results = [hypothesis("person", float(d["human"]))]
        results += [hypothesis(f"target/{name}", float(m["membership"])) for name, m in targets.items()]
        bbox = t["vision_msgs/msg/BoundingBox2D"](
            center=t["vision_msgs/msg/Pose2D"](
                position=t["vision_msgs/msg/Point2D"](x=(x0 + x1) / 2.0, y=(y0 + y1) / 2.0), theta=0.0
            ),
            size_x=float(x1 - x0 + 1),
            size_y=float(y1 - y0 + 1),
        )
        detections.append(
            t["vision_msgs/msg/Detection2D"](header=header, results=results, bbox=bbox, id=str(d["id"]))
        )
    array = t["vision_msgs/msg/Detection2DArray"](header=header, detections=detections)
    floor = result.get("floor") or {}
    plane = floor.get("plane")
    full = t["fcm_people_msgs/msg/PersonDomainArray"](
        header=header,
        frame_id=str(result.get("frame_id", "")),
        height=int(shape[0]),
        width=int(shape[1]),
        floor_plane=np.asarray(plane if plane is not None else (), dtype=np.float64),
        floor_source=str(floor.get("source", "none")),
        domains=domains,
    )
    return array, full
