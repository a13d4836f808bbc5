"""rmw_zenoh's wire conventions: key expressions, attachments and liveliness tokens.

As ``rmw_zenoh_cpp`` (Humble to Kilted) writes them:

- **Topic key**: ``<domain id>/<topic without the leading slash>/<dds type>/<type hash>``, the
  DDS type being ``<pkg>::msg::dds_::<Type>_`` and the hash ``RIHS01_<sha256 hex>`` (REP 2011),
  or ``TypeHashNotSupported`` on Humble.  Subscriptions here match the hash with ``*``, so one
  service hears Humble and later robots alike.
- **Attachment** of every sample, in zenoh-ext serialisation: int64 sequence number (from 1),
  int64 source timestamp in ns, the 16-byte publisher GID as a sequence (a LEB128 length, 16,
  then the bytes): 33 bytes.  rmw_zenoh subscribers drop a sample without one.
- **Liveliness tokens** announce the graph (``ros2 node list``, ``ros2 topic info``)::

      @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node>
      [/<topic>/<type>/<type hash>/<qos>]

  ``kind`` is ``NN`` (node), ``MP`` (publisher) or ``MS`` (subscription); names have ``/``
  replaced by ``%`` (the root namespace and enclave are ``%``); ``qos`` is
  ``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:
  <liveliness>,<lease s>,<ns>`` with each value left empty when it is rmw_zenoh's default
  (reliable, volatile, keep last 42, infinite durations, automatic liveliness).

The publisher GID: rmw_zenoh hashes the entity's liveliness key expression with XXH3-128; here
it is the first 16 bytes of its SHA-256 (any 16 bytes unique to the publisher will do: the
subscriber only reports it in the message info).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

__all__ = [
    "ATTACHMENT_SIZE",
    "HUMBLE_TYPE_HASH",
    "Attachment",
    "dds_type",
    "decode_attachment",
    "encode_attachment",
    "gid_of",
    "liveliness_token",
    "mangle",
    "qos_string",
    "ros_type_of_dds",
    "topic_key",
    "topic_name",
]

HUMBLE_TYPE_HASH = "TypeHashNotSupported"
ATTACHMENT_SIZE = 33
_GID_SIZE = 16


def topic_name(namespace: str, topic: str) -> str:
    """The fully qualified name of ``topic`` in ``namespace`` (an absolute topic stays as it is)."""
    topic = topic.strip()
    if not topic:
        raise ValueError("a topic name must not be empty")
    if topic.startswith("/"):
        full = topic
    else:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        full = f"{ns}/{topic}"
    chunks = full.strip("/").split("/")
    if any(not c for c in chunks) or any(ch in full for ch in "*$?#% "):
        raise ValueError(f"invalid ROS topic name {full!r}")
    return full


def dds_type(ros_type: str) -> str:
    """``sensor_msgs/msg/Image`` -> ``sensor_msgs::msg::dds_::Image_``."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_of_dds(name: str) -> str | None:
    """``sensor_msgs::msg::dds_::Image_`` -> ``sensor_msgs/msg/Image`` (None if it is not one)."""
    parts = name.split("::")
    if len(parts) != 4 or parts[2] != "dds_" or not parts[3].endswith("_"):
        return None
    return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"


def topic_key(domain_id: int, topic: str, ros_type: str, type_hash: str = "*") -> str:
    """The data key of ``topic`` (fully qualified) carrying ``ros_type``."""
    return f"{int(domain_id)}/{topic.strip('/')}/{dds_type(ros_type)}/{type_hash}"


def mangle(name: str) -> str:
    """A ROS name as one key chunk: ``/`` -> ``%``."""
    return name.replace("/", "%")


def qos_string(*, reliable: bool = True, transient_local: bool = False, depth: int = 42) -> str:
    """The liveliness QoS chunk (defaults left empty, as rmw_zenoh writes them)."""
    reliability = "" if reliable else "2"
    durability = "1" if transient_local else ""
    depth_text = "" if depth == 42 else str(int(depth))
    return f"{reliability}:{durability}:,{depth_text}:,:,:,,"


def liveliness_token(
    *,
    domain_id: int,
    zid: str,
    node_id: int,
    entity_id: int,
    kind: str,
    namespace: str,
    node: str,
    topic: str | None = None,
    ros_type: str | None = None,
    type_hash: str | None = None,
    qos: str | None = None,
    enclave: str = "/",
) -> str:
    """One entity's liveliness key expression (see the module docstring)."""
    if kind not in ("NN", "MP", "MS"):
        raise ValueError(f"entity kind must be NN, MP or MS, got {kind!r}")
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    parts = [
        "@ros2_lv",
        str(int(domain_id)),
        zid,
        str(int(node_id)),
        str(int(entity_id)),
        kind,
        mangle(enclave),
        mangle(ns),
        mangle(node),
    ]
    if kind != "NN":
        if topic is None or ros_type is None or type_hash is None or qos is None:
            raise ValueError("a publisher or subscription token needs topic, type, type hash and qos")
        parts += [mangle(topic), dds_type(ros_type), type_hash, qos]
    return "/".join(parts)


def gid_of(token: str) -> bytes:
    """A 16-byte publisher GID derived from its liveliness token."""
    return hashlib.sha256(token.encode()).digest()[:_GID_SIZE]


@dataclass(frozen=True)
class Attachment:
    sequence: int
    source_timestamp_ns: int
    gid: bytes


def encode_attachment(sequence: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The 33-byte rmw_zenoh attachment."""
    if len(gid) != _GID_SIZE:
        raise ValueError(f"a GID has {_GID_SIZE} bytes, got {len(gid)}")
    return struct.pack("<qqB", int(sequence), int(source_timestamp_ns), _GID_SIZE) + bytes(gid)


def decode_attachment(data: bytes | None) -> Attachment:
    """Parse an rmw_zenoh attachment; ``ValueError`` when it is missing or malformed."""
    if data is None:
        raise ValueError("the sample carries no attachment (rmw_zenoh publishers always attach one)")
    if len(data) != ATTACHMENT_SIZE or data[16] != _GID_SIZE:
        raise ValueError(
            f"attachment of {len(data)} bytes is not rmw_zenoh's (int64 sequence, int64 timestamp, "
            f"16-byte GID: {ATTACHMENT_SIZE} bytes)"
        )
    sequence, timestamp = struct.unpack_from("<qq", data)
    return Attachment(int(sequence), int(timestamp), bytes(data[17:]))
