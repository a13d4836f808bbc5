"""``fcm-people send``, ``record`` and ``targets``, and ``enrol --to``: the robot and operator side
of the command line.

The service's CLI adds these with :func:`add_client_parsers` (and its ``enrol`` command hands
``--to`` to :func:`enrol_remote`); they import only the client.

    fcm-people send --source realsense --to zenoh --robot r1
    fcm-people send --source replay:walk/ --to http://10.0.0.5:8000 --robot r1 --fps 10
    fcm-people record --source k4a --out walk/ --frames 300
    fcm-people enrol alice --depth d.png --color c.png --mask m.png --intrinsics 525,525,320,240 \
        --to http://10.0.0.5:8000                    # or --to zenoh [--connect E] [--key-prefix P]
    fcm-people enrol alice --ref r1/r1-000412/0 --to zenoh    # a domain the service detected recently
    fcm-people targets --to http://10.0.0.5:8000 [--delete alice]

``send`` shows one refreshed status line on stderr (rate, latency, humans, targets, drops);
``--json`` also prints every result as one JSON line on stdout.  ``enrol --to`` and ``targets``
print what the service answered (``--json``: its JSON reply, the error payload included).
Exit status: 0 done (or Ctrl-C), 1 a capture, connection or service error (one line, no
traceback; a service refusal gives its code and message), 2 bad arguments or unreadable files.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .alloc import keep_large_buffers
from .capture import BACKENDS, BaseSource, CameraIntrinsics, CapturedFrame, open_source, record
from .capture.files import read_colour, read_depth, read_image
from .enrolment import Example, Reference
from .errors import CaptureError, ClientError, DetectTimeout, ServiceError
from .numbers import attach_negative_values
from .results import DetectionResult, EnrolmentResult, TargetInfo

__all__ = [
    "add_client_parsers",
    "add_remote_arguments",
    "enrol_remote",
    "example_files",
    "main",
    "remote_flags_given",
]

_SOURCE_HELP = (
    f"{'|'.join(b for b in BACKENDS if b != 'replay')}|replay:PATH; a device or recording may follow "
    "a colon (realsense:SERIAL, realsense:x.db3 or x.bag, k4a:1, k4a:x.mkv, openni:x.oni: recordings "
    "carry their intrinsics); PATH is a session directory, depth/colour images, PCD files, or a "
    ".bag/.db3/.mkv/.oni; rosbag:PATH replays ROS topics (rosbag2 .db3/.mcap, ROS 1 .bag) with --depth-topic"
)


def _default_robot() -> str:
    name = re.sub(r"[^A-Za-z0-9_-]+", "-", socket.gethostname().split(".")[0]).strip("-")
    return name or "robot"


def _add_source_args(parser: argparse.ArgumentParser) -> None:
    src = parser.add_argument_group("source")
    src.add_argument("--source", "-s", required=True, help=_SOURCE_HELP)
    src.add_argument("--frames", "-n", type=int, help="stop after N frames")
    src.add_argument("--fps", type=float, help="frame rate: replay pace, or at most N frames/s from a camera")
    src.add_argument("--loop", action="store_true", help="replay: start again at the end")
    src.add_argument(
        "--no-realtime",
        dest="realtime",
        action="store_false",
        help="replay: as fast as possible (not paced by the recorded timestamps)",
    )
    src.add_argument(
        "--intrinsics",
        help="fx,fy,cx,cy in pixels, for image files (which carry none) or a .oni without them",
    )
    src.add_argument(
        "--depth-unit-mm", type=float, default=1.0, help="image files: millimetres per depth unit (TUM: 0.2)"
    )
    src.add_argument("--no-color", dest="color", action="store_false", help="depth only")
    src.add_argument("--depth-topic", help="rosbag: depth image topic (16UC1 mm or 32FC1 m)")
    src.add_argument("--color-topic", help="rosbag: colour topic registered to the depth (rgb8/bgr8)")
    src.add_argument("--camera-info-topic", help="rosbag: the depth's camera_info (default: beside it)")


def add_client_parsers(subparsers: Any) -> None:
    """Add ``send`` and ``record`` to an ``argparse`` sub-parser collection."""
    send = subparsers.add_parser(
        "send",
        help="capture frames and send them to the service (Zenoh or HTTP), showing the results",
        description="Capture RGB-D frames (a camera or a replay) and send them to the service.",
    )
    _add_source_args(send)
    dest = send.add_argument_group("destination")
    dest.add_argument("--to", default="zenoh", help="zenoh (default) or http://HOST:PORT")
    dest.add_argument("--robot", "-r", default=None, help="robot id: one key chunk (default: the host name)")
    dest.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for a result (default 10)")
    dest.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the service at start")
    dest.add_argument("--request", action="store_true", help="zenoh: request/reply, one frame at a time")
    dest.add_argument("--json", action="store_true", help="print each result as a JSON line on stdout")
    z = send.add_argument_group("Zenoh (flags as in zenoh's own tools)")
    z.add_argument("--mode", "-m", choices=["peer", "client"], help="Zenoh mode (default peer)")
    z.add_argument("--connect", "-e", action="append", default=[], help="endpoint to connect to (repeatable)")
    z.add_argument("--listen", "-l", action="append", default=[], help="endpoint to listen on (repeatable)")
    z.add_argument("--config", "-c", help="Zenoh JSON5 configuration file")
    z.add_argument("--key-prefix", default="fcm", help="key prefix, as the service's (default fcm)")
    z.add_argument(
        "--token-with-frames",
        action="store_true",
        help="attach $FCM_PEOPLE_API_TOKEN to every frame (a service with token_for_detect; every "
        "subscriber of the frames key sees it: trusted networks only)",
    )
    floor = send.add_argument_group("floor (sent with every frame)")
    floor.add_argument("--sensor-height", type=float, help="camera height above the floor, metres")
    floor.add_argument("--pitch", type=float, default=0.0, help="camera pitch, degrees (down is positive)")
    floor.add_argument("--roll", type=float, default=0.0, help="camera roll, degrees")
    floor.add_argument("--floor-plane", help="a,b,c,d of the floor plane in the camera frame, metres")
    send.set_defaults(handler=_send)

    rec = subparsers.add_parser(
        "record",
        help="record frames from a camera (or a replay) into a session directory",
        description="Record RGB-D frames into a session directory that replay:DIR plays back exactly.",
    )
    _add_source_args(rec)
    rec.add_argument("--out", "-o", required=True, help="new (or empty) session directory")
    rec.set_defaults(handler=_record, realtime=False)

    targets = subparsers.add_parser(
        "targets",
        help="list the target persons a running service searches for, or delete one",
        description="List the targets of a running service (name, threshold, what each was learned "
        "from, when), or delete one with --delete NAME.  Listing needs HTTP: over Zenoh the service "
        "answers enrol and delete only.",
    )
    targets.add_argument("--delete", metavar="NAME", help="stop searching for NAME and delete its profile")
    targets.add_argument("--json", action="store_true", help="print the service's reply as JSON")
    add_remote_arguments(targets, required=True)
    targets.set_defaults(handler=_targets)


def add_remote_arguments(parser: argparse.ArgumentParser, *, required: bool) -> None:
    """``--to http://HOST:PORT | zenoh``, ``--timeout``, ``--wait`` and the Zenoh flags of ``send``.

    ``--mode`` (``-m``) is the Zenoh mode, as in ``serve`` and ``send``; its value is
    ``args.zenoh_mode``.  The Zenoh flags default to
    None (``--key-prefix`` too: ``fcm`` is applied when it is used) so that
    :func:`remote_flags_given` can tell which were given.
    """
    dest = parser.add_argument_group("running service")
    dest.add_argument(
        "--to",
        required=required,
        metavar="http://HOST:PORT|zenoh",
        help="the running service: http://HOST:PORT or zenoh"
        + ("" if required else " (without it: learn from the files and write MODELS/targets/NAME.json)"),
    )
    dest.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the answer (default 10)"
    )
    dest.add_argument(
        "--wait",
        type=float,
        default=5.0,
        help="zenoh: seconds to wait for the service to be seen (default 5)",
    )
    z = parser.add_argument_group("Zenoh (with --to zenoh; flags as in zenoh's own tools)")
    z.add_argument(
        "--mode", "-m", dest="zenoh_mode", choices=["peer", "client"], help="Zenoh mode (default peer)"
    )
    z.add_argument("--connect", "-e", action="append", help="endpoint to connect to (repeatable)")
    z.add_argument("--listen", "-l", action="append", help="endpoint to listen on (repeatable)")
    z.add_argument("--config", "-c", help="Zenoh JSON5 configuration file")
    z.add_argument("--key-prefix", help="key prefix, as the service's (default fcm)")


# ------------------------------------------------------------------------------------------------


def _open(args: argparse.Namespace) -> BaseSource:
    intrinsics = None
    if args.intrinsics:
        intrinsics = CameraIntrinsics.parse(args.intrinsics)
    options: dict[str, Any] = {
        "frames": args.frames,
        "fps": args.fps,
        "realtime": args.realtime,
        "loop": args.loop,
        "intrinsics": intrinsics,
        "depth_unit_mm": args.depth_unit_mm,
        "color": args.color,
        "depth_topic": args.depth_topic,
        "color_topic": args.color_topic,
        "camera_info_topic": args.camera_info_topic,
    }
    return open_source(args.source, **options)


def _floor(args: argparse.Namespace) -> dict[str, Any]:
    if args.floor_plane and args.sensor_height is not None:
        raise ValueError("give the floor either as --floor-plane or as --sensor-height, not both")
    if args.floor_plane:
        values = [float(v) for v in args.floor_plane.replace(",", " ").split()]
        if len(values) != 4:
            raise ValueError(f"--floor-plane: expected a,b,c,d, got {args.floor_plane!r}")
        return {"floor_plane": tuple(values)}
    if args.sensor_height is not None:
        return {"sensor_pose": (args.sensor_height, args.pitch, args.roll)}
    if args.pitch or args.roll:
        raise ValueError("--pitch and --roll need --sensor-height")
    return {}


class Status:
    """The refreshed status line: rate, latency, humans and targets of the latest result."""

    def __init__(self, stats: Any, out: TextIO, *, json_out: TextIO | None = None) -> None:
        self.stats, self.out, self.json_out = stats, out, json_out
        self.tty = out.isatty()
        self._times: deque[float] = deque(maxlen=120)
        self._lock = threading.Lock()
        self._last: DetectionResult | None = None
        self._shown = 0.0
        self.humans = self.targets = 0

    def on_result(self, result: DetectionResult) -> None:
        with self._lock:
            self._times.append(time.monotonic())
            self._last = result
            if result.ok:
                self.humans, self.targets = len(result.humans), len(result.targets)
        if self.json_out is not None:
            record: dict[str, Any] = dict(result.raw) if result.raw else {"frame_id": result.frame_id}
            record["latency_ms"] = None if result.latency_ms is None else round(result.latency_ms, 3)
            self.json_out.write(json.dumps(record) + "\n")
            self.json_out.flush()

    def line(self) -> str:
        with self._lock:
            now = time.monotonic()
            recent = [t for t in self._times if now - t <= 2.0]
            rate = (
                (len(recent) - 1) / (recent[-1] - recent[0])
                if len(recent) > 1 and recent[-1] > recent[0]
                else 0.0
            )
            last = self._last
        latency = self.stats.latency_ms
        lat = "   -  " if latency is None else f"{latency:6.1f}"
        error = "" if last is None or last.ok else f"  last error: {last.error}"
        return (
            f"sent {self.stats.sent:6d}  results {self.stats.results:6d}  {rate:5.1f} fps  latency {lat} ms  "
            f"humans {self.humans}  targets {self.targets}  dropped {self.stats.expired}  "
            f"errors {self.stats.errors}{error}"
        )

    def show(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._shown < (0.25 if self.tty else 2.0):
            return
        self._shown = now
        text = self.line()
        if self.tty:
            self.out.write("\r\x1b[2K" + text)
        else:
            self.out.write(text + "\n")
        self.out.flush()

    def finish(self, *, failed: bool = False) -> None:
        """The last status line; after a failure only if a frame was sent (no zero line)."""
        if failed and not self.stats.sent:
            if self.tty and self._shown:
                self.out.write("\n")
            return
        self.show(force=True)
        if self.tty:
            self.out.write("\n")
            self.out.flush()


def _http_client() -> Any:
    """:class:`~client.http.HttpClient`, or a :class:`ClientError` saying how to install httpx."""
    try:
        from .http import HttpClient
    except ModuleNotFoundError as exc:
        if exc.name != "httpx":
            raise
        raise ClientError(str(exc)) from None
    return HttpClient


def _sender(args: argparse.Namespace, robot: str, on_result: Any) -> Any:
    floor = _floor(args)
    if args.to.startswith(("http://", "https://")):
        HttpClient = _http_client()
        return HttpClient(args.to, timeout=args.timeout, on_result=on_result, robot=robot, **floor)
    if args.to != "zenoh":
        raise ValueError(f"--to: expected zenoh or http://HOST:PORT, got {args.to!r}")
    from .zenoh_sender import ZenohSender

    return ZenohSender(
        robot,
        prefix=args.key_prefix,
        mode=args.mode,
        connect=args.connect,
        listen=args.listen,
        config_file=args.config,
        on_result=on_result,
        pending_ttl_s=max(args.timeout, 1.0),
        token_with_frames=args.token_with_frames,
        **floor,
    )


def _send(args: argparse.Namespace) -> int:
    robot = args.robot or _default_robot()
    keep_large_buffers()  # ~2-6 ms less per 1.5 MB frame (see client.alloc)
    stats_holder: dict[str, Status] = {}

    def on_result(result: DetectionResult) -> None:
        stats_holder["status"].on_result(result)

    try:
        sender = _sender(args, robot, on_result)
        source = _open(args)
    except (ValueError, ClientError) as exc:
        return _fail("send", str(exc))
    status = Status(sender.stats, sys.stderr, json_out=sys.stdout if args.json else None)
    stats_holder["status"] = status
    min_gap = 1.0 / args.fps if (args.fps and source.live) else 0.0
    try:
        with sender, source:
            if args.wait > 0 and not sender.wait_for_service(args.wait):
                print(
                    f"fcm-people send: no service seen within {args.wait} s; sending anyway", file=sys.stderr
                )
            last_sent = -math.inf
            last_id: str | None = None
            for frame in source:
                now = time.monotonic()
                if now - last_sent < min_gap:
                    continue
                last_sent = now
                if args.request:
                    try:
                        status.on_result(sender.detect(frame, timeout=args.timeout))
                    except ClientError as exc:
                        if not hasattr(exc, "code"):
                            raise
                        sender.stats.errors += 1
                        status.on_result(DetectionResult(frame_id=frame.frame_id, error=exc))  # type: ignore[arg-type]
                else:
                    last_id = sender.send(frame)
                status.show()
            if last_id is not None and hasattr(sender, "wait_result"):
                # Results of one robot come in order and dropped frames never get one: the
                # last frame's result is the last one to wait for.
                try:
                    sender.wait_result(last_id, args.timeout)
                except ClientError:
                    pass
    except KeyboardInterrupt:
        pass
    except ClientError as exc:
        status.finish(failed=True)
        return _fail("send", str(exc))
    status.finish()
    return 0


def _record(args: argparse.Namespace) -> int:
    try:
        source = _open(args)
        with source:
            start = time.monotonic()
            meta = {"spec": args.source}
            try:
                count = record(source, args.out, count=args.frames, source=source.name, metadata=meta)
            except KeyboardInterrupt:
                count = source.delivered
        elapsed = time.monotonic() - start
    except (ValueError, ClientError) as exc:
        return _fail("record", str(exc))
    print(f"recorded {count} frames into {args.out} in {elapsed:.1f} s", file=sys.stderr)
    return 0


# ------------------------------------------------------------------------------------------------
# a running service's targets: enrol --to, targets
# ------------------------------------------------------------------------------------------------

_CLI_ROBOT = "fcm-people-cli"  # the Zenoh sender's robot id: it publishes no frame
_ZENOH_FLAGS = {
    "zenoh_mode": "--mode",
    "connect": "--connect",
    "listen": "--listen",
    "config": "--config",
    "key_prefix": "--key-prefix",
}
_FILE_FLAGS = ("depth", "color", "mask", "domain_id")


def _zenoh_flags_given(args: argparse.Namespace) -> list[str]:
    return [flag for dest, flag in _ZENOH_FLAGS.items() if getattr(args, dest, None) is not None]


def remote_flags_given(args: argparse.Namespace) -> list[str]:
    """The flags of ``args`` that only make sense with ``--to`` (for a clear error without it)."""
    flags = [f"--{name.replace('_', '-')}" for name in ("ref", "negative_ref") if getattr(args, name, None)]
    return flags + _zenoh_flags_given(args)


def example_files(args: argparse.Namespace) -> list[tuple[str, str, str, str | None, int | None]]:
    """The examples of ``enrol``'s file flags: ``(role, depth, colour, mask or None, domain id or None)``.

    The i-th ``--depth``, ``--color`` and ``--mask`` (or ``--domain-id``) form positive example
    i; ``--negative-*`` likewise.  Raises ``ValueError`` when the counts do not pair up or there
    is no positive example.
    """
    out: list[tuple[str, str, str, str | None, int | None]] = []
    for role, prefix in (("positive", ""), ("negative", "negative_")):
        depths, colours, masks, ids = (getattr(args, f"{prefix}{kind}") or [] for kind in _FILE_FLAGS)
        flag = prefix.replace("_", "-")
        if role == "positive" and not depths:
            raise ValueError("give at least one example: --depth D.png --color C.png --mask M.png")
        if len(colours) != len(depths) or (masks and ids) or len(masks or ids) != len(depths):
            raise ValueError(
                f"--{flag}depth, --{flag}color and --{flag}mask (or --{flag}domain-id) must be given "
                f"the same number of times, the i-th of each forming example i; got {len(depths)}, "
                f"{len(colours)}, {len(masks)} and {len(ids)}"
            )
        for i, (depth, colour) in enumerate(zip(depths, colours, strict=True)):
            out.append((role, depth, colour, masks[i] if masks else None, None if masks else ids[i]))
    return out


def _read_example(
    depth_path: str, colour_path: str, mask_path: str | None, intrinsics: CameraIntrinsics
) -> tuple[CapturedFrame, np.ndarray | None]:
    """One example's files (the readers of :mod:`client.capture.files`), refusals as ``ValueError``
    (a usage error)."""
    try:
        depth = read_depth(Path(depth_path), "depth")
        colour = read_colour(Path(colour_path), Path(depth_path), depth.shape, "color")
        mask = None if mask_path is None else read_image(Path(mask_path), "mask")
    except CaptureError as exc:
        raise ValueError(str(exc)) from None
    frame = CapturedFrame(depth=depth, intrinsics=intrinsics, color=colour, frame_id=Path(depth_path).name)
    if mask is None:
        return frame, None
    return frame, np.asarray(mask.any(axis=2) if mask.ndim == 3 else mask != 0)


def _reference(text: str, flag: str) -> Reference:
    """``ROBOT/FRAME_ID/DOMAIN_ID`` (the frame id may hold ``/``: the robot id cannot)."""
    robot, _, rest = text.partition("/")
    frame_id, _, domain = rest.rpartition("/")
    try:
        domain_id = int(domain)
    except ValueError:
        domain_id = -1
    if not robot or not frame_id or domain_id < 0:
        raise ValueError(
            f"{flag}: expected ROBOT/FRAME_ID/DOMAIN_ID (robot http for frames sent to /v1/detect), "
            f"got {text!r}"
        )
    return robot, frame_id, domain_id


def _open_service(args: argparse.Namespace, floor: dict[str, Any]) -> tuple[Any, dict[str, float]]:
    """An open :class:`~client.http.HttpClient` or :class:`~client.zenoh_sender.ZenohSender` for
    ``--to``, and the keywords of its calls (the sender takes its timeout per call)."""
    to = args.to
    if to.startswith(("http://", "https://")):
        zenoh_only = _zenoh_flags_given(args)
        if zenoh_only:
            raise ValueError(f"{', '.join(zenoh_only)}: only with --to zenoh")
        HttpClient = _http_client()
        return HttpClient(to, timeout=args.timeout, **floor), {}
    if to != "zenoh":
        raise ValueError(f"--to: expected http://HOST:PORT or zenoh, got {to!r}")
    from .zenoh_sender import ZenohSender

    sender = ZenohSender(
        _CLI_ROBOT,
        prefix=args.key_prefix or "fcm",
        mode=args.zenoh_mode,
        connect=args.connect or (),
        listen=args.listen or (),
        config_file=args.config,
        **floor,
    ).open()
    if args.wait > 0 and not sender.wait_for_service(args.wait):
        sender.close()
        raise DetectTimeout(
            f"no service seen over Zenoh within {args.wait} s (key prefix {sender.prefix!r}; is it running, "
            "and reachable: --connect ENDPOINT?)"
        )
    return sender, {"timeout": args.timeout}


def _fail(command: str, message: str, status: int = 1) -> int:
    print(f"fcm-people {command}: error: {' '.join(message.splitlines())}", file=sys.stderr)
    return status


def _service_failure(command: str, exc: ClientError, json_out: bool) -> int:
    """One line on stderr; with ``--json`` also the service's error payload on stdout."""
    if json_out and isinstance(exc, ServiceError):
        print(json.dumps({"error": {"code": exc.code, "message": exc.message}, "frame_id": exc.frame_id}))
    return _fail(command, str(exc))


