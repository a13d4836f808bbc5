"""The one parser for the numbers people paste: intrinsics and floor planes.

Both sides read them with these functions: the client's ``--intrinsics`` and the service's
``--intrinsics`` / ``--floor-plane`` flags and form fields.  What is accepted is what PCL and ROS
users copy from their tools:

- ``525,525,319.5,239.5``, ``525 525 319.5 239.5``, ``(525, 525, 319.5, 239.5)`` or
  ``[525.0, 525.0, ...]``: numbers separated by commas, spaces or semicolons, in optional
  brackets;
- for intrinsics, also the nine numbers of a ROS ``camera_info`` ``K`` (``k``) matrix,
  ``[fx, 0, cx, 0, fy, cy, 0, 0, 1]``, as ``ros2 topic echo`` prints it;
- for a floor plane, PCL's ``ModelCoefficients`` printed one value per line or on one line
  (``values[]`` and the ``values[0]: ...`` prefixes are left out).

A value that starts with a minus sign after a flag (``--floor-plane -0.0103586,0.997011,...``)
is what :func:`attach_negative_values` lets ``argparse`` read.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

__all__ = ["attach_negative_values", "parse_intrinsics", "parse_numbers", "parse_plane"]

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:inf|nan)\w*", re.IGNORECASE)
_LABEL = re.compile(r"values\s*\[\s*\d*\s*\]\s*:?", re.IGNORECASE)  # PCL's "values[0]: " prefixes
_SEPARATORS = re.compile(r"^[\s,;()\[\]]*$")


def parse_numbers(text: str, counts: Sequence[int], what: str) -> tuple[float, ...]:
    """The finite numbers of ``text``, as many as one of ``counts``; ``ValueError`` naming
    ``what`` otherwise (also for anything in ``text`` that is not a number or a separator)."""
    body = _LABEL.sub(" ", str(text))
    found = _NUMBER.findall(body)
    leftover = _NUMBER.sub(" ", body)
    expected = " or ".join(str(c) for c in counts)
    if not _SEPARATORS.match(leftover) or len(found) not in counts:
        raise ValueError(f"{what}: expected {expected} numbers (separated by commas or spaces), got {text!r}")
    try:
        values = tuple(float(v) for v in found)
    except ValueError:
        raise ValueError(f"{what}: expected {expected} numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{what}: values must be finite, got {text!r}")
    return values


def parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` from ``"fx,fy,cx,cy"`` or a 3x3 camera matrix ``K`` in row order."""
    values = parse_numbers(text, (4, 9), "intrinsics (fx,fy,cx,cy, or the 9 numbers of K)")
    if len(values) == 9:
        fx, skew, cx, zero1, fy, cy, zero2, zero3, one = values
        if (zero1, zero2, zero3, one) != (0.0, 0.0, 0.0, 1.0):
            raise ValueError(f"intrinsics: a camera matrix K must end its rows with 0, 0 0 1; got {text!r}")
        if skew != 0.0:
            raise ValueError(f"intrinsics: a camera matrix K with skew ({skew}) is not supported: {text!r}")
        return fx, fy, cx, cy
    fx, fy, cx, cy = values
    return fx, fy, cx, cy


def parse_plane(text: str) -> tuple[float, float, float, float]:
    """``(a, b, c, d)`` of ``a x + b y + c z + d = 0`` from ``"a,b,c,d"`` or PCL's printout."""
    a, b, c, d = parse_numbers(text, (4,), "floor plane (a,b,c,d)")
    return a, b, c, d


def attach_negative_values(argv: Sequence[str], flags: Sequence[str]) -> list[str]:
    """``argv`` with ``FLAG VALUE`` joined into ``FLAG=VALUE`` for each of ``flags`` whose value
    starts with ``-`` and a digit or ``.`` (a negative number, which ``argparse`` would take for
    an option)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg in flags and i + 1 < len(argv) and re.match(r"-[\d.]", argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out
