"""Command-line arguments shared by several ``fcm-people`` sub-commands."""

from __future__ import annotations

import argparse

__all__ = ["add_floor_arguments", "add_model_arguments", "add_ros2_arguments", "add_state_argument"]

STATE_HELP = (
    "where enrolled targets are kept (default: $FCM_PEOPLE_STATE_DIR, else the platform's per-user "
    "state folder, ~/.local/state/fcm-people on Linux)"
)


def add_state_argument(parser: argparse.ArgumentParser) -> None:
    """``--state-dir DIR``: the state directory (enrolled targets)."""
    parser.add_argument("--state-dir", help=STATE_HELP)


def add_floor_arguments(parser: argparse.ArgumentParser) -> None:
    """``--floor-plane a,b,c,d`` or ``--sensor-height H [--pitch P] [--roll R]``."""
    parser.add_argument("--floor-plane", help="a,b,c,d of the floor plane in the camera frame, metres")
    parser.add_argument("--sensor-height", type=float, help="camera height above the floor, metres")
    parser.add_argument("--pitch", type=float, default=0.0, help="camera pitch, degrees (down is positive)")
    parser.add_argument("--roll", type=float, default=0.0, help="camera roll, degrees")


class _NotThePipeline(argparse.Action):
    """``--mode`` where it is not the Zenoh mode: say which flag is meant."""

    def __call__(self, parser: argparse.ArgumentParser, *args: object, **kwargs: object) -> None:
        parser.error(
            "--mode is the Zenoh mode (peer or client: serve, send, enrol --to zenoh); "
            "the pipeline variant is --pipeline default|paper"
        )


def add_model_arguments(
    parser: argparse.ArgumentParser, *, target: bool = True, zenoh_mode: bool = False
) -> None:
    """``--models DIR``, ``--state-dir DIR``, ``--pipeline default|paper`` and ``--target FILE``.

    ``--mode`` is the Zenoh mode in every command that has one (``serve``, ``send``, ``enrol``);
    elsewhere (``zenoh_mode`` False) it is refused with a message naming ``--pipeline``."""
    parser.add_argument(
        "--models", help="model directory (default: $FCM_PEOPLE_MODELS or the shipped models/)"
    )
    add_state_argument(parser)
    parser.add_argument(
        "--pipeline",
        dest="mode",
        choices=["default", "paper"],
        default="default",
        help="pipeline variant: the project's default or the paper's method as written",
    )
    if target:
        parser.add_argument("--target", help="target colour model file")
    if not zenoh_mode:
        parser.add_argument("--mode", nargs="?", action=_NotThePipeline, help=argparse.SUPPRESS)


def add_ros2_arguments(parser: argparse.ArgumentParser) -> None:
    """``serve``'s ROS 2 flags (docs/ros2.md); unset flags keep the FCM_PEOPLE_ROS2_* values."""
    ros2 = parser.add_argument_group("ROS 2 robots over rmw_zenoh (docs/ros2.md)")
    ros2.add_argument(
        "--ros2",
        action="append",
        metavar="NAME[=NAMESPACE]",
        help="serve a ROS 2 robot: its camera topics in NAMESPACE (default /); repeatable",
    )
    ros2.add_argument("--ros2-config", help="JSON file of robots and their topics")
    ros2.add_argument(
        "--ros2-discover",
        action="store_const",
        const=True,
        help="also serve every namespace whose depth topic a ROS 2 node publishes",
    )
    ros2.add_argument("--ros2-domain-id", type=int, help="ROS domain id (default $ROS_DOMAIN_ID or 0)")
    ros2.add_argument(
        "--ros2-distro",
        choices=["humble", "jazzy", "kilted", "rolling"],
        help="the robots' distribution (default jazzy; humble: no type hashes in keys)",
    )
    ros2.add_argument("--ros2-depth-topic", help="depth image topic, relative to the namespace")
    ros2.add_argument("--ros2-color-topic", help="registered colour topic ('' for none)")
    ros2.add_argument("--ros2-camera-info-topic", help="the depth image's camera_info topic")
    ros2.add_argument(
        "--ros2-slop", type=float, help="largest depth-colour stamp difference, s (default 0.05)"
    )
