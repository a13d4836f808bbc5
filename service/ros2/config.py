"""Which ROS 2 robots the service serves, and on which topics.

A robot is given as ``NAME`` or ``NAME=NAMESPACE`` (``--ros2 tb4=/robot1``); its topics are the
settings' ``ros2_*_topic`` values resolved in its namespace (a topic starting with ``/`` is
absolute).  A JSON file (``--ros2-config``) may instead list robots with their own values::

    {"robots": [{"name": "tb4", "namespace": "/robot1",
                 "depth_topic": "camera/camera/aligned_depth_to_color/image_raw",
                 "color_topic": "camera/camera/color/image_raw",   (null: depth only)
                 "camera_info_topic": "camera/camera/aligned_depth_to_color/camera_info",
                 "detections_topic": "fcm_people/detections",
                 "domains_topic": "fcm_people/domains",
                 "sensor_height": 0.33, "pitch": 0.0, "roll": 0.0}]}

Keys left out take the settings' values; an unknown key is an error.  ``NAME`` is the robot id
in metrics, logs and enrolment by reference (one key chunk: letters, digits, ``_`` and ``-``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from service.ros2.keys import topic_name
from service.settings import Settings

__all__ = ["DEFAULT_TOPICS", "Ros2Options", "Ros2Robot", "parse_robot", "robots_from_file"]

_TOPIC_KEYS = ("depth_topic", "color_topic", "camera_info_topic", "detections_topic", "domains_topic")


def _topics(settings: Settings) -> dict[str, str | None]:
    """A robot's topics from the ``ros2_*_topic`` settings (an empty colour topic: none)."""
    return {key: getattr(settings, f"ros2_{key}") or None for key in _TOPIC_KEYS}


# the settings' defaults: realsense-ros 4.x (rs_launch.py with align_depth.enable:=true), depth
# registered to colour
DEFAULT_TOPICS: dict[str, str | None] = {
    key: Settings.model_fields[f"ros2_{key}"].default for key in _TOPIC_KEYS
}
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_FILE_KEYS = {"name", "namespace", *_TOPIC_KEYS, "sensor_height", "pitch", "roll"}


@dataclass(frozen=True)
class Ros2Robot:
    """One robot's topics (fully qualified) and optional sensor pose."""

    name: str
    namespace: str
    depth_topic: str
    color_topic: str | None
    camera_info_topic: str
    detections_topic: str
    domains_topic: str
    sensor_pose: tuple[float, float, float] | None = None  # height m, pitch deg, roll deg

    @property
    def node_namespace(self) -> str:
        return "/" + self.namespace.strip("/") if self.namespace.strip("/") else "/"


@dataclass(frozen=True)
class Ros2Options:
    """The ROS 2 part of :class:`service.settings.Settings`, the one source of its values.

    Built by :meth:`from_settings` (the settings validate every value); there are no defaults
    here but the two that are not settings, ``color_timeout_s`` and ``node_name``.  A test
    gives robots of its own with ``dataclasses.replace(options, robots=...)``.
    """

    robots: tuple[Ros2Robot, ...]
    domain_id: int
    distro: str
    slop_s: float
    discover: bool
    topics: dict[str, str | None]
    workers: int
    max_robots: int
    max_frame_bytes: int
    max_frame_pixels: int
    color_timeout_s: float = 1.0  # colour silent this long while depth flows: depth alone
    node_name: str = "fcm_people"

    def __post_init__(self) -> None:
        names = [r.name for r in self.robots]
        if len(set(names)) != len(names):
            raise ValueError(f"ROS 2 robot names must be unique, got {names}")

    @classmethod
    def from_settings(cls, settings: Settings) -> Ros2Options:
        """The robots (``ros2`` and ``ros2_config``) on the ``ros2_*_topic`` settings, the ROS
        domain and distribution; workers and frame limits as the Zenoh front end's."""
        topics = _topics(settings)
        robots = [parse_robot(spec, topics) for spec in settings.ros2]
        if settings.ros2_config is not None:
            robots += robots_from_file(Path(settings.ros2_config), topics)
        return cls(
            robots=tuple(robots),
            domain_id=settings.ros2_domain_id,
            distro=settings.ros2_distro,
            slop_s=settings.ros2_slop_s,
            discover=settings.ros2_discover,
            topics=topics,
            workers=settings.workers,
            max_robots=settings.max_robots,
            max_frame_bytes=settings.max_body_bytes,
            max_frame_pixels=settings.max_frame_pixels,
        )

    def robot(self, name: str, namespace: str) -> Ros2Robot:
        """A robot in ``namespace`` on the default topics (used for discovered robots)."""
        return _robot(name, namespace, self.topics, None)


def _robot(
    name: str, namespace: str, topics: dict[str, Any], pose: tuple[float, float, float] | None
) -> Ros2Robot:
    if not _NAME.match(name):
        raise ValueError(f"ROS 2 robot name must be 1-64 of [A-Za-z0-9_-], got {name!r}")
    resolved = {
        key: None if value in (None, "") else topic_name(namespace, str(value))
        for key, value in topics.items()
    }
    for key in ("depth_topic", "camera_info_topic", "detections_topic", "domains_topic"):
        if resolved.get(key) is None:
            raise ValueError(f"robot {name}: {key} must not be empty")
    return Ros2Robot(
        name=name,
        namespace=namespace,
        depth_topic=str(resolved["depth_topic"]),
        color_topic=resolved.get("color_topic"),
        camera_info_topic=str(resolved["camera_info_topic"]),
        detections_topic=str(resolved["detections_topic"]),
        domains_topic=str(resolved["domains_topic"]),
        sensor_pose=pose,
    )


def parse_robot(spec: str, topics: dict[str, Any]) -> Ros2Robot:
    """``NAME`` or ``NAME=NAMESPACE`` on ``topics``."""
    name, _, namespace = str(spec).strip().partition("=")
    return _robot(name.strip(), namespace.strip() or "/", topics, None)


def robots_from_file(path: Path, topics: dict[str, Any]) -> list[Ros2Robot]:
    """The robots of a JSON file (see the module docstring)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"ros2_config: cannot read {path} ({exc})") from None
    entries = data.get("robots") if isinstance(data, dict) else None
    if not isinstance(entries, list):
        raise ValueError(f'ros2_config: {path} must hold {{"robots": [...]}}')
    robots = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or "name" not in entry:
            raise ValueError(f"ros2_config: robot {i} of {path} must be an object with a name")
        unknown = set(entry) - _FILE_KEYS
        if unknown:
            raise ValueError(f"ros2_config: robot {entry['name']!r}: unknown keys {sorted(unknown)}")
        merged = {**topics, **{k: v for k, v in entry.items() if k in _TOPIC_KEYS}}
        pose = None
        if entry.get("sensor_height") is not None:
            pose = (
                float(entry["sensor_height"]),
                float(entry.get("pitch", 0.0)),
                float(entry.get("roll", 0.0)),
            )
        robots.append(_robot(str(entry["name"]), str(entry.get("namespace", "/")), merged, pose))
    return robots
