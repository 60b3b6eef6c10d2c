"""Workspace point clouds fused from depth images, with normals: what a 6-DoF grasp detector reads.

Any depth source goes through the same path (RGBGrasp's): each view's z-depth is back-projected into the
world, the views are cropped to the workspace and fused on a voxel grid, and every point gets a normal from
the principal axes of its neighbours, turned toward a camera that saw it. The ground truth (`true_depth` in
`evonerf.rgbd`), the simulated depth sensor and the NeRF's 0.9-transmittance depth all become clouds this way,
so the three can be compared point for point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from configs import InputError
from evonerf.camera import Camera

__all__ = ["CloudConfig", "PointCloud", "depth_points", "fuse_depths"]


@dataclass
class CloudConfig:
    """How depth images become a workspace point cloud."""

    voxel_m: float = 0.003
    """fused points are averaged per cube of this side, metres — 3 mm, our choice: a glass wall is 2–4 mm thick,
    the finger pad 20 mm"""
    workspace_half_m: float = 0.3
    """points with |x| or |y| beyond this are dropped, metres — 0.3, the placement range (±0.2 m, Evo-NeRF B)
    plus the largest object"""
    ceiling_m: float = 0.35
    """points higher than this above the table are dropped, metres — 0.35, the NeRF depth's ceiling"""
    floor_m: float = -0.01
    """points lower than this are dropped (the table top is z = 0), metres — our choice (a centimetre of noise)"""
    nerf_views: int = 12
    """capture views, evenly spread over a pass, at which the NeRF's 0.9-transmittance depth is rendered for its
    cloud — 12, our choice (RGBGrasp renders its capture views; 12 of 52 cost about as much as 100 NeRF steps)"""
    nerf_depth: Literal["transmittance", "expected"] = "transmittance"
    """which NeRF depth the cloud is made of: where transmittance first falls below 0.9 (Evo-NeRF C.1, our
    default: the depth the planner reads everywhere else) or the weight-averaged depth (RGBGrasp's choice)"""
    nerf_downscale: int = 2
    """the NeRF's cloud views are rendered this many times smaller on each side — 2, our choice: a 160×90 view
    costs about a second of marching on 2 cores, and at 3 mm voxels a quarter of its rays still fill the cloud"""
    normal_neighbours: int = 12
    """neighbours whose principal axes give a point's normal — 12, our choice (Open3D's hybrid search uses ~30
    within a radius; glass walls a few voxels thick need fewer)"""


@dataclass
class PointCloud:
    """World-frame points and unit normals, each normal facing a camera that saw its point."""

    points: np.ndarray
    """(N, 3) float32, metres"""
    normals: np.ndarray
    """(N, 3) float32, unit"""

    def __len__(self) -> int:
        return len(self.points)

    @classmethod
    def empty(cls) -> "PointCloud":
        return cls(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))


def depth_points(depth: np.ndarray, camera: Camera) -> np.ndarray:
    """World points (N, 3) float64 of a z-depth image's valid pixels (finite, positive), row-major."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != (camera.height, camera.width):
        raise InputError(f"depth image has shape {depth.shape}, the camera's is {(camera.height, camera.width)}")
    origins, directions = camera.pixel_rays()
    z_cam = depth.ravel()
    valid = np.isfinite(z_cam) & (z_cam > 0)
    cos = directions[valid] @ camera.T_world_cam[:3, 2]
    return origins[valid] + directions[valid] * (z_cam[valid] / cos)[:, None]


def _normals(points: np.ndarray, eyes: np.ndarray, k: int) -> np.ndarray:
    """Unit normals (N, 3): the least principal axis of each point's k nearest neighbours, turned to its eye."""
    k = min(k, len(points))
    _, neighbours = cKDTree(points).query(points, k=k)
    local = points[neighbours.reshape(len(points), k)]
    local = local - local.mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    normals = vectors[:, :, 0]  # eigh sorts ascending: the flattest direction
    flip = np.einsum("ij,ij->i", normals, eyes - points) < 0
    normals[flip] *= -1
    return normals


def fuse_depths(depths: Sequence[np.ndarray], cameras: Sequence[Camera], config: CloudConfig) -> PointCloud:
    """The workspace cloud of depth images taken by `cameras` (same order), voxel-averaged, with normals.

    Args:
        depths: z-depth images (H, W) float32, metres, NaN = no reading.
        cameras: the camera of each image, in the pose the depth is believed to come from.
        config: voxel size, workspace crop, neighbours per normal.

    Returns:
        the fused cloud; empty if no view saw the workspace.
    """
    if len(depths) != len(cameras):
        raise InputError(f"{len(depths)} depth images but {len(cameras)} cameras")
    if not config.voxel_m > 0 or config.normal_neighbours < 3:
        raise InputError("cloud.voxel_m must be positive and cloud.normal_neighbours at least 3")
    points, eyes = [], []
    for depth, camera in zip(depths, cameras, strict=True):
        p = depth_points(depth, camera)
        keep = (np.abs(p[:, :2]) <= config.workspace_half_m).all(axis=1)
        keep &= (p[:, 2] >= config.floor_m) & (p[:, 2] <= config.ceiling_m)
        points.append(p[keep])
        eyes.append(np.broadcast_to(camera.T_world_cam[:3, 3], p[keep].shape))
    points, eyes = np.concatenate(points or [np.zeros((0, 3))]), np.concatenate(eyes or [np.zeros((0, 3))])
    if len(points) < config.normal_neighbours:
        return PointCloud.empty()
    _, voxel, counts = np.unique(
        np.floor(points / config.voxel_m).astype(np.int64), axis=0, return_inverse=True, return_counts=True
    )
    voxel = voxel.ravel()
    fused = np.zeros((len(counts), 3))
    np.add.at(fused, voxel, points)
    fused /= counts[:, None]
    eye = np.zeros((len(counts), 3))
    eye[voxel] = eyes  # one camera that saw the voxel (the last written)
    normals = _normals(fused, eye, config.normal_neighbours)
    return PointCloud(fused.astype(np.float32), normals.astype(np.float32))
