"""A simulated RGB-D depth camera that misreads glass the way real depth sensors do, and its heightmaps.

Structured-light and active-stereo sensors (RealSense and the like) rarely see transparent surfaces: the
projected pattern passes through glass, so a pixel on glass reads the surface behind it or nothing at all
(Sajjan et al. 2020, ClearGrasp). The rule here, per pixel whose ray meets a glass object before anything else:

1. if the glass surface faces the camera within `specular_angle_rad`, it reads the glass surface with
   probability `p_specular` (a specular return);
2. otherwise (or if that draw fails) it reads nothing (NaN) with probability `p_missing`;
3. otherwise it reads what the ray meets after going straight through every glass object: the first opaque
   object, else the table (z = 0), else nothing.

Opaque objects (kinds in `opaque_kinds`) and the table read correctly. Every valid depth gets Gaussian noise
of standard deviation `noise_coefficient_per_m` × z², the z² growth of stereo depth error. Ray casts use
trimesh (with Embree when `trimesh.ray.has_embree`), one batched cast per object group.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from configs import InputError
from datasets.objects import OPAQUE_KINDS
from datasets.scene import Scene
from evonerf.camera import Camera
from evonerf.pointcloud import depth_points
from radnet.heightmap import HeightmapSpec

__all__ = ["RGBDConfig", "rgbd_depth", "true_depth", "depth_to_heightmap", "fuse_heightmaps", "rgbd_heightmap"]


@dataclass
class RGBDConfig:
    """The simulated RGB-D depth sensor (the `rgbd` baseline's input)."""

    p_missing: float = 0.5
    """probability that a glass pixel (not a specular return) reads nothing (NaN) rather than the surface behind
    the glass — 0.5, our choice: ClearGrasp (Sajjan et al. 2020) shows both failure modes in about equal share"""
    p_specular: float = 0.2
    """probability that a glass pixel facing the camera within specular_angle_rad reads the glass surface —
    0.2, our choice (specular returns are rare and near-normal only)"""
    specular_angle_rad: float = 0.17
    """largest angle between the view ray and the glass normal for a specular return, radians — 0.17 (10°),
    our choice"""
    noise_coefficient_per_m: float = 0.01
    """depth noise std per squared metre of depth, σ = c·z², 1/m — 0.01: 2 % of 2 m at 2 m, the Intel RealSense
    D435 datasheet accuracy, scaled as z² like stereo depth error"""
    opaque_kinds: tuple[str, ...] = OPAQUE_KINDS
    """object kinds the sensor reads correctly; every other object (user meshes too) is glass — the project's
    opaque kinds (tape_dispenser)"""


def _check_config(config: RGBDConfig) -> None:
    for name in ("p_missing", "p_specular"):
        value = getattr(config, name)
        if not 0.0 <= value <= 1.0:
            raise InputError(f"rgbd.{name} must be a probability in [0, 1], got {value}")
    if not 0.0 <= config.specular_angle_rad <= np.pi / 2:
        raise InputError(f"rgbd.specular_angle_rad must be in [0, π/2], got {config.specular_angle_rad}")
    if config.noise_coefficient_per_m < 0:
        raise InputError(f"rgbd.noise_coefficient_per_m must be >= 0, got {config.noise_coefficient_per_m}")


class _SceneCaster:
    """The scene's objects in two groups, opaque and glass, each one world-frame mesh for batched ray casts."""

    def __init__(self, scene: Scene, opaque_kinds: Sequence[str]):
        opaque = [o.world_mesh() for o in scene.objects if o.kind in opaque_kinds]
        glass = [o.world_mesh() for o in scene.objects if o.kind not in opaque_kinds]
        self.opaque = trimesh.util.concatenate(opaque) if opaque else None
        self.glass = trimesh.util.concatenate(glass) if glass else None

    @staticmethod
    def _first_hit(mesh: trimesh.Trimesh | None, origins: np.ndarray, directions: np.ndarray):
        """Distance (N,) to the first hit (inf if none) and the unit normal there (N, 3), NaN if none."""
        t = np.full(len(origins), np.inf)
        normals = np.full((len(origins), 3), np.nan)
        if mesh is None:
            return t, normals
        tri, ray, loc = mesh.ray.intersects_id(origins, directions, multiple_hits=False, return_locations=True)
        t[ray] = np.einsum("ij,ij->i", loc - origins[ray], directions[ray])
        normals[ray] = mesh.face_normals[tri]
        return t, normals

    def cast(self, origins: np.ndarray, directions: np.ndarray):
        """Distances along unit rays (N,) to what is behind any glass, to the first glass, and the glass normals."""
        t_opaque, _ = self._first_hit(self.opaque, origins, directions)
        down = (directions[:, 2] < 0) & (origins[:, 2] > 0)
        t_table = np.where(down, -origins[:, 2] / np.where(down, directions[:, 2], -1.0), np.inf)
        t_glass, n_glass = self._first_hit(self.glass, origins, directions)
        return np.minimum(t_opaque, t_table), t_glass, n_glass


def _depth(caster: _SceneCaster, camera: Camera, config: RGBDConfig, rng: np.random.Generator) -> np.ndarray:
    origins, directions = camera.pixel_rays()
    t_behind, t_glass, n_glass = caster.cast(origins, directions)
    n = len(origins)
    on_glass = t_glass < t_behind
    facing = np.abs(np.einsum("ij,ij->i", np.nan_to_num(n_glass), directions)) >= np.cos(config.specular_angle_rad)
    draw_specular, draw_missing = rng.random(n), rng.random(n)
    specular = on_glass & facing & (draw_specular < config.p_specular)
    missing = on_glass & ~specular & (draw_missing < config.p_missing)
    t = np.where(specular, t_glass, t_behind)
    t = np.where(missing, np.inf, t)
    z = t * (directions @ camera.T_world_cam[:3, 2])
    z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
    z = z + rng.standard_normal(n) * config.noise_coefficient_per_m * np.nan_to_num(z) ** 2
    return z.reshape(camera.height, camera.width).astype(np.float32)


def rgbd_depth(
    scene: Scene, camera: Camera, config: RGBDConfig | None = None, rng: np.random.Generator | None = None
) -> np.ndarray:
    """The simulated sensor's z-depth image of a scene (see the module docstring for the glass rule).

    Args:
        scene: objects with kinds, meshes and `T_world_obj`; the table is the plane z = 0.
        camera: pinhole camera, OpenCV axes.
        config: sensor settings (`RGBDConfig()` if None).
        rng: source of the per-pixel glass draws and the depth noise; required.

    Returns:
        (camera.height, camera.width) float32 z-depth, metres, NaN where nothing was read.
    """
    config = config or RGBDConfig()
    if rng is None:
        raise InputError("rgbd_depth needs an explicit numpy Generator (rng)")
    _check_config(config)
    return _depth(_SceneCaster(scene, config.opaque_kinds), camera, config, rng)


def true_depth(scene: Scene, camera: Camera) -> np.ndarray:
    """The exact z-depth image of a scene, glass read as a surface (what a perfect sensor sees), NaN = nothing.

    The table is the plane z = 0. (camera.height, camera.width) float32, metres.
    """
    origins, directions = camera.pixel_rays()
    t_behind, t_glass, _ = _SceneCaster(scene, opaque_kinds=()).cast(origins, directions)
    z = np.minimum(t_behind, t_glass) * (directions @ camera.T_world_cam[:3, 2])
    return np.where(np.isfinite(z) & (z > 0), z, np.nan).reshape(camera.height, camera.width).astype(np.float32)


def depth_to_heightmap(depth: np.ndarray, camera: Camera, spec: HeightmapSpec) -> np.ndarray:
    """Back-project a z-depth image to world points and keep the highest point per heightmap cell.

    Args:
        depth: (camera.height, camera.width) float32 z-depth, metres, NaN = no reading.
        camera: the camera that took it.
        spec: the heightmap grid.

    Returns:
        (size_px, size_px) float32 height above the table (world z), metres; NaN where no point fell.
    """
    points = depth_points(depth, camera)
    u, v = spec.world_to_pixel(points[:, 0], points[:, 1])
    ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    inside = (ui >= 0) & (ui < spec.size_px) & (vi >= 0) & (vi < spec.size_px)
    cells = np.full(spec.size_px * spec.size_px, -np.inf)
    np.maximum.at(cells, vi[inside] * spec.size_px + ui[inside], points[inside, 2])
    cells[np.isneginf(cells)] = np.nan
    return cells.reshape(spec.shape).astype(np.float32)


def fuse_heightmaps(heightmaps: Sequence[np.ndarray]) -> np.ndarray:
    """Cell-wise maximum of heightmaps (N of (H, W)), NaN ignored; NaN only where every view is NaN."""
    if not len(heightmaps):
        raise InputError("fuse_heightmaps needs at least one heightmap")
    stack = np.stack([np.asarray(h, dtype=np.float32) for h in heightmaps])
    return np.fmax.reduce(stack, axis=0)


def rgbd_heightmap(
    scene: Scene,
    cameras: Sequence[Camera],
    spec: HeightmapSpec,
    config: RGBDConfig | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The fused heightmap of the simulated sensor's views of a scene, (size_px, size_px) float32, NaN = unseen.

    The views are taken in order with the one `rng` (see `rgbd_depth`).
    """
    config = config or RGBDConfig()
    if rng is None:
        raise InputError("rgbd_heightmap needs an explicit numpy Generator (rng)")
    if not len(cameras):
        raise InputError("rgbd_heightmap needs at least one camera")
    _check_config(config)
    caster = _SceneCaster(scene, config.opaque_kinds)
    return fuse_heightmaps([depth_to_heightmap(_depth(caster, cam, config, rng), cam, spec) for cam in cameras])
