"""``fcm-people send`` and ``fcm-people record``: the robot side of the command line.

The service's CLI adds these with :func:`add_client_parsers`; they import only the client.

    fcm-people send --source realsense --to zenoh --robot r1
    fcm-people send --source replay:walk/ --to http://10.0.0.5:8000 --robot r1 --fps 10
    fcm-people record --source k4a --out walk/ --frames 300

``send`` shows one refreshed status line on stderr (rate, latency, humans, targets, drops);
``--json`` also prints every result as one JSON line on stdout.  Exit status: 0 done (or
Ctrl-C), 1 a capture or connection error (one line, no traceback), 2 bad arguments.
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
from typing import Any, TextIO

from .alloc import keep_large_buffers
from .capture import BACKENDS, BaseSource, CameraIntrinsics, open_source, record
from .errors import ClientError
from .results import DetectionResult

__all__ = ["add_client_parsers", "main"]

_SOURCE_HELP = (
    f"{'|'.join(b for b in BACKENDS if b != 'replay')}|replay:PATH; a device or recording may follow "
    "a colon (realsense:SERIAL, realsense:x.bag, k4a:1, k4a:x.mkv, openni:x.oni); PATH is a session "
    "directory, depth/colour images, PCD files, or a .bag/.mkv/.oni"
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
    src.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels, for image files (which carry none)")
    src.add_argument(
        "--depth-unit-mm", type=float, default=1.0, help="image files: millimetres per depth unit (TUM: 0.2)"
    )
    src.add_argument("--no-color", dest="color", action="store_false", help="depth only")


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

    def finish(self) -> None:
        self.show(force=True)
        if self.tty:
            self.out.write("\n")
            self.out.flush()


def _sender(args: argparse.Namespace, robot: str, on_result: Any) -> Any:
    floor = _floor(args)
    if args.to.startswith(("http://", "https://")):
        from .http import HttpClient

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
        **floor,
    )


def _fail(command: str, message: str) -> int:
    print(f"fcm-people {command}: error: {message}", file=sys.stderr)
    return 1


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
    live = not args.source.startswith("replay:") and ":" not in args.source
    min_gap = 1.0 / args.fps if (args.fps and live) else 0.0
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
        status.finish()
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


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m client.cli send|record ...`` (the same as ``fcm-people send|record``)."""
    parser = argparse.ArgumentParser(prog="fcm-people", description=__doc__.split("\n\n")[0])
    add_client_parsers(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
