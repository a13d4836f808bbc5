"""Every camera driver that is installed opens without a device and says what to do in one line;
the install hints name packages that exist; failures of the CLI are one line.

The drivers are the real ones (whichever of pyrealsense2, pyk4a, openni, freenect and
pylibfreenect2 this environment has); a backend whose driver is not installed is skipped here
(``tests/test_client.py`` checks the "not installed" messages with the drivers blocked).
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from client.capture import CaptureError, base, k4a, kinect1, kinect2, open_source, openni, realsense

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

REPO = Path(__file__).resolve().parents[1]
DEPTH = REPO / "tests" / "fixtures" / "office1_depth_mm.png"

DRIVERS = {
    "realsense": ("pyrealsense2", r"no RealSense camera found"),
    "k4a": ("pyk4a", r"no Azure Kinect or Orbbec Femto camera found|compiled against NumPy 1\.x"),
    "openni": ("openni", r"no OpenNI2 device found|the OpenNI2 library cannot be loaded"),
    "kinect1": ("freenect", r"no Kinect v1 number 0 found|libfreenect cannot be initialised"),
    "kinect2": ("pylibfreenect2", r"no Kinect v2 found"),
}


@pytest.mark.parametrize("backend", sorted(DRIVERS))
def test_an_installed_driver_without_a_device_says_what_to_do_in_one_line(
    backend: str, capfd: pytest.CaptureFixture[str]
) -> None:
    module, expected = DRIVERS[backend]
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed")
    with pytest.raises(CaptureError) as info:
        open_source(backend).open()
    message = str(info.value)
    assert re.search(expected, message), message
    assert message.startswith(f"{backend}: ") and "\n" not in message and info.value.hint
    assert "OniStatus" not in message and "b'" not in message  # no raw status tuples
    out, err = capfd.readouterr()
    assert "Traceback" not in err and "[error]" not in out  # NumPy's and the SDKs' noise held back


def _apt_packages(text: str) -> list[str]:
    return [p for m in re.findall(r"apt-get install ([a-z0-9.+\- ]+)", text) for p in m.split() if p != "-y"]


def test_the_install_hints_name_debian_packages_that_exist() -> None:
    texts = [realsense.HINT, k4a.HINT, openni.HINT, kinect1.HINT, kinect2.HINT]
    packages = sorted({p for t in texts for p in _apt_packages(t)} | set(base._SYSTEM_LIBRARIES.values()))
    assert set(packages) >= {"libopenni2-dev", "libfreenect-dev", "libusb-1.0-0"}
    assert "python3-freenect" not in packages  # not in Debian 12
    if shutil.which("apt-cache") is None:
        pytest.skip("no apt-cache here")
    known = subprocess.run(["apt-cache", "policy", "libc6"], capture_output=True, text=True).stdout
    if "Candidate: (none)" in known or "Candidate:" not in known:
        pytest.skip("apt's package lists are not fetched here (apt-get update)")
    for package in packages:
        policy = subprocess.run(["apt-cache", "policy", package], capture_output=True, text=True).stdout
        assert "Candidate:" in policy and "Candidate: (none)" not in policy, f"{package}: {policy!r}"


_NO_HTTPX = r"""
import sys

class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "httpx":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, Block())
if sys.argv[1] == "import":
    try:
        import client.http
    except ModuleNotFoundError as exc:
        print(exc)
else:
    from client import cli
    sys.exit(cli.main(sys.argv[2:]))
"""


def _child(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _NO_HTTPX, *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)},
    )


def test_without_httpx_the_http_sender_names_the_extra() -> None:
    child = _child("import")
    assert child.stdout.strip() == (
        'the HTTP sender (client.http) needs httpx, which is not installed: pip install "fcm-people[http]"'
    )
    sent = _child(
        "cli",
        "send",
        "--source",
        f"replay:{DEPTH}",
        "--intrinsics",
        "525,525,320,240",
        "--to",
        "http://127.0.0.1:9",
    )
    assert sent.returncode == 1 and sent.stdout == ""
    assert sent.stderr.splitlines() == [
        "fcm-people send: error: the HTTP sender (client.http) needs httpx, which is not installed: "
        'pip install "fcm-people[http]"'
    ]


@pytest.mark.parametrize(
    "spec", ["realsense:/no/such/walk.db3", "k4a:/no/such/walk.mkv", "kinect2", "webcam"]
)
def test_a_source_that_fails_to_open_prints_one_line_and_no_status(spec: str) -> None:
    child = subprocess.run(
        [
            sys.executable,
            "-m",
            "client.cli",
            "send",
            "--source",
            spec,
            "--to",
            "http://127.0.0.1:9",
            "--wait",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert child.returncode == 1
    lines = child.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fcm-people send: error: "), child.stderr
    assert "sent " not in child.stderr  # no zero status line before the error
