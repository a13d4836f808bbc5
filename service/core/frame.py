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
        norm = math.sqrt(self.a**2 + self.b**2 + self.c**2)
        if norm < 1e-9:
            raise FrameError(f"floor plane normal (a, b, c) must not be zero, got {values}")
        if abs(self.d) < 1e-9:
            raise FrameError(
                "floor plane passes through the camera (d = 0); the camera must be above the floor"
            )
        sign = 1.0 if self.d > 0 else -1.0
        scale = sign / norm
        object.__setattr__(self, "a", self.a * scale)
        object.__setattr__(self, "b", self.b * scale)
        object.__setattr__(self, "c", self.c * scale)
        object.__setattr__(self, "d", self.d * scale)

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
        if height_m <= 0:
            raise FrameError(f"sensor height must be positive (metres above the floor), got {height_m}")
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
