"""The one parser for pasted intrinsics and floor planes (``client.numbers``), and the command
lines that read them: what PCL and ROS users copy from their tools is accepted, the rest is
refused with one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from servers import run_cli

from client.capture import CameraIntrinsics
from client.numbers import attach_negative_values, parse_intrinsics, parse_plane
from service.core.frame import FloorPlane, FrameError, Intrinsics

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

PERSON = Path(__file__).resolve().parent / "fixtures" / "person.pcd"


@pytest.mark.parametrize(
    "text",
    [
        "525,525,319.5,239.5",
        "525 525 319.5 239.5",
        "(525, 525, 319.5, 239.5)",
        "[525.0, 525.0, 319.5, 239.5]",
        "525;525;319.5;239.5",
        # a ROS camera_info K, as `ros2 topic echo` prints it
        "[525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]",
        "525 0 319.5\n0 525 239.5\n0 0 1",
    ],
)
def test_intrinsics_are_read_as_they_are_pasted(text: str) -> None:
    assert parse_intrinsics(text) == (525.0, 525.0, 319.5, 239.5)
    assert Intrinsics.parse(text).as_tuple() == (525.0, 525.0, 319.5, 239.5)
    assert CameraIntrinsics.parse(text).as_tuple() == (525.0, 525.0, 319.5, 239.5)


@pytest.mark.parametrize(
    "text",
    [
        "-0.0103586,0.997011,0.0765,0.78",
        "-0.0103586 0.997011 0.0765 0.78",
        "values[0]: -0.0103586\nvalues[1]: 0.997011\nvalues[2]: 0.0765\nvalues[3]: 0.78",  # PCL's printout
        "[-0.0103586, 0.997011, 0.0765, 0.78]",
    ],
)
def test_floor_planes_are_read_as_pcl_prints_them(text: str) -> None:
    assert parse_plane(text) == (-0.0103586, 0.997011, 0.0765, 0.78)
    assert FloorPlane.parse(text).d == pytest.approx(0.78, rel=1e-3)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("1,2,3", "expected 4 numbers"),
        ("a,b,c,d", "expected 4 numbers"),
        ("1,2,3,4x", "expected 4 numbers"),
        ("1,2,3,inf", "finite"),
        ("1,2,3,nan", "finite"),
        ("1,2,3,4,5", "expected 4 numbers"),
    ],
)
def test_what_is_not_four_numbers_is_refused_with_its_reason(text: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_plane(text)
    with pytest.raises(FrameError, match=words):
        FloorPlane.parse(text)


def test_a_camera_matrix_must_be_a_pinhole_one() -> None:
    with pytest.raises(ValueError, match="0, 0 0 1"):
        parse_intrinsics("525 0 319.5 0 525 239.5 0 0 2")
    with pytest.raises(ValueError, match="skew"):
        parse_intrinsics("525 1 319.5 0 525 239.5 0 0 1")
    with pytest.raises(ValueError, match="positive"):
        CameraIntrinsics.parse("0,525,319.5,239.5")


def test_a_negative_value_after_its_flag_is_attached_to_it() -> None:
    argv = ["detect", "--floor-plane", "-0.01,0.99,0.07,0.7", "--json", "--intrinsics", "525,525,320,240"]
    assert attach_negative_values(argv, ("--floor-plane", "--intrinsics")) == [
        "detect",
        "--floor-plane=-0.01,0.99,0.07,0.7",
        "--json",
        "--intrinsics",
        "525,525,320,240",
    ]
    assert attach_negative_values(["--floor-plane", "--json"], ("--floor-plane",)) == [
        "--floor-plane",
        "--json",
    ]


def test_detect_takes_a_plane_pasted_from_pcl_and_a_ros_camera_matrix() -> None:
    k = "[525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0]"
    done = run_cli(
        "detect", str(PERSON), "--intrinsics", k, "--floor-plane", "-0.0103586,0.997011,0.0765,0.78", "--json"
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["floor"]["source"] == "given"


def test_mode_is_the_zenoh_mode_and_the_pipeline_is_pipeline() -> None:
    wrong = run_cli("detect", str(PERSON), "--mode", "paper")
    assert wrong.returncode == 2 and "--pipeline default|paper" in wrong.stderr.strip().splitlines()[-1]
    right = run_cli("detect", str(PERSON), "--pipeline", "paper", "--json")
    assert right.returncode == 0, right.stderr