def _print_enrolment(result: EnrolmentResult, to: str) -> None:
    target = result.target
    negatives = ", ".join(f"{k} {v}" for k, v in target.negatives.items()) or "none"
    service_ms = result.timings.get("total_ms")
    took = "" if service_ms is None else f"; {service_ms:.1f} ms"
    if result.latency_ms is not None:
        took += f" ({result.latency_ms:.1f} ms round trip)"
    print(
        f"target {target.name} {'replaced' if result.replaced else 'enrolled'} on {to}: "
        f"{target.n_positives} positive(s), negatives {negatives}; threshold {target.threshold}{took}"
    )
    for entry in target.provenance.get("examples") or []:
        where = entry.get("frame_id")
        if entry.get("robot") is not None:
            where = f"{entry['robot']}/{where}"
        human = entry.get("human")
        print(
            f"  {entry.get('role')} {where}: domain {entry.get('domain_id')} "
            f"({entry.get('domain_pixels')} px, human {'?' if human is None else f'{human:.3f}'})"
        )
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)


def enrol_remote(args: argparse.Namespace) -> int:
    """``fcm-people enrol NAME ... --to http://HOST:PORT | zenoh``: teach a running service.

    The examples are the local command's files (read here, sent through the client library) or
    ``--ref ROBOT/FRAME_ID/DOMAIN_ID`` (``--negative-ref``): domains of frames the service
    detected recently, nothing uploaded.
    """
    try:
        refs = [_reference(r, "--ref") for r in args.ref or []]
        negative_refs = [_reference(r, "--negative-ref") for r in args.negative_ref or []]
        file_flags = [
            f"--{prefix}{kind.replace('_', '-')}"
            for prefix in ("", "negative-")
            for kind in _FILE_FLAGS
            if getattr(args, f"{prefix.replace('-', '_')}{kind}")
        ]
        file_flags += [
            flag
            for flag, value in (
                ("--intrinsics", args.intrinsics),
                ("--floor-plane", args.floor_plane),
                ("--sensor-height", args.sensor_height),
            )
            if value is not None
        ]
        if getattr(args, "models", None):
            raise ValueError("--models is for enrolment from files without --to; the service uses its own")
        if negative_refs and not refs:
            raise ValueError("--negative-ref needs at least one --ref (the target itself)")
        examples: list[Example] = []
        negatives: list[Example] = []
        if refs:
            if file_flags:
                raise ValueError(
                    f"give the examples either as files or as --ref, not both (got --ref and "
                    f"{', '.join(file_flags)}): references are learned from the frames the service kept"
                )
        else:
            files = example_files(args)
            if not args.intrinsics:
                raise ValueError("--intrinsics fx,fy,cx,cy is required with --depth")
            intrinsics = CameraIntrinsics.parse(args.intrinsics)
            for role, depth, colour, mask_path, domain_id in files:
                frame, mask = _read_example(depth, colour, mask_path, intrinsics)
                chosen: np.ndarray | int | None = mask if mask is not None else domain_id
                assert chosen is not None  # example_files gives a mask or a domain id
                (examples if role == "positive" else negatives).append((frame, chosen))
        floor = {} if refs else _floor(args)
        service, per_call = _open_service(args, floor)
    except ValueError as exc:
        return _fail(args.command, str(exc), 2)
    except ClientError as exc:
        return _service_failure(args.command, exc, args.json)
    try:
        with service:
            if refs:
                result = service.enrol_by_reference(
                    args.name, refs, negative_refs, args.threshold, **per_call
                )
            else:
                result = service.enrol(
                    args.name,
                    examples,
                    negatives=negatives,
                    threshold=args.threshold,
                    **per_call,
                )
    except ValueError as exc:  # what the client refuses to send (a name with '/', ...)
        return _fail(args.command, str(exc), 2)
    except ClientError as exc:
        return _service_failure(args.command, exc, args.json)
    if args.json:
        print(json.dumps(dict(result.raw)))
    else:
        _print_enrolment(result, args.to)
    return 0


