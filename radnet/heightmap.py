"""Top-down heightmaps and grasps: the grid Rad-Net reads and the grasp it returns.

A heightmap is an orthographic top-down image, `H[v, u]`: column u runs along world +x, row v
along world −y (so `imshow` shows the table from above, x right, y up), centred on `centre_xy`.
Values are height above the table in metres, NaN where nothing was seen. Grasp angles `theta` are
world-frame angles of the closing axis about +z, from +x towards +y, in [0, π).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from configs import InputError

__all__ = ["HeightmapConfig", "HeightmapSpec", "TopDownGrasp", "wrap_angle"]


@dataclass
class HeightmapConfig:
    """The top-down grid Rad-Net reads."""

    size_px: int = 128
    """heightmap width and height, pixels — 128, the input size of Zhu et al. 2022 that Rad-Net follows"""
    metres_per_px: float = 0.0045
    """pixel pitch, metres — 4.5 mm, our choice: 128 px cover 0.576 m, the ±0.2 m workspace plus object size"""
    centre_x_m: float = 0.0
    """world x of the heightmap centre, metres — the workspace centre"""
    centre_y_m: float = 0.0
    """world y of the heightmap centre, metres — the workspace centre"""


def wrap_angle(theta_rad: np.ndarray | float) -> np.ndarray | float:
    """Angle modulo π, in [0, π): a parallel-jaw grasp is the same grasp turned by π."""
    return np.mod(theta_rad, math.pi)


@dataclass(frozen=True)
class HeightmapSpec:
    """Pixel ↔ world conversion for one heightmap grid."""

    size_px: int
    metres_per_px: float
    centre_xy: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_config(cls, config: HeightmapConfig) -> "HeightmapSpec":
        return cls(config.size_px, config.metres_per_px, (config.centre_x_m, config.centre_y_m))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.size_px, self.size_px)

    def pixel_to_world(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of pixel coordinates; integer (u, v) are pixel centres."""
        half = self.size_px / 2
        x = self.centre_xy[0] + (np.asarray(u, dtype=np.float64) + 0.5 - half) * self.metres_per_px
        y = self.centre_xy[1] - (np.asarray(v, dtype=np.float64) + 0.5 - half) * self.metres_per_px
        return x, y

    def world_to_pixel(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous pixel coordinates (u, v) of world (x, y); the inverse of `pixel_to_world`."""
        half = self.size_px / 2
        u = (np.asarray(x, dtype=np.float64) - self.centre_xy[0]) / self.metres_per_px + half - 0.5
        v = -(np.asarray(y, dtype=np.float64) - self.centre_xy[1]) / self.metres_per_px + half - 0.5
        return u, v

    def pixel_centres_world(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y of every pixel centre, each (H, W)."""
        v, u = np.mgrid[0 : self.size_px, 0 : self.size_px]
        return self.pixel_to_world(u, v)

    def check(self, heightmap_m: np.ndarray, name: str = "heightmap") -> np.ndarray:
        """`heightmap_m` as float32 (H, W), or a clear error if its shape is not this grid's."""
        heightmap_m = np.asarray(heightmap_m, dtype=np.float32)
        if heightmap_m.shape != self.shape:
            raise InputError(f"{name} has shape {heightmap_m.shape}, expected {self.shape} ({self.metres_per_px} m/px)")
        return heightmap_m


@dataclass(frozen=True)
class TopDownGrasp:
    """A top-down parallel-jaw grasp in the world frame, approaching along −z."""

    x: float
    """grasp centre, metres"""
    y: float
    z: float
    """height of the grasp centre above the table, metres"""
    theta: float
    """closing-axis angle about +z from +x, radians, in [0, π)"""
    width: float
    """jaw opening, metres"""
    confidence: float = 1.0
    """predicted success probability in [0, 1]"""

    def open_jaws_xy(self) -> np.ndarray:
        """(2, 2) world x, y of the open jaw tips: the centre ± width/2 along the closing axis."""
        axis = np.array([math.cos(self.theta), math.sin(self.theta)])
        return np.array([self.x, self.y]) + 0.5 * self.width * np.stack([axis, -axis])

    def T_world_grasp(self) -> np.ndarray:
        """(4, 4) pose: x along the closing axis, z along the approach (pointing down)."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        T = np.eye(4)
        T[:3, 0] = (c, s, 0.0)
        T[:3, 2] = (0.0, 0.0, -1.0)
        T[:3, 1] = np.cross(T[:3, 2], T[:3, 0])
        T[:3, 3] = (self.x, self.y, self.z)
        return T
