"""Build the compiled segmentation kernel (``service/core/_segment.pyx``) with Cython.

Everything else about the package is in ``pyproject.toml``; setuptools reads this file only for
the extension module.  ``pip install .`` and ``pip install -e .`` compile it, which needs a C
compiler and the Python headers; without them the build stops with one message naming the
Debian packages.
"""

from __future__ import annotations

import sys

from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# The kernel's float32 arithmetic must round like numpy's (one rounding per operation): no
# fused multiply-add contraction, no fast-math.
if sys.platform == "win32":
    COMPILE_ARGS = ["/O2", "/fp:precise"]
else:
    COMPILE_ARGS = ["-O3", "-ffp-contract=off", "-fno-fast-math"]

NO_COMPILER = (
    "fcm-people compiles its segmentation kernel (service/core/_segment.pyx) from C and could not: "
    "{error}.  Install a C compiler and the Python headers, on Debian or Ubuntu "
    "'apt-get install gcc python3-dev' (for a pyenv or python.org build of Python the headers come "
    "with it: gcc alone), then install again."
)


class BuildKernel(build_ext):
    """``build_ext`` with one clear message when there is no working C compiler."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as error:  # distutils raises several unrelated types for the same cause
            if type(error).__name__ in {"CompileError", "DistutilsExecError", "DistutilsPlatformError",
                                         "LinkError", "CCompilerError"}:  # fmt: skip
                sys.exit(NO_COMPILER.format(error=error))
            raise


setup(
    ext_modules=cythonize(
        [Extension("service.core._segment", ["service/core/_segment.pyx"], extra_compile_args=COMPILE_ARGS)],
        compiler_directives={"language_level": "3"},
        build_dir="build/cython",
    ),
    cmdclass={"build_ext": BuildKernel},
)