def _target_line(target: TargetInfo) -> str:
    negatives = ", ".join(f"{k} {v}" for k, v in target.negatives.items()) or "-"
    positives = "-" if target.n_positives is None else target.n_positives
    return (
        f"{target.name}  threshold {target.threshold}  fuzziness {target.fuzziness}  positives {positives}  "
        f"negatives {negatives}  {target.date or 'no date'}{'  fixed' if target.fixed else ''}"
    )


def _targets(args: argparse.Namespace) -> int:
    """``fcm-people targets --to ... [--delete NAME]``."""
    try:
        service, per_call = _open_service(args, {})
    except ValueError as exc:
        return _fail("targets", str(exc), 2)
    except ClientError as exc:
        return _service_failure("targets", exc, args.json)
    try:
        with service:
            if args.delete is not None:
                service.delete_target(args.delete, **per_call)
                listed: list[TargetInfo] = []
            else:
                listed = service.targets(**per_call)
    except ValueError as exc:
        return _fail("targets", str(exc), 2)
    except ClientError as exc:
        return _service_failure("targets", exc, args.json)
    if args.delete is not None:
        print(json.dumps({"deleted": args.delete}) if args.json else f"target {args.delete} deleted")
    elif args.json:
        print(json.dumps({"targets": [asdict(t) for t in listed]}))
    elif not listed:
        print(f"no targets on {args.to}")
    else:
        for target in listed:
            print(_target_line(target))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m client.cli send|record|targets ...`` (the same as ``fcm-people send|record|targets``)."""
    parser = argparse.ArgumentParser(prog="fcm-people", description=__doc__.split("\n\n")[0])
    add_client_parsers(parser.add_subparsers(dest="command", required=True))
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(attach_negative_values(argv, ("--intrinsics",)))
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
