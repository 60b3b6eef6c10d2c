"""6-DoF grasp candidates on a point cloud (GPD's way), their collision check, and what a scorer reads of them.

A candidate starts at a cloud point above the table: its closing axis is the point's normal (turned a little at
random), its approach one of `n_orientations` directions about that axis in the upper hemisphere, its pad
centre `depths_m` past the point. The jaws close on the run of material the point belongs to, seen in the
finger's slab of the cloud; that run's extent sets the centre and the width. A candidate is kept when the
open hand, at the grasp and along its straight approach (`approach_distance_m`), contains no cloud point and
stays above the table. Everything is in the grasp frame of `datasets.gripper` (x closing, z approach).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from configs import InputError
from datasets.gripper import Gripper, GripperConfig
from evonerf.pointcloud import PointCloud
from sixdof.config import SixDofConfig

log = logging.getLogger(__name__)

__all__ = ["SixDofGrasp", "Candidates", "sample_candidates", "hand_collides", "context_points"]


@dataclass(frozen=True)
class SixDofGrasp:
    """A parallel-jaw grasp at any orientation: `T_world_grasp` (x closing, z approach) and its contact width."""

    T_world_grasp: np.ndarray
    """(4, 4) float64 pose of the grasp frame, origin midway between the pads"""
    width: float
    """distance between the contacts the jaws close on, metres (they open to width + 2 margins)"""
    confidence: float = 1.0
    """predicted success probability in [0, 1]"""

    @property
    def x(self) -> float:
        return float(self.T_world_grasp[0, 3])

    @property
    def y(self) -> float:
        return float(self.T_world_grasp[1, 3])

    @property
    def z(self) -> float:
        return float(self.T_world_grasp[2, 3])

    @property
    def theta(self) -> float:
        """The closing axis' angle about +z from +x in [0, π), as a top-down grasp's (for pictures)."""
        return float(math.atan2(self.T_world_grasp[1, 0], self.T_world_grasp[0, 0]) % math.pi)

    def open_jaws_xy(self) -> np.ndarray:
        """(2, 2) world x, y of the jaws: the centre ± width/2 along the closing axis."""
        axis = self.T_world_grasp[:2, 0]
        return self.T_world_grasp[:2, 3] + 0.5 * self.width * np.stack([axis, -axis])


@dataclass
class Candidates:
    """A batch of 6-DoF grasps."""

    T_world_grasp: np.ndarray
    """(N, 4, 4) float64"""
    widths: np.ndarray
    """(N,) float64 contact width, metres"""

    def __len__(self) -> int:
        return len(self.widths)

    def __getitem__(self, index) -> "Candidates":
        return Candidates(self.T_world_grasp[index], self.widths[index])

    def grasp(self, i: int, confidence: float) -> SixDofGrasp:
        return SixDofGrasp(self.T_world_grasp[i].copy(), float(self.widths[i]), float(confidence))


def _frames(axes: np.ndarray, approaches: np.ndarray, centres: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(axes), 1, 1))
    T[:, :3, 0], T[:, :3, 2] = axes, approaches
    T[:, :3, 1] = np.cross(approaches, axes)
    T[:, :3, 3] = centres
    return T


def _turned(vectors: np.ndarray, max_angle: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors each turned by an angle uniform in [0, max_angle] toward a random perpendicular direction."""
    random = rng.standard_normal(vectors.shape)
    side = random - np.einsum("ij,ij->i", random, vectors)[:, None] * vectors
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    angle = rng.uniform(0.0, max_angle, len(vectors))[:, None]
    return np.cos(angle) * vectors + np.sin(angle) * side


def _material_run(x: np.ndarray, gap: float) -> tuple[float, float] | None:
    """(lo, hi) of the run of positions `x` (no two neighbours `gap` apart) holding the one nearest 0; None if none."""
    if not len(x):
        return None
    x = np.sort(x)
    start = int(np.argmin(np.abs(x)))
    breaks = np.nonzero(np.diff(x) >= gap)[0]  # a break after index b
    lo, hi = breaks[breaks < start], breaks[breaks >= start]
    return float(x[lo[-1] + 1] if len(lo) else x[0]), float(x[hi[0]] if len(hi) else x[-1])


