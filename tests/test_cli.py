"""``fcm-people detect`` and ``fcm-people train`` as a user runs them."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from servers import run_cli

from service.core.io import read_pcd

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

FIXTURES = Path(__file__).parent / "fixtures"
REPO = Path(__file__).resolve().parents[1]


def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return run_cli(*args, timeout=timeout)


def test_detect_pcd_prints_domains() -> None:
    result = run("detect", str(FIXTURES / "person.pcd"), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    humans = [d for d in data["domains"] if d["is_human"]]
    assert len(humans) == 1
    assert data["timings"]["total_ms"] > 0


def test_detect_images_match_pcd_and_draw_overlay(tmp_path: Path) -> None:
    cloud = read_pcd(FIXTURES / "person.pcd")
    cv2.imwrite(str(tmp_path / "depth.png"), cloud.depth)
    overlay = tmp_path / "overlay.png"
    from_images = run(
        "detect",
        "--depth",
        str(tmp_path / "depth.png"),
        "--intrinsics",
        "525,525,319.5,239.5",
        "--json",
        "--overlay",
        str(overlay),
    )
    assert from_images.returncode == 0, from_images.stderr
    from_pcd = run("detect", str(FIXTURES / "person.pcd"), "--intrinsics", "525,525,319.5,239.5", "--json")
    assert json.loads(from_images.stdout)["domains"] == json.loads(from_pcd.stdout)["domains"]
    image = cv2.imread(str(overlay))
    assert image.shape == (480, 640, 3)
    assert (np.abs(image.astype(int) - image.mean(axis=2, keepdims=True)) > 60).any()  # coloured contours


def test_detect_with_colour_and_floor() -> None:
    result = run(
        "detect",
        "--depth",
        str(FIXTURES / "office1_depth_mm.png"),
        "--color",
        str(FIXTURES / "office1_rgb.png"),
        "--intrinsics",
        "525,525,320,240",
        "--sensor-height",
        "1.2",
        "--pitch",
        "5",
    )
    assert result.returncode == 0, result.stderr
    assert "gated domains of" in result.stdout
    assert "HUMAN" not in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["detect"], "give a PCD file or --depth"),
        (["detect", "--depth", "missing.png", "--intrinsics", "1,1,0,0"], "not found"),
        (
            ["detect", "--depth", str(FIXTURES / "office1_rgb.png"), "--intrinsics", "525,525,320,240"],
            "16-bit",
        ),
        (["detect", "--depth", str(FIXTURES / "office1_depth_mm.png")], "--intrinsics"),
        (
            ["detect", "--depth", str(FIXTURES / "office1_depth_mm.png"), "--intrinsics", "525,525"],
            "expected 4",
        ),
        (
            [
                "detect",
                str(FIXTURES / "person.pcd"),
                "--floor-plane",
                "0,-1,0,1",
                "--sensor-height",
                "1",
            ],
            "not both",
        ),
        (["detect", str(FIXTURES / "person.pcd"), "--models", "/nonexistent"], "model file not found"),
    ],
)
def test_bad_input_gives_a_message_not_a_traceback(args: list[str], message: str) -> None:
    result = run(*args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.shared_data
def test_train_reproduces_the_shipped_models(tmp_path: Path, data_root: Path) -> None:
    """The documented command rebuilds models/ byte for byte."""
    result = run("train", "--data", str(data_root), "--out", str(tmp_path), timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "| default | silhouettes |" in result.stdout
    for name in ("shape-default.json", "shape-paper.json", "shape-report.json"):
        assert (tmp_path / name).read_bytes() == (REPO / "models" / name).read_bytes(), name
