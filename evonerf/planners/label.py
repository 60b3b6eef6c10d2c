"""The planner a perfect Rad-Net would be: ground-truth top-down labels on the table as it is now.

Each object's vertical grasps are labelled once per stable pose and kept (`datasets.library.TopDownLabels`);
on every call the labels of the objects' present poses are filtered for
collisions (`scene_grasps`) and, best quality first, fitted to the heightmap through
`radnet.hand.fit_top_down`, the rule Rad-Net and the analytic planner execute through. A label whose fit
lands elsewhere than it was labelled (a neighbour under a finger) is skipped. It is the upper bound every
planner is measured against.
"""

from __future__ import annotations

import math

import numpy as np

from datasets.library import TopDownLabels
from datasets.scene import Scene
from radnet.hand import fit_top_down, place_top_down
from radnet.heightmap import HeightmapSpec, TopDownGrasp
from radnet.inference import predict_geometry

__all__ = ["LabelPlanner", "coverage"]

_FIT_TOLERANCE_M = 0.004
"""a label is executed only if its fit on the table's heightmap puts the pads within this of its label"""


class LabelPlanner:
    """Ground-truth labels of the current table, executed through the shared fit (the upper bound).

    Args:
        labels: the label store (shared across rounds, so each object and pose is labelled once).
        scene: a callable giving the table's objects at their present poses.
        k: grasps returned at most.
        min_quality: labels below this robust quality are not planned.
        nms_radius_m: no two returned grasps have centres closer than this.
        fit_tolerance_m: a label is planned only if its fit puts the pads within this of its label; None: at
            whatever height the fit finds (a perfect location and angle net on that heightmap).
        height_net: a Rad-Net with a geometry head: each label is placed at the pad height and width the net
            predicts there (`radnet.hand.place_top_down`), not fitted — a perfect location and angle at the height
            this system chooses; `fit_tolerance_m` is then not applied. None: fitted.
    """

    def __init__(
        self,
        labels: TopDownLabels,
        scene,
        k: int = 5,
        min_quality: float = 0.5,
        nms_radius_m: float = 0.02,
        fit_tolerance_m: float | None = _FIT_TOLERANCE_M,
        height_net=None,
    ):
        self.store, self.scene, self.k = labels, scene, k
        self.min_quality, self.nms_radius_m, self.fit_tolerance_m = min_quality, nms_radius_m, fit_tolerance_m
        self.height_net = height_net

    def plan(self, heightmap_m: np.ndarray, spec: HeightmapSpec) -> tuple[list[TopDownGrasp], np.ndarray]:
        """The best labels of the objects now on the table, fitted to `heightmap_m` (see `Planner.plan`)."""
        config = self.store.config
        found = self.store.scene_grasps(self.scene())
        # best quality first; among equals (a 10-sample average ties often) the deepest: more of the object
        # between the pads, its centre of mass nearer them
        order = np.lexsort((found.grasps.centers[:, 2], -found.quality))
        order = order[found.quality[order] >= self.min_quality]
        labels = found.grasps[order]
        u, v = spec.world_to_pixel(labels.centers[:, 0], labels.centers[:, 1])
        theta = np.arctan2(labels.axes[:, 1], labels.axes[:, 0])
        heightmap_m = spec.check(heightmap_m)
        if self.height_net is not None:
            z_m, width_m = predict_geometry(self.height_net, heightmap_m, u, v, theta)
            fitted = place_top_down(heightmap_m, spec, u, v, theta, z_m, width_m, config.gripper, config.fit)
        else:
            fitted = fit_top_down(heightmap_m, spec, u, v, theta, config.gripper, config.fit)
        keep = fitted.valid
        if self.fit_tolerance_m is not None and self.height_net is None:
            keep &= np.abs(fitted.z - labels.centers[:, 2]) <= self.fit_tolerance_m
        grasps: list[TopDownGrasp] = []
        for i in np.nonzero(keep)[0]:
            grasp = fitted.grasp(i, found.quality[order[i]])
            if any(math.hypot(grasp.x - chosen.x, grasp.y - chosen.y) < self.nms_radius_m for chosen in grasps):
                continue
            grasps.append(grasp)
            if len(grasps) >= self.k:
                break
        return grasps, np.array([g.confidence for g in grasps], dtype=np.float32)


def coverage(store: TopDownLabels, scene: Scene, min_quality: float) -> dict[int, bool]:
    """`{object_id: it has a collision-free top-down label of quality >= min_quality}` for the objects of `scene`."""
    found = store.scene_grasps(scene)
    good = set(found.object_ids[found.quality >= min_quality].tolist())
    return {o.object_id: o.object_id in good for o in scene.objects}
