"""The planner a perfect Rad-Net would be: ground-truth top-down labels on the table as it is now.

Each object's vertical grasps are labelled once per stable pose (`datasets.labels.label_object` with
`sample_top_down`) and kept; on every call the labels of the objects' present poses are filtered for
collisions (`scene_grasps`) and, best quality first, fitted to the heightmap through
`radnet.hand.fit_top_down`, the rule Rad-Net and the analytic planner execute through. A label whose fit
lands elsewhere than it was labelled (a neighbour under a finger) is skipped. It is the upper bound every
planner is measured against.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from datasets.grasps import GraspConfig
from datasets.labels import ObjectLabels, SceneGrasps, label_object, scene_grasps
from datasets.quality import object_mass
from datasets.scene import Scene, SceneObject, stable_poses
from radnet.hand import fit_top_down
from radnet.heightmap import HeightmapSpec, TopDownGrasp

__all__ = ["LabelPlanner", "TopDownLabels", "coverage"]

_POSE_TOLERANCE_RAD = 0.05
"""an object rests on a stable pose when their up directions agree within this (settling tilts them)"""
_FIT_TOLERANCE_M = 0.004
"""a label is executed only if its fit on the table's heightmap puts the pads within this of its label"""


@dataclass
class _ObjectEntry:
    transforms: np.ndarray
    mass_kg: float
    labels: dict


class TopDownLabels:
    """Top-down labels of objects by stable pose, computed on first use and kept (keyed by mesh and settings).

    Args:
        config: the `grasps` section (gripper, fit, sampling, quality).
        metres_per_px: pitch of the heightmap the labels are fitted to.
        seed: seed of the labelling; each (mesh, pose) gets its own stream, so labels do not depend on order.
    """

    def __init__(self, config: GraspConfig, metres_per_px: float, seed: int = 0):
        self.config, self.metres_per_px, self.seed = config, metres_per_px, seed
        self._key = repr((config, metres_per_px, seed)).encode()
        self._objects: dict[str, _ObjectEntry] = {}

    def _entry(self, obj: SceneObject) -> tuple[str, _ObjectEntry]:
        digest = hashlib.sha256(self._key)
        digest.update(np.ascontiguousarray(obj.mesh.vertices, dtype=np.float64).tobytes())
        digest.update(np.ascontiguousarray(obj.mesh.faces, dtype=np.int64).tobytes())
        key = digest.hexdigest()
        if key not in self._objects:
            transforms, _ = stable_poses(obj.mesh, self.config.n_stable_poses)
            self._objects[key] = _ObjectEntry(transforms, object_mass(obj.mesh, self.config), {})
        return key, self._objects[key]

    def labels(self, obj: SceneObject) -> ObjectLabels:
        """The labels of the stable pose `obj` rests on now (no poses if it rests on none of them)."""
        key, entry = self._entry(obj)
        up_obj = obj.T_world_obj[2, :3]
        agree = entry.transforms[:, 2, :3] @ up_obj
        pose = int(np.argmax(agree)) if len(agree) and agree.max() >= math.cos(_POSE_TOLERANCE_RAD) else None
        if pose is None:
            return ObjectLabels([], entry.mass_kg)
        if pose not in entry.labels:
            words = [self.seed, pose, *np.frombuffer(bytes.fromhex(key[:16]), dtype=np.uint32).tolist()]
            rng = np.random.default_rng(np.random.SeedSequence(words))
            entry.labels[pose] = label_object(
                obj.mesh, rng, self.config, pose_indices=[pose], top_down_metres_per_px=self.metres_per_px
            )
        return entry.labels[pose]

    def scene_grasps(self, scene: Scene) -> SceneGrasps:
        """The collision-free top-down labels of every object of `scene` at its present pose."""
        labels = [self.labels(o) for o in scene.objects]
        return scene_grasps(scene, labels, self.config, top_down=True, pose_tolerance_rad=_POSE_TOLERANCE_RAD)


class LabelPlanner:
    """Ground-truth labels of the current table, executed through the shared fit (the upper bound).

    Args:
        labels: the label store (shared across rounds, so each object and pose is labelled once).
        scene: a callable giving the table's objects at their present poses.
        k: grasps returned at most.
        min_quality: labels below this robust quality are not planned.
        nms_radius_m: no two returned grasps have centres closer than this.
    """

    def __init__(self, labels: TopDownLabels, scene, k: int = 5, min_quality: float = 0.5, nms_radius_m: float = 0.02):
        self.store, self.scene, self.k = labels, scene, k
        self.min_quality, self.nms_radius_m = min_quality, nms_radius_m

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
        fitted = fit_top_down(spec.check(heightmap_m), spec, u, v, theta, config.gripper, config.fit)
        keep = fitted.valid & (np.abs(fitted.z - labels.centers[:, 2]) <= _FIT_TOLERANCE_M)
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
