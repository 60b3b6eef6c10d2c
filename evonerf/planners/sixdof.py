"""The 6-DoF planner: candidates sampled on a point cloud, scored by the learned scorer, best first (RGBGrasp's
mode, with a GPD / PointNetGPD-style detector trained on the project's own labels)."""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy.spatial import cKDTree

from configs import InputError
from evonerf.pointcloud import PointCloud, fuse_depths
from radnet.hand import GripperConfig
from sixdof.candidates import SixDofGrasp, context_points, sample_candidates
from sixdof.config import SixDofConfig
from sixdof.labels import label_candidates
from sixdof.network import SixDofNet

__all__ = ["SixDofPlanner", "sixdof_coverage"]


class SixDofPlanner:
    """Plans 6-DoF grasps on a cloud; scores are the scorer's success probabilities.

    Args:
        net: the scorer (`sixdof.network.load`); its config sets the context it reads.
        config: candidate sampling, NMS, k and the confidence floor (the `sixdof` section).
        gripper: the shared hand geometry.
        seed: seeds the candidate sampling; each plan draws on from it.
    """

    def __init__(self, net: SixDofNet, config: SixDofConfig, gripper: GripperConfig, seed: int = 0):
        if config.k < 1:
            raise InputError(f"sixdof.k must be at least 1, got {config.k}")
        self.net, self.config, self.gripper = net.eval(), config, gripper
        self.rng = np.random.default_rng(seed)

    def plan(self, cloud: PointCloud) -> tuple[list[SixDofGrasp], np.ndarray]:
        """The `k` best-scored candidates of `cloud`, no two centres within `nms_radius_m`, scores at least
        `min_confidence`; best first."""
        c = self.config
        candidates = sample_candidates(cloud, self.gripper, c, self.rng)
        if not len(candidates):
            return [], np.zeros(0, np.float32)
        net_config = self.net.config  # the context the net was trained on
        context = context_points(cloud, candidates, net_config, self.rng, cKDTree(cloud.points))
        with torch.no_grad():
            device = next(self.net.parameters()).device
            logits = self.net(
                torch.from_numpy(context).to(device), torch.from_numpy(candidates.widths).float().to(device)
            )
        scores = torch.sigmoid(logits).cpu().numpy()
        grasps: list[SixDofGrasp] = []
        for i in np.argsort(-scores, kind="stable"):
            if scores[i] < c.min_confidence or len(grasps) >= c.k:
                break
            grasp = candidates.grasp(int(i), float(scores[i]))
            if all(math.dist(grasp.T_world_grasp[:3, 3], g.T_world_grasp[:3, 3]) >= c.nms_radius_m for g in grasps):
                grasps.append(grasp)
        return grasps, np.array([g.confidence for g in grasps], np.float32)


def sixdof_coverage(scene, cameras: list, config, rng: np.random.Generator) -> dict[int, bool]:
    """`{object_id: one of the candidates sampled on the true cloud of `cameras` holds}` (robust quality at least
    `grasps.min_quality` on the true meshes): the 6-DoF counterpart of `evonerf.planners.label.coverage`, a lower
    bound as it samples. `config` is the root config (sections cloud, sixdof, grasps)."""
    from evonerf.rgbd import true_depth

    cloud = fuse_depths([true_depth(scene, c) for c in cameras], cameras, config.cloud)
    candidates = sample_candidates(cloud, config.grasps.gripper, config.sixdof, rng)
    quality, object_ids = label_candidates(scene, candidates, config.grasps, rng)
    good = set(object_ids[quality >= config.grasps.min_quality].tolist())
    return {o.object_id: o.object_id in good for o in scene.objects}
