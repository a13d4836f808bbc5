"""Packaging as a user meets it: the wheel carries the compiled kernels and the shipped models
(package data) and runs outside the source tree with the editable install's results, writing
what it learns to the state directory only; a missing C compiler stops ``pip install`` with one line
naming the Debian package; a kernel built from another version of ``_segment.pyx`` is refused.

Each build runs ``pip`` as a user does (its isolated build environment with ``setuptools`` and
``Cython`` from ``[build-system]``, fetched from the index pip is configured with), on a copy of
the sources in a temporary directory, since setuptools writes ``build/`` and ``*.egg-info`` beside
``setup.py``: nothing is written into the work tree.  The wheel is built once for the module;
compiling the kernels at -O3 is most of the time this file takes (about 25 s for one kernel on
two cores; each kernel adds 6-12 s of gcc).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fixture_frames import person_frame
from servers import run_cli

pytestmark = pytest.mark.integration  # starts servers, sessions or commands

REPO = Path(__file__).resolve().parents[1]
PERSON = REPO / "tests" / "fixtures" / "person.pcd"
EXT_SUFFIX = sysconfig.get_config_var("EXT_SUFFIX")


def _c_compiler() -> str | None:
    """The compiler setuptools would call (``$CC``, else the one Python was built with), if found."""
    command = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    return shutil.which(shlex.split(command)[0])


needs_compiler = pytest.mark.skipif(
    _c_compiler() is None, reason="no C compiler to build the kernel with (Debian: apt-get install gcc)"
)


def _copy_sources(dest: Path, *, cythonized: bool = False) -> Path:
    """What a source distribution holds, without this tree's build products; with ``cythonized``,
    also the C that ``pip install -e .`` generated here (``build/cython``), which setup.py's
    cythonize reuses while it is newer than its ``.pyx`` (mtimes are copied)."""
    dest.mkdir(parents=True)
    for name in ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, dest / name)
    for name in ("service", "client", "models"):
        shutil.copytree(
            REPO / name, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.pyd", "*.c")
        )
    if cythonized and (REPO / "build" / "cython").is_dir():
        shutil.copytree(REPO / "build" / "cython", dest / "build" / "cython")
    return dest


def _pip(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "pip", "--disable-pip-version-check", *args]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)


def _run(args: list[str], *, cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def _outside(target: Path) -> dict[str, str]:
    """An environment that sees the installed wheel first and nothing of the work tree.

    ``PYTHONPATH`` comes before site-packages, whose editable-install finder only answers what
    the path did not; the models are the wheel's package data (no ``FCM_PEOPLE_MODELS``), and the
    state directory is a folder of the test's own.
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "FCM_PEOPLE_"))}
    env.update(
        PYTHONPATH=str(target), PYTHONNOUSERSITE="1", FCM_PEOPLE_STATE_DIR=str(target.parent / "state")
    )
    return env


def _without_timings(stdout: str) -> dict[str, Any]:
    result = json.loads(stdout)
    result.pop("timings")
    return result


@dataclass(frozen=True)
class Installed:
    wheel: Path
    target: Path  # pip install --target: the packages, and bin/fcm-people


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    root = tmp_path_factory.mktemp("packaging")
    sources = _copy_sources(root / "src")
    built = _pip("wheel", "--no-deps", "--wheel-dir", str(root / "dist"), str(sources))
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    (wheel,) = (root / "dist").glob("fcm_people-*.whl")
    target = root / "target"
    install = _pip("install", "--no-deps", "--no-index", "--target", str(target), str(wheel))
    assert install.returncode == 0, install.stderr
    return Installed(wheel, target)


@needs_compiler
def test_wheel_holds_the_compiled_kernels_not_their_c_source(installed: Installed) -> None:
    names = zipfile.ZipFile(installed.wheel).namelist()
    kernels = sorted(name.removesuffix(".pyx") for name in names if name.endswith(".pyx"))
    assert "service/core/_segment" in kernels
    assert [name for name in kernels if f"{name}{EXT_SUFFIX}" not in names] == []
    assert not [name for name in names if name.endswith(".c")]
    assert not [name for name in names if name.startswith(("tests/", "build/", "models/"))]
    shipped = sorted(p.name for p in (REPO / "models").glob("*.json"))
    assert (
        sorted(n.removeprefix("service/models/") for n in names if n.startswith("service/models/")) == shipped
    )


