"""The check that a compiled kernel was built from the source beside it.

Each ``service/core/_<name>.pyx`` holds a ``KERNEL_VERSION`` that is raised whenever its
arguments or answers change; the Python module that calls it states the version it was written
for.  An editable install keeps the built module of an older checkout until ``pip install -e .``
runs again, so a mismatch is refused at import with what to do, instead of a wrong answer or a
``TypeError`` deep in a frame.
"""

from __future__ import annotations

from types import ModuleType

__all__ = ["require_kernel"]


def require_kernel(module: ModuleType, expected: int) -> None:
    """Raise ``ImportError`` unless ``module.KERNEL_VERSION == expected``.

    Parameters
    ----------
    module : module
        The compiled kernel, such as ``service.core._segment``.
    expected : int
        The kernel version the caller was written for.
    """
    found = getattr(module, "KERNEL_VERSION", None)
    if found != expected:
        name = module.__name__.rsplit(".", 1)[-1]
        raise ImportError(
            f"service/core/{name} is built from another version of {name}.pyx (kernel version "
            f"{found}, expected {expected}): rebuild it with 'pip install -e .' (or 'pip install .')"
        )
