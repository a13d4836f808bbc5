"""Build the compiled kernels (``service/core/*.pyx``) with Cython, and ship the models.

Everything else about the package is in ``pyproject.toml``; setuptools reads this file for the
extension modules and for :class:`BuildWithModels`, which copies the repository's ``models/*.json``
into the built package as ``service/models/`` (package data: a wheel, and the Docker image built
from it, find them there; a source checkout or editable install reads ``models/`` itself).
``pip install .`` and ``pip install -e .`` compile the kernels, which needs a C compiler and the
Python headers; without them the build stops with one message naming the Debian packages
(``BuildKernel``).
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path
from typing import NoReturn

from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build import build
from setuptools.command.build_ext import build_ext
from setuptools.command.build_py import build_py
from setuptools.errors import CCompilerError, CompileError, ExecError, LinkError, PlatformError

# The kernel's float32 arithmetic must round like numpy's (one rounding per operation): no
# fused multiply-add contraction, no fast-math.
if sys.platform == "win32":
    COMPILE_ARGS = ["/O2", "/fp:precise"]
else:
    COMPILE_ARGS = ["-O3", "-ffp-contract=off", "-fno-fast-math"]

# The compiled kernels, each service/core/<name>.pyx with its .pyi stub: segmentation (§2.1),
# outline (masks, dilation, border following), Fourier resampling, colour-table gather, the
# contours' JSON text, the floor fit's loops and the person candidates and checks (top
# profiles, heads, solidity).
KERNELS = ("_segment", "_outline", "_fourier", "_colour", "_results", "_floor", "_person")


def _stop(problem: str, debian_packages: str, what: str = "Install one") -> NoReturn:
    """End the build with one line (pip shows it last in its "did not run successfully" box)."""
    sys.exit(
        f"error: fcm-people cannot compile its Cython kernels (service/core/*.pyx): {problem}. "
        f"{what} (Debian or Ubuntu: apt-get install {debian_packages}) and install fcm-people again."
    )


class BuildKernel(build_ext):
    """``build_ext`` that names the missing Debian package instead of a compiler traceback.

    Before compiling it checks that the compiler setuptools will call exists (``$CC``, else the
    one Python was built with) and that ``Python.h`` is on the include path; a compiler that
    exists but fails (no C library headers, say) is reported after its own messages.
    """

    def build_extensions(self) -> None:
        command = getattr(self.compiler, "compiler_so", None)  # unix compilers; MSVC has none
        if command and shutil.which(command[0]) is None:
            _stop(f"no C compiler ({command[0]!r} not found)", "gcc")
        if command and not any(os.path.isfile(os.path.join(d, "Python.h")) for d in self.include_dirs):
            _stop(
                f"no Python headers (no Python.h in {os.pathsep.join(self.include_dirs)})",
                f"python3.{sys.version_info.minor}-dev",
                "Install them",
            )
        try:
            super().build_extensions()
        except PlatformError as error:  # no compiler found at all (MSVC on Windows)
            _stop(f"no C compiler ({error})", "gcc")
        except (CompileError, LinkError, ExecError, CCompilerError):
            compiler = repr(command[0]) if command else "the C compiler"
            _stop(f"{compiler} failed (its messages are above)", "gcc libc6-dev", "Check that it compiles C")


class BuildKernelFirst(build):
    """``build`` with the kernels first, so that a missing compiler is reported before the
    hundred lines of ``build_py`` copying (pip shows the whole log of a failed build)."""

    sub_commands = sorted(build.sub_commands, key=lambda command: command[0] != "build_ext")


class BuildWithModels(build_py):
    """``build_py`` that also copies ``models/*.json`` to ``service/models/`` in the build (not in
    an editable install, which reads the repository's ``models/`` in place)."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = Path(self.build_lib) / "service" / "models"
        target.mkdir(parents=True, exist_ok=True)
        models = sorted(Path("models").glob("*.json"))
        if not any(m.name == "shape-default.json" for m in models):
            sys.exit("error: models/shape-default.json is missing: the shipped models must be in models/")
        for model in models:
            self.copy_file(str(model), str(target / model.name))


setup(
    ext_modules=cythonize(
        [
            Extension(f"service.core.{name}", [f"service/core/{name}.pyx"], extra_compile_args=COMPILE_ARGS)
            for name in KERNELS
        ],
        compiler_directives={"language_level": "3"},
        build_dir="build/cython",
    ),
    cmdclass={"build": BuildKernelFirst, "build_ext": BuildKernel, "build_py": BuildWithModels},
    # the kernels compile side by side, one job per core (build_ext -j N still overrides it)
    options={"build_ext": {"parallel": os.cpu_count() or 1}},
)
