"""Grasp labels for the dataset: per-object labelling, scene-level filtering, projection for Rad-Net.

Evo-NeRF B: each object's top stable poses get antipodal grasps scored by robust wrench resistance
(`label_object`); a multi-object scene reuses them under each object's pose and drops grasps whose
gripper, open and on its approach, hits another object or the table (`scene_grasps`); top-down ones
become `(u_px, v_px, theta_rad, z_m, width_m)` rows on the heightmap grid (`project_top_down`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from tqdm import tqdm

from configs import InputError
from datasets.grasps import GraspBatch, GraspConfig, check_mesh, sample_antipodal, sample_top_down
from datasets.gripper import Gripper
from datasets.quality import object_mass, robust_wrench_resistance_batch
from datasets.scene import Scene, stable_poses
from radnet.heightmap import HeightmapSpec, wrap_angle

__all__ = [
    "PoseLabels",
    "ObjectLabels",
    "SceneGrasps",
    "label_object",
    "scene_grasps",
    "project_top_down",
    "label_scene",
]

log = logging.getLogger(__name__)

POSE_TOLERANCE_RAD = 1e-3
"""A composed scene object rests on a labelled stable pose if their up directions agree within 1 mrad."""


@dataclass
class PoseLabels:
    """The grasps of one stable pose, in the object frame, with their success probabilities."""

    pose_index: int
    """index among `stable_poses(mesh, n)`, most probable first"""
    T_table_obj: np.ndarray
    """(4, 4) the object resting on the table (z = 0)"""
    probability: float
    """quasi-static probability of the pose"""
    grasps: GraspBatch
    quality: np.ndarray
    """(N,) float64 robust wrench resistance in [0, 1]"""


@dataclass
class ObjectLabels:
    """All labelled stable poses of one object (poses without grasps are left out, Evo-NeRF B)."""

    poses: list[PoseLabels]
    mass_kg: float

    def __len__(self) -> int:
        return sum(len(p.grasps) for p in self.poses)

    def arrays(self) -> dict[str, np.ndarray]:
        """Flat arrays for `np.savez`: one row per grasp plus per-pose tables."""
        batch = GraspBatch.concatenate([p.grasps for p in self.poses])
        return {
            "centers": batch.centers.astype(np.float32),
            "axes": batch.axes.astype(np.float32),
            "approaches": batch.approaches.astype(np.float32),
            "widths": batch.widths.astype(np.float32),
            "quality": np.concatenate([p.quality for p in self.poses] or [np.zeros(0)]).astype(np.float32),
            "pose_index": np.concatenate(
                [np.full(len(p.grasps), p.pose_index) for p in self.poses] or [np.zeros(0)]
            ).astype(np.int32),
            "pose_table_index": np.array([p.pose_index for p in self.poses], dtype=np.int32),
            "T_table_obj": np.array([p.T_table_obj for p in self.poses], dtype=np.float64).reshape(-1, 4, 4),
            "pose_probability": np.array([p.probability for p in self.poses], dtype=np.float64),
            "mass_kg": np.array(self.mass_kg),
        }


@dataclass
class SceneGrasps:
    """Collision-free grasps of a scene in the world frame."""

    grasps: GraspBatch
    quality: np.ndarray
    """(K,) float64 robust wrench resistance in [0, 1]"""
    object_ids: np.ndarray
    """(K,) int the scene object each grasp takes"""

    def __len__(self) -> int:
        return len(self.quality)


def label_object(
    mesh: trimesh.Trimesh,
    rng: np.random.Generator,
    config: GraspConfig,
    progress: bool = False,
    pose_indices: Sequence[int] | None = None,
    top_down_metres_per_px: float | None = None,
) -> ObjectLabels:
    """Sample and score grasps on each of the object's most probable stable poses (Evo-NeRF B).

    Args:
        mesh: watertight object mesh, object frame, metres.
        rng: the only source of randomness; the same state gives the same labels.
        config: sampling, gripper and quality parameters.
        progress: show a progress bar over the stable poses.
        pose_indices: label only these stable poses (indices into `stable_poses(mesh, n)`, most
            probable first), e.g. the one an object of a scene rests on; default the first `n_stable_poses`.
        top_down_metres_per_px: label vertical grasps fitted to the object's heightmap at this pixel pitch
            (`sample_top_down`, executed as labelled) instead of 6-DoF antipodal grasps (`sample_antipodal`).

    Returns:
        ObjectLabels with up to `n_stable_poses` poses of up to `n_grasps_per_pose` grasps each.
    """
    check_mesh(mesh)
    mass = object_mass(mesh, config)
    if config.n_stable_poses < 1 or config.n_grasps_per_pose < 1:
        raise InputError("grasps.n_stable_poses and grasps.n_grasps_per_pose must be >= 1")
    n_poses = config.n_stable_poses if pose_indices is None else max(config.n_stable_poses, max(pose_indices) + 1)
    transforms, probabilities = stable_poses(mesh, n_poses)
    indices = range(len(transforms)) if pose_indices is None else sorted({int(i) for i in pose_indices})
    bad = [i for i in indices if not 0 <= i < len(transforms)]
    if bad:
        raise InputError(f"stable pose {bad[0]} does not exist; the mesh has {len(transforms)} stable poses")
    poses = []
    for index in tqdm(indices, desc="stable poses", unit="pose", disable=not progress):
        T_table_obj = transforms[index]
        if top_down_metres_per_px is None:
            grasps = sample_antipodal(mesh, config.n_grasps_per_pose, rng, config, T_table_obj)
        else:
            grasps = sample_top_down(mesh, config.n_grasps_per_pose, rng, config, top_down_metres_per_px, T_table_obj)
        if len(grasps) == 0:
            log.debug("stable pose %d has no reachable antipodal grasp; ignored", index)
            continue
        gravity_obj = T_table_obj[:3, :3].T @ np.array([0.0, 0.0, -1.0])
        quality = robust_wrench_resistance_batch(mesh, grasps, rng, config, gravity_obj)
        poses.append(PoseLabels(index, T_table_obj, float(probabilities[index]), grasps, quality))
    return ObjectLabels(poses, mass)


def _matching_pose(labels: ObjectLabels, T_world_obj: np.ndarray, tolerance_rad: float) -> PoseLabels | None:
    """The labelled stable pose the object rests on: the one whose up direction in the object frame agrees."""
    up_obj = np.asarray(T_world_obj)[2, :3]
    for pose in labels.poses:
        if float(pose.T_table_obj[2, :3] @ up_obj) >= math.cos(tolerance_rad):
            return pose
    return None


def scene_grasps(
    scene: Scene,
    object_labels: Sequence[ObjectLabels],
    config: GraspConfig,
    top_down: bool = False,
    pose_tolerance_rad: float = POSE_TOLERANCE_RAD,
) -> SceneGrasps:
    """Each object's labelled grasps under its scene pose, without those that collide.

    A grasp is dropped if the gripper, opened for it (`Gripper.opening`) at the grasp pose or along its
    straight approach (`approach_distance_m`), touches another object (python-fcl) or reaches below the
    table top; with `top_down`, also if its approach is more than `top_down_tolerance_rad` from −z.

    Args:
        scene: objects and their world poses.
        object_labels: `label_object` results, one per `scene.objects` entry, same order.
        config: gripper and filtering parameters.
        top_down: keep only grasps a top-down approach can execute.
        pose_tolerance_rad: how far an object's up direction may be from its labelled pose's (objects that
            settled in a simulator tilt a little).

    Returns:
        SceneGrasps in the world frame.
    """
    if len(object_labels) != len(scene.objects):
        raise InputError(f"scene has {len(scene.objects)} objects but {len(object_labels)} object labels were given")
    gripper = Gripper(config.gripper)
    approach_m = config.gripper.approach_distance_m
    world_fcl, world_bounds = scene.obstacles()
    kept: list[GraspBatch] = []
    qualities, ids = [], []
    for i, (obj, labels) in enumerate(zip(scene.objects, object_labels, strict=True)):
        pose = _matching_pose(labels, obj.T_world_obj, pose_tolerance_rad)
        if pose is None:
            log.debug("object %d rests on no labelled stable pose; it has no grasps", obj.object_id)
            continue
        grasps = pose.grasps.transformed(obj.T_world_obj)
        keep = np.ones(len(grasps), dtype=bool)
        if top_down:
            keep &= -grasps.approaches[:, 2] >= math.cos(config.top_down_tolerance_rad)
        T_world_grasp = grasps.T_obj_grasp()
        opening = gripper.opening(grasps.widths)
        keep &= ~gripper.below_table(T_world_grasp, opening, approach_m)
        others = [j for j in range(len(scene.objects)) if j != i]
        idx = np.nonzero(keep)[0]
        hit = gripper.collides(
            T_world_grasp[idx],
            opening[idx],
            [world_fcl[j] for j in others],
            [world_bounds[j] for j in others],
            approach_m,
        )
        keep[idx[hit]] = False
        kept.append(grasps[keep])
        qualities.append(pose.quality[keep])
        ids.append(np.full(int(keep.sum()), obj.object_id))
    return SceneGrasps(
        GraspBatch.concatenate(kept),
        np.concatenate(qualities or [np.zeros(0)]),
        np.concatenate(ids or [np.zeros(0, dtype=int)]).astype(int),
    )


def project_top_down(grasps: SceneGrasps, spec: HeightmapSpec) -> tuple[np.ndarray, np.ndarray]:
    """Rad-Net labels of world-frame top-down grasps on the heightmap grid `spec`.

    Each grasp becomes `(u_px, v_px, theta_rad, z_m, width_m)`: continuous pixel coordinates of its
    centre, the closing axis' world angle about +z from +x in [0, π) (radnet.heightmap's convention),
    the centre's height above the table and the width. Grasps whose centre falls off the grid are left out.

    Returns:
        labels: (K, 5) float32; quality: (K,) float32.
    """
    g = grasps.grasps
    u, v = spec.world_to_pixel(g.centers[:, 0], g.centers[:, 1])
    theta = wrap_angle(np.arctan2(g.axes[:, 1], g.axes[:, 0]))
    theta = np.where(theta >= math.pi, 0.0, theta)  # np.mod of a tiny negative angle rounds to π
    inside = (u >= -0.5) & (u < spec.size_px - 0.5) & (v >= -0.5) & (v < spec.size_px - 0.5)
    if (~inside).any():
        log.debug("%d grasps fall outside the heightmap and are left out", int((~inside).sum()))
    labels = np.stack([u, v, theta, g.centers[:, 2], g.widths], axis=1)[inside]
    return labels.astype(np.float32), np.asarray(grasps.quality)[inside].astype(np.float32)


def label_scene(scene: Scene, store, spec: HeightmapSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rad-Net labels of a scene: each object's labels at the pose it rests on, filtered, projected on `spec`.

    The labels are vertical grasps fitted to the heightmap as every planner fits them (`sample_top_down`).

    Args:
        scene: the composed scene.
        store: the `datasets.library.TopDownLabels` that labels (or recalls) each object's pose.
        spec: the heightmap grid.

    Returns:
        labels: (K, 5) float32 `u_px, v_px, theta_rad, z_m, width_m`; quality: (K,) float32;
        object_ids: (K,) int32, the scene object each label takes.
    """
    found = store.scene_grasps(scene)
    labels, quality = project_top_down(found, spec)
    u, v = spec.world_to_pixel(found.grasps.centers[:, 0], found.grasps.centers[:, 1])
    inside = (u >= -0.5) & (u < spec.size_px - 0.5) & (v >= -0.5) & (v < spec.size_px - 0.5)
    return labels, quality, found.object_ids[inside].astype(np.int32)
