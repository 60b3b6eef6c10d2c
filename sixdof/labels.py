"""Ground-truth labels of 6-DoF candidates: the labeller's robust wrench resistance on the true meshes.

A candidate found on a cloud is scored exactly as the dataset's antipodal labels are (Evo-NeRF B): its jaws,
opened to the width plus margins, close on each object near its centre (`datasets.quality`, gravity along the
world's −z in that object's frame), perturbed `n_robust_samples` times; the best object's success rate is its
quality. A candidate whose open hand, at the grasp or on its approach, touches any object or the table
(python-fcl, `datasets.gripper`) has quality 0. Any pose works, stable or not, so pile scenes label too.
"""

from __future__ import annotations

import numpy as np

from datasets.grasps import GraspBatch, GraspConfig
from datasets.gripper import Gripper
from datasets.quality import robust_wrench_resistance_batch
from datasets.scene import Scene
from sixdof.candidates import Candidates

__all__ = ["label_candidates"]


def label_candidates(
    scene: Scene, candidates: Candidates, config: GraspConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Robust quality of each candidate on the scene's true meshes, and the object it takes.

    Args:
        scene: the objects at their present poses (the table is z = 0).
        candidates: world-frame 6-DoF grasps with contact widths.
        config: the `grasps` section (gripper, friction, robustness samples).
        rng: source of the robustness perturbations.

    Returns:
        quality: (N,) float64 in [0, 1]; object_ids: (N,) int, the object whose quality it is (0: none).
    """
    n = len(candidates)
    quality, object_ids = np.zeros(n), np.zeros(n, dtype=int)
    if not n or not scene.objects:
        return quality, object_ids
    T = candidates.T_world_grasp
    hand = Gripper(config.gripper)
    opening = hand.opening(candidates.widths)
    obstacles, bounds = scene.obstacles()
    free = ~hand.below_table(T, opening, config.gripper.approach_distance_m)
    free &= ~hand.collides(T, opening, obstacles, bounds, config.gripper.approach_distance_m)
    reach = config.gripper.max_width_m / 2
    for obj, (lo, hi) in zip(scene.objects, bounds, strict=True):
        near = free & np.all((T[:, :3, 3] >= lo - reach) & (T[:, :3, 3] <= hi + reach), axis=1)
        if not near.any():
            continue
        R, t = obj.T_world_obj[:3, :3], obj.T_world_obj[:3, 3]
        grasps = GraspBatch(
            (T[near, :3, 3] - t) @ R, T[near, :3, 0] @ R, T[near, :3, 2] @ R, candidates.widths[near].astype(float)
        )
        q = robust_wrench_resistance_batch(obj.mesh, grasps, rng, config, R.T @ np.array([0.0, 0.0, -1.0]))
        better = q > quality[near]
        index = np.nonzero(near)[0][better]
        quality[index], object_ids[index] = q[better], obj.object_id
    return quality, object_ids
