"""``fcm-people``: detect people in RGB-D files, train the models.

    fcm-people detect --depth D.png [--color C.png] --intrinsics fx,fy,cx,cy \
        [--floor-plane a,b,c,d | --sensor-height H [--pitch P] [--roll R]] --json [--overlay out.png]
    fcm-people detect FRAME.pcd [...]
    fcm-people train [--data DIR] [--out models/] [--seed 0]
    fcm-people enrol NAME --depth D.png --color C.png --mask M.png [--depth ... --color ... --mask ...] \
        --intrinsics fx,fy,cx,cy [--floor-plane ... | --sensor-height H] [--negative-depth ...] [--models DIR]
    fcm-people enrol NAME (the same files | --ref ROBOT/FRAME_ID/DOMAIN_ID ...) \
        --to http://HOST:PORT | --to zenoh [--connect E] [--key-prefix P]     (a running service)
    fcm-people targets --to http://HOST:PORT | zenoh [--delete NAME]
    fcm-people serve [--host 127.0.0.1] [--port 8000] [--mode peer|client|router] [--connect E]
        [--listen E] [--config ZENOH.json5] [--no-zenoh] [--models DIR] ...   (flags override FCM_PEOPLE_*)
        [--ros2 NAME[=NAMESPACE] ... | --ros2-config ROBOTS.json | --ros2-discover] [--ros2-domain-id N] ...
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from client.numbers import attach_negative_values
from service.cli_arguments import (
    add_floor_arguments,
    add_model_arguments,
    add_ros2_arguments,
    add_state_argument,
)
from service.core.frame import FloorPlane, Frame, FrameError, Intrinsics
from service.core.models import ModelError

__all__ = ["main"]


# flags whose value may start with a minus sign (a pasted plane or camera matrix)
VALUE_FLAGS = ("--floor-plane", "--intrinsics")


def _floor_from_args(args: argparse.Namespace) -> FloorPlane | None:
    if args.floor_plane is not None and args.sensor_height is not None:
        raise FrameError("give the floor either as --floor-plane or as --sensor-height, not both")
    if args.floor_plane is not None:
        return FloorPlane.parse(args.floor_plane)
    if args.sensor_height is not None:
        return FloorPlane.from_sensor_pose(args.sensor_height, args.pitch, args.roll)
    if args.pitch or args.roll:
        raise FrameError("--pitch and --roll need --sensor-height")
    return None


def _frame_from_args(args: argparse.Namespace) -> Frame:
    from service.core.io import frame_from_files, frame_from_pcd

    floor = _floor_from_args(args)
    intrinsics = Intrinsics.parse(args.intrinsics) if args.intrinsics else None
    if args.pcd is not None:
        if args.depth or args.color:
            raise FrameError("give either a PCD file or --depth/--color images, not both")
        return frame_from_pcd(args.pcd, intrinsics=intrinsics, floor=floor, frame_id=Path(args.pcd).name)
    if not args.depth:
        raise FrameError("nothing to read: give a PCD file or --depth D.png")
    if intrinsics is None:
        raise FrameError("--intrinsics fx,fy,cx,cy is required with --depth (a PCD file carries its own)")
    return frame_from_files(
        args.depth, args.color, intrinsics=intrinsics, floor=floor, frame_id=Path(args.depth).name
    )


def _state_dir(args: argparse.Namespace) -> Path:
    from service.core.loading import default_state_dir

    return Path(args.state_dir) if args.state_dir else default_state_dir()


def _detect(args: argparse.Namespace) -> int:
    import cv2

    from service.core.loading import load_detector
    from service.core.overlay import draw_overlay
    from service.core.results import detection_to_dict

    frame = _frame_from_args(args)
    detector = load_detector(args.models, mode=args.mode, target=args.target, state_dir=_state_dir(args))
    detection = detector.detect(frame)
    if args.overlay:
        image = draw_overlay(detection, frame.depth, frame.color)
        if not cv2.imwrite(str(args.overlay), image[:, :, ::-1]):
            raise FrameError(f"could not write the overlay image {args.overlay}")
    if args.json:
        print(json.dumps(detection_to_dict(detection)))
    else:
        for d in detection.domains:
            target = "" if d.target is None else f"  target {d.target:.3f}{' TARGET' if d.is_target else ''}"
            print(
                f"domain {d.id}: bbox {list(d.box)}  {d.height_m:.2f} x {d.width_m:.2f} m  "
                f"human {d.human:.3f}{' HUMAN' if d.is_human else ''}{target}"
            )
        total = detection.timings["total_ms"]
        print(f"{len(detection.domains)} gated domains of {detection.n_domains}; {total:.1f} ms")
    return 0


def _enrol(args: argparse.Namespace) -> int:
    from client.cli import enrol_remote, example_files, remote_flags_given

    if args.to is not None:  # a running service, through the client library
        return enrol_remote(args)
    remote_only = remote_flags_given(args)
    if remote_only:
        raise ValueError(
            f"{', '.join(remote_only)}: only with --to http://HOST:PORT or --to zenoh (a running service; "
            "--ref names a frame it detected)"
        )

    from service.core.io import frame_from_files
    from service.core.loading import load_detector
    from service.targets import (
        DEFAULT_THRESHOLD,
        EnrolmentError,
        Example,
        TargetRegistry,
        check_name,
        decode_mask,
        enrolment_to_dict,
    )

    try:
        check_name(args.name)
        files = example_files(args)
        floor = _floor_from_args(args)
        if not args.intrinsics:
            raise FrameError("--intrinsics fx,fy,cx,cy is required with --depth")
        intrinsics = Intrinsics.parse(args.intrinsics)
        examples: list[Example] = []
        for role, depth, colour, mask_path, domain_id in files:
            frame = frame_from_files(
                depth, colour, intrinsics=intrinsics, floor=floor, frame_id=Path(depth).name
            )
            mask = None if mask_path is None else decode_mask(Path(mask_path).read_bytes(), mask_path)
            examples.append(Example(frame, mask, domain_id, role))  # type: ignore[arg-type]
        state_dir = _state_dir(args)
        detector = load_detector(args.models, mode=args.mode, state_dir=state_dir)
        registry = TargetRegistry.create(detector, state_dir=state_dir, models_dir=args.models)
        threshold = DEFAULT_THRESHOLD if args.threshold is None else args.threshold
        result = registry.enrol(args.name, examples, threshold=threshold, command="fcm-people enrol")
    except EnrolmentError as exc:
        raise ValueError(str(exc)) from None
    if args.json:
        print(json.dumps(enrolment_to_dict(result)))
        return 0
    counts = result.model.provenance["counts"]
    print(
        f"target {args.name} {'replaced' if result.replaced else 'enrolled'}: "
        f"{counts['positives']} positive(s), "
        f"negatives {counts['negatives']}; threshold {result.model.threshold}; "
        f"{result.timings['total_ms']:.1f} ms -> {registry.path(args.name)}"
    )
    for record in result.model.provenance["examples"]:
        print(
            f"  {record['role']} {record['frame_id']}: domain {record['domain_id']} "
            f"({record['domain_pixels']} px, human {record['human']:.3f})"
        )
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return 0


def _add_enrol(commands: argparse._SubParsersAction) -> None:
    from client.cli import add_remote_arguments

    enrol = commands.add_parser(
        "enrol",
        help="learn a target person's clothes from examples, here or in a running service",
        description="Learn target NAME from examples: the i-th --depth, --color and --mask (or --domain-id) "
        "form example i.  Without --to the profile is written to MODELS/targets/NAME.json and a running "
        "service loads it at its next start; with --to http://HOST:PORT or --to zenoh the files are "
        "sent to the running service, which searches for NAME from its next frame on.  With --to, "
        "--ref ROBOT/FRAME_ID/DOMAIN_ID instead names a domain of a frame the service detected "
        "recently (robot http for frames sent to /v1/detect): nothing is uploaded.",
    )
    enrol.add_argument("name", help="target name, [a-z0-9_-]{1,64}")
    enrol.add_argument("--depth", action="append", help="16-bit depth image, mm (repeat per example)")
    enrol.add_argument("--color", action="append", help="colour image registered to the depth (repeat)")
    enrol.add_argument("--mask", action="append", help="mask image, nonzero = the target person (repeat)")
    enrol.add_argument(
        "--domain-id", type=int, action="append", help="instead of --mask: the person's domain id"
    )
    enrol.add_argument("--negative-depth", action="append", help="negative example depth (repeat)")
    enrol.add_argument("--negative-color", action="append", help="negative example colour (repeat)")
    enrol.add_argument("--negative-mask", action="append", help="negative example mask (repeat)")
    enrol.add_argument("--negative-domain-id", type=int, action="append", help="negative example domain id")
    enrol.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels (required with --depth)")
    add_floor_arguments(enrol)
    enrol.add_argument(
        "--ref",
        action="append",
        metavar="ROBOT/FRAME_ID/DOMAIN_ID",
        help="with --to: a domain of a frame the service detected recently (repeat), instead of files",
    )
    enrol.add_argument(
        "--negative-ref", action="append", metavar="ROBOT/FRAME_ID/DOMAIN_ID", help="with --to: a negative"
    )
    enrol.add_argument("--threshold", type=float, help="decision threshold (default: 0.65, the service's)")
    add_model_arguments(enrol, target=False, zenoh_mode=True)
    enrol.add_argument(
        "--json", action="store_true", help="print the enrolment (the service's reply) as JSON"
    )
    add_remote_arguments(enrol, required=False)
    enrol.set_defaults(handler=_enrol)


def _train(args: argparse.Namespace) -> int:
    from service.training import train_command

    return train_command(args)


# serve flag -> Settings field; flags left out keep the environment's (or the default) value
_SERVE_FLAGS = {
    "models": "models_dir",
    "state_dir": "state_dir",
    "pipeline": "mode",
    "target": "target",
    "host": "host",
    "port": "port",
    "zenoh": "zenoh_enabled",
    "mode": "zenoh_mode",
    "connect": "zenoh_connect",
    "listen": "zenoh_listen",
    "config": "zenoh_config",
    "key_prefix": "key_prefix",
    "max_body_bytes": "max_body_bytes",
    "max_frame_pixels": "max_frame_pixels",
    "body_timeout": "body_timeout_s",
    "workers": "workers",
    "processes": "detect_processes",
    "max_inflight": "max_inflight",
    "api_token_file": "api_token_file",
    "token_for_detect": "token_for_detect",
    "log_level": "log_level",
    "log_format": "log_format",
    "ros2": "ros2",
    "ros2_config": "ros2_config",
    "ros2_discover": "ros2_discover",
    "ros2_domain_id": "ros2_domain_id",
    "ros2_distro": "ros2_distro",
    "ros2_depth_topic": "ros2_depth_topic",
    "ros2_color_topic": "ros2_color_topic",
    "ros2_camera_info_topic": "ros2_camera_info_topic",
    "ros2_slop": "ros2_slop_s",
}


def _serve(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from service.app import run
    from service.settings import Settings

    overrides = {field: getattr(args, flag) for flag, field in _SERVE_FLAGS.items()}
    try:
        settings = Settings(**{k: v for k, v in overrides.items() if v is not None})
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'settings'}: {e['msg'].removeprefix('Value error, ')}"
            for e in exc.errors()
        )
        raise ValueError(f"invalid settings: {problems}") from None
    return run(settings)


def _add_serve(commands: argparse._SubParsersAction) -> None:
    serve = commands.add_parser(
        "serve",
        help="run the HTTP and Zenoh service",
        description="Run the service: HTTP (uvicorn) and Zenoh, models loaded once. Every flag "
        "overrides its FCM_PEOPLE_* environment variable (e.g. --port / FCM_PEOPLE_PORT; --pipeline is "
        "FCM_PEOPLE_MODE and --mode, the Zenoh mode, FCM_PEOPLE_ZENOH_MODE).",
    )
    serve.add_argument("--host", help="HTTP bind address (default 127.0.0.1; 0.0.0.0 in containers)")
    serve.add_argument("--port", type=int, help="HTTP port (default 8000)")
    serve.add_argument(
        "--models", help="model directory (default: $FCM_PEOPLE_MODELS or the shipped models/)"
    )
    add_state_argument(serve)
    serve.add_argument("--pipeline", choices=["default", "paper"], help="pipeline variant (default: default)")
    serve.add_argument("--target", help="target colour model file")
    zenoh = serve.add_argument_group("Zenoh (flags as in zenoh's own tools)")
    zenoh.add_argument("--mode", "-m", choices=["peer", "client", "router"], help="Zenoh mode (default peer)")
    zenoh.add_argument("--connect", "-e", action="append", help="endpoint to connect to (repeatable)")
    zenoh.add_argument("--listen", "-l", action="append", help="endpoint to listen on (repeatable)")
    zenoh.add_argument("--config", "-c", help="Zenoh JSON5 configuration file")
    zenoh.add_argument("--key-prefix", help="key expressions <prefix>/<robot>/frame ... (default fcm)")
    zenoh.add_argument(
        "--no-zenoh", dest="zenoh", action="store_const", const=False, help="HTTP only, no Zenoh session"
    )
    limits = serve.add_argument_group("limits")
    limits.add_argument("--max-body-bytes", type=int, help="largest HTTP body (default 16 MiB)")
    limits.add_argument("--max-frame-pixels", type=int, help="largest H*W of a frame (default 4096*4096)")
    limits.add_argument("--body-timeout", type=float, help="seconds to wait for a request body (default 30)")
    limits.add_argument(
        "--workers", type=int, help="detection threads (default 0: one, or one per detection process)"
    )
    limits.add_argument(
        "--processes",
        type=int,
        help="detection worker processes (0: detect in the threads; default from the settings)",
    )
    limits.add_argument("--max-inflight", type=int, help="HTTP detections admitted at once (default 8)")
    add_ros2_arguments(serve)
    access = serve.add_argument_group("who may change targets (the token itself: $FCM_PEOPLE_API_TOKEN)")
    access.add_argument("--api-token-file", help="file holding the API token to enrol and delete targets")
    access.add_argument(
        "--token-for-detect", action="store_true", default=None, help="detection needs the token too"
    )
    logs = serve.add_argument_group("logs")
    logs.add_argument("--log-level", help="DEBUG, INFO (default), WARNING or ERROR")
    logs.add_argument("--log-format", choices=["text", "json"], help="text (default) or json lines")
    serve.set_defaults(handler=_serve)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fcm-people", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)

    detect = commands.add_parser("detect", help="detect people in one RGB-D frame from files")
    detect.add_argument("pcd", nargs="?", help="an organized PCD file (instead of --depth/--color)")
    detect.add_argument("--depth", help="16-bit depth image in millimetres (PNG or TIFF)")
    detect.add_argument("--color", help="colour image registered to the depth image (PNG or JPEG)")
    detect.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels (estimated from a PCD when omitted)")
    add_floor_arguments(detect)
    detect.add_argument("--json", action="store_true", help='print {"domains": [...]} as JSON')
    detect.add_argument("--overlay", help="write an overlay PNG of the contours and memberships")
    add_model_arguments(detect)
    detect.set_defaults(handler=_detect)

    train = commands.add_parser("train", help="train the shape models from ../shared/data")
    train.add_argument("--data", help="data directory (default: $FCM_PEOPLE_DATA or ../shared/data)")
    train.add_argument("--out", default=None, help="where to write the model files (default: models/)")
    train.add_argument("--seed", type=int, default=0, help="seed of the paper's random initial memberships")
    train.add_argument("--folds", type=int, default=5, help="cross-validation folds of the report")
    train.add_argument(
        "--report-only", action="store_true", help="print the evaluation table, write no model"
    )
    train.set_defaults(handler=_train)

    from service.evaluation.cli import add_dataset_parser, add_evaluate_parser

    add_evaluate_parser(commands)
    add_dataset_parser(commands)

    from client.cli import add_client_parsers

    add_client_parsers(commands)
    _add_enrol(commands)

    _add_serve(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(attach_negative_values(argv, VALUE_FLAGS))
    try:
        return int(args.handler(args))
    except (FrameError, ModelError, ValueError, FileNotFoundError) as exc:
        print(f"fcm-people {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of stdout went away (| head): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
