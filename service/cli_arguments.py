"""Command-line arguments shared by several ``fcm-people`` sub-commands."""

from __future__ import annotations

import argparse

__all__ = ["add_floor_arguments", "add_model_arguments", "add_state_argument"]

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


def add_model_arguments(parser: argparse.ArgumentParser, *, target: bool = True) -> None:
    """``--models DIR``, ``--state-dir DIR``, ``--pipeline default|paper`` (alias ``--mode``) and
    ``--target FILE``."""
    parser.add_argument(
        "--models", help="model directory (default: $FCM_PEOPLE_MODELS or the shipped models/)"
    )
    add_state_argument(parser)
    parser.add_argument(
        "--pipeline",
        "--mode",
        dest="mode",
        choices=["default", "paper"],
        default="default",
        help="pipeline variant: the project's default or the paper's method as written",
    )
    if target:
        parser.add_argument("--target", help="target colour model file")
