"""Depth frames rendered from simple solids, for tests that need a known scene.

The camera is level, ``camera_height_m`` above a floor, looking along +z; a wall stands at
``wall_m``.  A person is a stack of boxes and an ellipsoid head (a frontal view: the body is a
flat slab at the person's distance, the head a little nearer, as a chin overhangs a neck);
``chair`` and ``box`` are furniture.  Rendering is a z-buffer: every pixel takes the nearest
surface, so people touch or overlap as they would.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.core.frame import FloorPlane, Frame, Intrinsics

INTRINSICS = Intrinsics(525.0, 525.0, 319.5, 239.5)
SHAPE = (480, 640)


@dataclass
class Scene:
    """A z-buffer being filled; ``frame()`` gives the depth frame."""

    camera_height_m: float = 1.0
    wall_m: float = 5.0
    floor: bool = True
    intrinsics: Intrinsics = INTRINSICS
    shape: tuple[int, int] = SHAPE
    depth: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        rows, cols = self.shape
        k = self.intrinsics
        v, u = np.mgrid[0:rows, 0:cols].astype(np.float64)
        self._ray_x = (u - k.cx) / k.fx  # x / z
        self._ray_y = (v - k.cy) / k.fy  # y / z (y down)
        depth = np.full(self.shape, self.wall_m * 1000.0)
        if self.floor:
            # floor: y = camera_height (camera frame, y down) -> z = h / ray_y where ray_y > 0
            with np.errstate(divide="ignore"):
                floor_z = np.where(self._ray_y > 1e-6, self.camera_height_m * 1000.0 / self._ray_y, np.inf)
            depth = np.minimum(depth, floor_z)
        self.depth = depth

    def slab(self, x_m: tuple[float, float], y_top_m: float, y_bottom_m: float, z_m: float) -> None:
        """A vertical rectangle facing the camera, ``x_m`` (left, right) across, from ``y_top_m``
        to ``y_bottom_m`` above the floor, at distance ``z_m``."""
        z = z_m * 1000.0
        x = self._ray_x * z
        height = self.camera_height_m * 1000.0 - self._ray_y * z  # above the floor
        inside = (
            (x >= x_m[0] * 1000)
            & (x <= x_m[1] * 1000)
            & (height >= y_bottom_m * 1000)
            & (height <= y_top_m * 1000)
        )
        self.depth = np.where(inside, np.minimum(self.depth, z), self.depth)

    def ellipse(
        self, centre_x_m: float, centre_y_m: float, radius_x_m: float, radius_y_m: float, z_m: float
    ) -> None:
        """A flat ellipse facing the camera at distance ``z_m`` (centre height above the floor)."""
        z = z_m * 1000.0
        x = self._ray_x * z / 1000.0
        height = (self.camera_height_m * 1000.0 - self._ray_y * z) / 1000.0
        inside = ((x - centre_x_m) / radius_x_m) ** 2 + ((height - centre_y_m) / radius_y_m) ** 2 <= 1.0
        self.depth = np.where(inside, np.minimum(self.depth, z), self.depth)

    def person(
        self,
        x_m: float,
        z_m: float,
        *,
        height_m: float = 1.75,
        chin_step_m: float = 0.0,
        arm_up: bool = False,
    ) -> None:
        """A standing person, front view, centred at ``x_m`` across, ``z_m`` away.

        Shoulders 0.44 m wide, a 0.16 x 0.22 m head (``chin_step_m`` nearer than the body, so
        that at 0.06 m or more the 50 mm rule cuts it off), hips and legs to the floor; with
        ``arm_up`` the right arm is raised above the head.
        """
        scale = height_m / 1.75
        head_centre = height_m - 0.11 * scale
        self.ellipse(x_m, head_centre, 0.08 * scale, 0.11 * scale, z_m - chin_step_m)
        self.slab((x_m - 0.05 * scale, x_m + 0.05 * scale), height_m - 0.2 * scale, 1.40 * scale, z_m)  # neck
        self.slab((x_m - 0.22 * scale, x_m + 0.22 * scale), 1.46 * scale, 0.85 * scale, z_m)  # torso
        self.slab((x_m - 0.17 * scale, x_m + 0.17 * scale), 0.90 * scale, 0.0, z_m)  # legs
        if arm_up:
            self.slab((x_m + 0.17 * scale, x_m + 0.26 * scale), height_m + 0.45 * scale, 1.30 * scale, z_m)

    def chair(self, x_m: float, z_m: float) -> None:
        """An office chair: a 0.45 m wide back from 0.5 to 0.95 m, a seat and a stand."""
        self.slab((x_m - 0.225, x_m + 0.225), 0.95, 0.50, z_m)
        self.slab((x_m - 0.25, x_m + 0.25), 0.50, 0.42, z_m - 0.2)
        self.slab((x_m - 0.03, x_m + 0.03), 0.42, 0.0, z_m - 0.2)

    def box(self, x_m: tuple[float, float], y_top_m: float, y_bottom_m: float, z_m: float) -> None:
        self.slab(x_m, y_top_m, y_bottom_m, z_m)

    def frame(self, *, noise_mm: float = 0.0, seed: int = 0, with_floor: bool = False) -> Frame:
        """The rendered depth (uint16 mm; beyond 8 m none) and, with ``with_floor``, its floor."""
        depth = self.depth.copy()
        if noise_mm:
            depth += np.random.default_rng(seed).normal(0.0, noise_mm, depth.shape)
        depth = np.where(np.isfinite(depth) & (depth <= 8000), np.round(depth), 0).astype(np.uint16)
        floor = FloorPlane.from_sensor_pose(self.camera_height_m) if with_floor else None
        return Frame(depth=depth, intrinsics=self.intrinsics, floor=floor)

    def mask_of(self, draw) -> np.ndarray:  # type: ignore[no-untyped-def]
        """The pixels that ``draw(scene)`` would take, rendered alone on an empty scene."""
        alone = Scene(
            self.camera_height_m, self.wall_m, floor=False, intrinsics=self.intrinsics, shape=self.shape
        )
        draw(alone)
        return alone.depth < alone.wall_m * 1000.0 - 1.0