def sample_candidates(
    cloud: PointCloud, gripper: GripperConfig, config: SixDofConfig, rng: np.random.Generator
) -> Candidates:
    """Collision-free 6-DoF candidates on a cloud (see the module docstring); empty if the cloud has no object."""
    points, normals = np.asarray(cloud.points, np.float64), np.asarray(cloud.normals, np.float64)
    above = np.nonzero(points[:, 2] >= config.min_seed_height_m)[0]
    if not len(above) or config.n_seed_points < 1 or config.n_orientations < 1:
        return Candidates(np.zeros((0, 4, 4)), np.zeros(0))
    seeds = rng.choice(above, size=min(config.n_seed_points, len(above)), replace=False)
    axes = _turned(-normals[seeds], config.axis_noise_rad, rng)  # from the seen side into the material
    # e1: the most downward direction perpendicular to the axis (any, for a vertical axis); the approaches turn
    # from it over half a turn (the other half mirrors into the same hemisphere), each jittered within its share
    e1 = np.array([0.0, 0.0, -1.0]) + axes[:, 2:] * axes  # −z minus its part along the axis
    vertical = np.linalg.norm(e1, axis=1) < 1e-6
    e1[vertical] = np.cross(axes[vertical], rng.standard_normal((int(vertical.sum()), 3)))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axes, e1)
    n = config.n_orientations
    phase = np.pi * (np.arange(n) + rng.uniform(-0.5, 0.5, (len(seeds), n))) / n
    approaches = np.cos(phase)[..., None] * e1[:, None] + np.sin(phase)[..., None] * e2[:, None]  # (S, O, 3)
    approaches = np.where(approaches[..., 2:] > 0, -approaches, approaches)  # the upper hemisphere: moving down
    seed_index = np.repeat(np.arange(len(seeds)), config.n_orientations)
    approaches = approaches.reshape(-1, 3)
    reachable = approaches[:, 2] <= -math.cos(config.max_tilt_rad)
    seed_index, approaches = seed_index[reachable], approaches[reachable]
    axes = axes[seed_index]
    depths = np.asarray(config.depths_m, dtype=np.float64)
    offsets = np.tile(depths, len(seed_index))
    seed_index, axes, approaches = (np.repeat(a, len(depths), axis=0) for a in (seed_index, axes, approaches))
    centres = points[seeds[seed_index]] + approaches * offsets[:, None]

    tree = cKDTree(points)
    g = gripper
    tip = g.pad_length_m / 2
    T = _frames(axes, approaches, centres)
    widths = np.full(len(T), np.nan)
    for i, neighbours in enumerate(tree.query_ball_point(centres, r=g.max_width_m)):
        local = (points[neighbours] - centres[i]) @ T[i, :3, :3]
        slab = (
            (np.abs(local[:, 1]) <= g.finger_width_m / 2)
            & (local[:, 2] <= tip)
            & (local[:, 2] >= tip - g.finger_length_m)
        )
        run = _material_run(local[slab, 0], config.material_gap_m)
        if run is None:
            continue
        lo, hi = run
        if g.min_width_m <= hi - lo < g.max_width_m:
            widths[i] = hi - lo
            T[i, :3, 3] += axes[i] * (lo + hi) / 2
    keep = np.isfinite(widths)
    T, widths = T[keep], widths[keep]
    hand = Gripper(g)
    opening = hand.opening(widths)
    free = ~hand.below_table(T, opening, g.approach_distance_m) if len(T) else np.zeros(0, bool)
    above_table = int(free.sum())
    free[free] = ~hand_collides(tree, points, T[free], opening[free], g)
    log.debug(
        "%d seed points: %d reachable poses, %d close on material within the stroke, %d above the table, %d free",
        len(seeds),
        len(centres),
        len(T),
        above_table,
        int(free.sum()),
    )
    return Candidates(T[free], widths[free])


def hand_collides(
    tree: cKDTree, points: np.ndarray, T_world_grasp: np.ndarray, openings: np.ndarray, gripper: GripperConfig
) -> np.ndarray:
    """(N,) bool: a cloud point lies inside the open hand's palm or fingers, at the pose or on its approach."""
    extents, centres = Gripper(gripper).boxes(openings, gripper.approach_distance_m)  # (3, 3), (N, 3, 3)
    hit = np.zeros(len(T_world_grasp), dtype=bool)
    if not len(T_world_grasp):
        return hit
    box_centres_world = np.einsum("nij,nbj->nbi", T_world_grasp[:, :3, :3], centres) + T_world_grasp[:, None, :3, 3]
    radius = np.linalg.norm(extents, axis=1) / 2
    for b in range(3):
        for i, neighbours in enumerate(tree.query_ball_point(box_centres_world[:, b], r=radius[b])):
            if hit[i] or not neighbours:
                continue
            local = (points[neighbours] - box_centres_world[i, b]) @ T_world_grasp[i, :3, :3]
            hit[i] = bool((np.abs(local) <= extents[b] / 2).all(axis=1).any())
    return hit


def context_points(
    cloud: PointCloud,
    candidates: Candidates,
    config: SixDofConfig,
    rng: np.random.Generator,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """(N, P, 6) float32 what the scorer reads: `n_context_points` cloud points within `context_radius_m` of each
    grasp centre, in the grasp frame over the radius, with their normals in the grasp frame (zeros if none)."""
    if config.n_context_points < 1 or not config.context_radius_m > 0:
        raise InputError("sixdof.n_context_points must be >= 1 and sixdof.context_radius_m positive")
    tree = tree or cKDTree(cloud.points)
    points, normals = np.asarray(cloud.points, np.float64), np.asarray(cloud.normals, np.float64)
    out = np.zeros((len(candidates), config.n_context_points, 6), np.float32)
    T = candidates.T_world_grasp
    for i, neighbours in enumerate(tree.query_ball_point(T[:, :3, 3], r=config.context_radius_m)):
        if not neighbours:
            continue
        chosen = rng.choice(neighbours, size=config.n_context_points, replace=len(neighbours) < config.n_context_points)
        R = T[i, :3, :3]
        out[i, :, :3] = (points[chosen] - T[i, :3, 3]) @ R / config.context_radius_m
        out[i, :, 3:] = normals[chosen] @ R
    return out