@needs_compiler
def test_installed_wheel_runs_outside_the_tree_like_the_editable_install(
    installed: Installed, tmp_path: Path
) -> None:
    env = _outside(installed.target)
    imports = "import service.cli, service.core._segment as k; print(service.cli.__file__); print(k.__file__)"
    where = _run([sys.executable, "-c", imports], cwd=tmp_path, env=env)
    assert where.returncode == 0, where.stderr
    for path in where.stdout.split():
        assert Path(path).is_relative_to(installed.target), where.stdout

    from_wheel = _run(
        [str(installed.target / "bin" / "fcm-people"), "detect", str(PERSON), "--json"], cwd=tmp_path, env=env
    )
    assert from_wheel.returncode == 0, from_wheel.stderr
    editable = run_cli("detect", str(PERSON), "--json")
    assert editable.returncode == 0, editable.stderr
    wheel_result = _without_timings(from_wheel.stdout)
    assert wheel_result["domains"], "no domain in person.pcd"
    assert wheel_result == _without_timings(editable.stdout)


@needs_compiler
def test_the_installed_wheel_enrols_into_the_state_directory_only(
    installed: Installed, tmp_path: Path
) -> None:
    env = _outside(installed.target)
    state = tmp_path / "state"
    before = sorted(p.relative_to(installed.target) for p in installed.target.rglob("*") if p.is_file())
    frame = person_frame()  # the person of person.pcd is domain 0; its clothes painted navy
    cv2.imwrite(str(tmp_path / "depth.png"), frame.depth)
    cv2.imwrite(str(tmp_path / "color.png"), np.full((*frame.depth.shape, 3), (128, 0, 0), np.uint8))
    k = frame.intrinsics
    files = [
        "--depth",
        str(tmp_path / "depth.png"),
        "--color",
        str(tmp_path / "color.png"),
        "--domain-id",
        "0",
    ]
    command = [str(installed.target / "bin" / "fcm-people"), "enrol", "navy", *files]
    command += ["--intrinsics", f"{k.fx},{k.fy},{k.cx},{k.cy}", "--state-dir", str(state)]
    enrol = _run(command, cwd=tmp_path, env=env)
    assert enrol.returncode == 0, enrol.stderr
    assert [p.name for p in (state / "targets").iterdir()] == ["navy.json"]
    after = sorted(p.relative_to(installed.target) for p in installed.target.rglob("*") if p.is_file())
    assert [p for p in after if p not in before and "__pycache__" not in p.parts] == []


@needs_compiler
def test_a_kernel_built_from_another_version_is_refused(installed: Installed, tmp_path: Path) -> None:
    """The check of ``labelling.py`` against the real compiled module: ``_KERNEL_VERSION`` raised
    as it is beside a changed ``_segment.pyx``, the module left as it was built."""
    target = tmp_path / "target"
    shutil.copytree(installed.target, target, ignore=shutil.ignore_patterns("__pycache__"))
    labelling = target / "service" / "core" / "labelling.py"
    source = labelling.read_text()
    found = re.search(r"^_KERNEL_VERSION = (\d+)$", source, re.MULTILINE)
    assert found is not None, "labelling.py has no _KERNEL_VERSION = N line"
    built = int(found.group(1))
    labelling.write_text(source.replace(found.group(0), f"_KERNEL_VERSION = {built + 1}", 1))
    stale = _run([sys.executable, "-c", "import service.core.labelling"], cwd=tmp_path, env=_outside(target))
    assert stale.returncode == 1
    last = stale.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: "), stale.stderr
    assert f"kernel version {built}, expected {built + 1}" in last
    assert "'pip install -e .'" in last


def test_missing_compiler_stops_pip_install_with_one_line(tmp_path: Path) -> None:
    sources = _copy_sources(tmp_path / "src", cythonized=True)  # Cython's seconds are not the point
    env = {**os.environ, "CC": "/nonexistent/cc"}
    result = _pip("install", "--no-deps", "--target", str(tmp_path / "target"), str(sources), env=env)
    assert result.returncode == 1
    shown = result.stdout + result.stderr
    message = (
        "error: fcm-people cannot compile its Cython kernels (service/core/*.pyx): no C compiler "
        "('/nonexistent/cc' not found). Install one (Debian or Ubuntu: apt-get install gcc) and "
        "install fcm-people again."
    )
    assert [line.strip() for line in shown.splitlines() if "fcm-people cannot compile" in line] == [message]
    assert "Traceback" not in shown
    # the line ends setuptools' part of the log pip shows: kernel first, before build_py's copying
    box = shown[shown.index("did not run successfully") : shown.index("[end of output]")]
    assert box.strip().splitlines()[-1].strip() == message
    assert "copying" not in box
    assert not (tmp_path / "target" / "service").exists()
