"""RGB-D frames: depth, registered colour, pinhole intrinsics and the floor.

Conventions (used by every stage):

- ``depth`` is ``uint16`` of shape ``(H, W)`` in millimetres; 0 means "no reading".
- ``color`` is ``uint8`` of shape ``(H, W, 3)`` in RGB order, registered to the depth
  image (pixel ``(v, u)`` of both sees the same point), or ``None``.
- Camera frame: x right, y down, z forward (the optical axis), as in PCL and OpenCV.
- The floor is a plane ``a*x + b*y + c*z + d = 0`` in that frame, in metres (PCL's
  ``ground_coeffs`` convention).  Either sign of the coefficients is accepted; they are
  normalised so that the unit normal points up, away from the floor, towards the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from client.numbers import parse_intrinsics, parse_numbers, parse_plane

__all__ = ["FloorPlane", "Frame", "FrameError", "Intrinsics", "parse_floats"]

# Ranges outside which the pipeline's float32 arithmetic would overflow or lose its meaning
# (back-projection divides by fx, fy; heights are d * 1000 mm in float32).  Real cameras and
# robots sit far inside them.
MIN_FOCAL_PX = 1e-3
MAX_FOCAL_PX = 1e12
MAX_PRINCIPAL_PX = 1e9
MAX_FLOOR_DISTANCE_M = 1000.0
# the floor's normal must not be the camera's x axis: the width across the view is measured
# along the x axis projected onto the floor (service.core.floor.floor_axes), which vanishes
MIN_ACROSS = 1e-6


class FrameError(ValueError):
    """A frame, or one of its parts, is not what the pipeline expects."""


def parse_floats(text: str, count: int, what: str) -> tuple[float, ...]:
    """Parse ``"v1,v2,..."`` into exactly ``count`` finite floats, naming ``what`` on error
    (:func:`client.numbers.parse_numbers`: commas, spaces, brackets)."""
    try:
        return parse_numbers(text, (count,), what)
    except ValueError as exc:
        raise FrameError(str(exc)) from None


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the depth camera, in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        values = (self.fx, self.fy, self.cx, self.cy)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise FrameError(f"intrinsics must be finite numbers, got {values}")
        if self.fx <= 0 or self.fy <= 0:
            raise FrameError(f"intrinsics: fx and fy must be positive, got fx={self.fx}, fy={self.fy}")
        if not (MIN_FOCAL_PX <= self.fx <= MAX_FOCAL_PX and MIN_FOCAL_PX <= self.fy <= MAX_FOCAL_PX):
            raise FrameError(
                f"intrinsics: fx and fy must lie in [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:g}] pixels, "
                f"got fx={self.fx}, fy={self.fy}"
            )
        if abs(self.cx) > MAX_PRINCIPAL_PX or abs(self.cy) > MAX_PRINCIPAL_PX:
            raise FrameError(
                f"intrinsics: cx and cy must lie within +-{MAX_PRINCIPAL_PX:g} pixels, "
                f"got cx={self.cx}, cy={self.cy}"
            )

    @classmethod
    def parse(cls, text: str) -> Intrinsics:
        """Read ``"fx,fy,cx,cy"`` or the nine numbers of a camera matrix ``K``
        (:func:`client.numbers.parse_intrinsics`)."""
        try:
            return cls(*parse_intrinsics(text))
        except ValueError as exc:
            raise FrameError(str(exc)) from None

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.fx, self.fy, self.cx, self.cy)


@dataclass(frozen=True)
class FloorPlane:
    """The floor as ``a*x + b*y + c*z + d = 0`` in the camera frame (metres).

    Stored normalised: ``(a, b, c)`` is a unit normal pointing up (the camera at the origin
    lies on its positive side, so ``d`` is the camera's height above the floor in metres).
    """

    a: float
    b: float
    c: float
    d: float

    def __post_init__(self) -> None:
        values = (self.a, self.b, self.c, self.d)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise FrameError(f"floor plane must be four finite numbers, got {values}")
        # scaled by the largest |coefficient| first, so that no square overflows (1e200 ** 2)
        # nor vanishes (1e-200 ** 2)
        largest = max(abs(self.a), abs(self.b), abs(self.c))
        if largest < 1e-300:
            raise FrameError(f"floor plane normal (a, b, c) must not be zero, got {values}")
        a, b, c = self.a / largest, self.b / largest, self.c / largest
        norm = math.sqrt(a * a + b * b + c * c)
        a, b, c, d = a / norm, b / norm, c / norm, self.d / largest / norm
        if not 1e-9 <= abs(d) <= MAX_FLOOR_DISTANCE_M:
            what = "passes through the camera" if abs(d) < 1e-9 else "is too far from the camera"
            raise FrameError(
                f"floor plane {what}: d / |(a, b, c)| = {d:g} m, expected a camera height "
                f"between 1e-9 and {MAX_FLOOR_DISTANCE_M:g} m above the floor (d = 0: the plane "
                f"passes through the camera), got {values}"
            )
        if math.hypot(b, c) < MIN_ACROSS:
            raise FrameError(
                "floor plane normal (a, b, c) is the camera's x axis (the camera rolled by 90 "
                f"degrees): the width across the view is undefined, got {values}"
            )
        sign = 1.0 if d > 0 else -1.0
        object.__setattr__(self, "a", a * sign)
        object.__setattr__(self, "b", b * sign)
        object.__setattr__(self, "c", c * sign)
        object.__setattr__(self, "d", d * sign)

    @classmethod
    def parse(cls, text: str) -> FloorPlane:
        """Read ``"a,b,c,d"``, or the plane as PCL prints it (:func:`client.numbers.parse_plane`)."""
        try:
            return cls(*parse_plane(text))
        except ValueError as exc:
            raise FrameError(str(exc)) from None

    @classmethod
    def from_sensor_pose(cls, height_m: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> FloorPlane:
        """The floor seen by a camera ``height_m`` above it.

        ``pitch_deg`` > 0 tilts the optical axis down towards the floor; ``roll_deg`` > 0 turns
        the camera clockwise about its optical axis, as seen from behind it.  The world's up
        direction in camera coordinates is then
        ``(-sin(roll) cos(pitch), -cos(roll) cos(pitch), -sin(pitch))``, and ``d = height_m``.
        """
        for name, value in (("sensor height", height_m), ("pitch", pitch_deg), ("roll", roll_deg)):
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise FrameError(f"{name} must be a finite number, got {value!r}")
        if not 0 < height_m <= MAX_FLOOR_DISTANCE_M:
            raise FrameError(
                f"sensor height must be positive and at most {MAX_FLOOR_DISTANCE_M:g} "
                f"(metres above the floor), got {height_m}"
            )
        if abs(pitch_deg) >= 90 or abs(roll_deg) >= 90:
            raise FrameError(
                f"pitch and roll must lie in (-90, 90) degrees, got pitch={pitch_deg}, roll={roll_deg}"
            )
        pitch, roll = math.radians(pitch_deg), math.radians(roll_deg)
        up = (-math.sin(roll) * math.cos(pitch), -math.cos(roll) * math.cos(pitch), -math.sin(pitch))
        return cls(up[0], up[1], up[2], float(height_m))

    @property
    def normal(self) -> np.ndarray:
        """Unit normal pointing up, shape ``(3,)``."""
        return np.array([self.a, self.b, self.c])

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.a, self.b, self.c, self.d)


@dataclass(frozen=True, eq=False)
class Frame:
    """One RGB-D frame, validated on construction (see the module docstring for conventions)."""

    depth: np.ndarray
    intrinsics: Intrinsics
    color: np.ndarray | None = None
    floor: FloorPlane | None = None
    frame_id: str = ""
    timestamp: float | None = None

    def __post_init__(self) -> None:
        depth = self.depth
        if not isinstance(depth, np.ndarray):
            raise FrameError(f"depth must be a numpy array, got {type(depth).__name__}")
        if depth.ndim != 2:
            raise FrameError(f"depth must have shape (H, W), got shape {depth.shape}")
        if depth.dtype != np.uint16:
            raise FrameError(f"depth must be uint16 millimetres, got dtype {depth.dtype}")
        if depth.shape[0] < 2 or depth.shape[1] < 2:
            raise FrameError(f"depth must be at least 2x2 pixels, got shape {depth.shape}")
        if not isinstance(self.intrinsics, Intrinsics):
            raise FrameError(f"intrinsics must be an Intrinsics, got {type(self.intrinsics).__name__}")
        if self.color is not None:
            color = self.color
            if not isinstance(color, np.ndarray):
                raise FrameError(f"color must be a numpy array, got {type(color).__name__}")
            if color.shape != (*depth.shape, 3):
                raise FrameError(
                    f"color must be registered to depth with shape {(*depth.shape, 3)} (H, W, RGB), "
                    f"got shape {color.shape}"
                )
            if color.dtype != np.uint8:
                raise FrameError(f"color must be uint8 RGB, got dtype {color.dtype}")
        if self.floor is not None and not isinstance(self.floor, FloorPlane):
            raise FrameError(f"floor must be a FloorPlane or None, got {type(self.floor).__name__}")

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.depth.shape[0]), int(self.depth.shape[1]))
