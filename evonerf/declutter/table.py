"""The simulated table of one decluttering round: a pybullet world, its Mitsuba look, and what the scene is now.

`SimTable` composes a packed or piled scene from a seed, keeps the physics (`evonerf.sim.World`) and renders
views of the objects at their current poses with the dataset's renderer and pose noise.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from configs import InputError
from datasets.render import RenderConfig, SceneRenderer, sample_look
from datasets.scene import Scene, SceneConfig, SceneObject, compose_scene, draw_object
from evonerf.camera import Camera
from evonerf.declutter.config import DeclutterConfig

__all__ = ["SimTable", "compose_pile", "world_box"]


def world_box(mesh: trimesh.Trimesh, T_world_obj: np.ndarray) -> np.ndarray:
    """(2, 3) axis-aligned world bounds (min, max) of a mesh at a pose."""
    world = mesh.vertices @ np.asarray(T_world_obj)[:3, :3].T + np.asarray(T_world_obj)[:3, 3]
    return np.stack([world.min(0), world.max(0)])


def compose_pile(
    config: SceneConfig,
    declutter: DeclutterConfig,
    rng: np.random.Generator,
    n_objects: int,
    meshes: dict[str, trimesh.Trimesh] | None = None,
) -> Scene:
    """Objects at random orientations above a small area, stacked with gaps; physics makes the pile."""
    if n_objects < 1:
        raise InputError(f"a scene needs at least one object, got {n_objects}")
    objects, floor = [], 0.0
    for object_id in range(1, n_objects + 1):
        kind, mesh = draw_object(config, rng, meshes)
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        lo, hi = world_box(mesh, T)
        x, y = rng.uniform(-declutter.pile_range_m, declutter.pile_range_m, size=2)
        T[:3, 3] = (x, y, 0.0) - (lo + hi) / 2 * (1, 1, 0) + (0, 0, floor + declutter.pile_drop_gap_m - lo[2])
        floor += declutter.pile_drop_gap_m + hi[2] - lo[2]
        objects.append(SceneObject(object_id, kind, mesh, T))
    return Scene(objects)


class SimTable:
    """One round's table: objects in pybullet, their look, and renders at their current poses.

    Args:
        seed: the scene's seed; the same seed gives the same objects, poses and look for every method.
        n_objects: objects on the table.
        scene_config, render, sim, gripper: the `scene`, `render`, `sim` and `grasps.gripper` sections.
        declutter: the `declutter` section (scene type, pile settings).
        meshes: user meshes by name to draw from instead of procedural glassware.
    """

    def __init__(self, seed, n_objects, scene_config, render: RenderConfig, sim, gripper, declutter, meshes=None):
        from evonerf.sim import World

        rng = np.random.default_rng(seed)
        if declutter.scene_type == "pile":
            scene = compose_pile(scene_config, declutter, rng, n_objects, meshes)
        else:
            scene = compose_scene(scene_config, rng, meshes=meshes, n_objects=n_objects)
        self.render_config = render
        self.look = sample_look(scene, render, rng)
        self.world = World.from_scene(scene, sim, gripper)
        if declutter.scene_type == "pile":
            self.world.step_for(declutter.pile_settle_s)
        self._objects = {o.object_id: o for o in scene.objects}
        self.n_objects = len(scene.objects)
        self._renderer: SceneRenderer | None = None
        self._rendered_poses: dict | None = None

    def kind(self, object_id: int) -> str:
        return self._objects[object_id].kind

    def scene(self) -> Scene:
        """The objects still on the table, at their current poses."""
        poses = self.world.object_poses()
        objects = [self._objects[i] for i in sorted(poses)]
        return Scene([SceneObject(o.object_id, o.kind, o.mesh, poses[o.object_id], o.stable_pose) for o in objects])

    def boxes(self) -> dict[int, np.ndarray]:
        """`{object_id: (2, 3) world bounds}` of the objects on the table now."""
        return {o.object_id: world_box(o.mesh, o.T_world_obj) for o in self.scene().objects}

    def render(self, camera: Camera, seed: int) -> np.ndarray:
        """RGB (H, W, 3) float32 of the table now, path traced with sampler seed `seed`."""
        poses = self.world.object_poses()
        if (
            self._rendered_poses is None
            or poses.keys() != self._rendered_poses.keys()
            or any(not np.array_equal(poses[i], self._rendered_poses[i]) for i in poses)
        ):
            self._renderer = SceneRenderer(self.scene(), self.look, self.render_config)
            self._rendered_poses = poses
        return self._renderer.render(camera, seed).rgb

    def nearest_object(self, x: float, y: float) -> int | None:
        """The object whose bounding box (in x, y) is nearest to a point; None on an empty table."""
        best, best_d = None, np.inf
        for object_id, (lo, hi) in self.boxes().items():
            d = float(np.hypot(*np.maximum(0.0, np.maximum(lo[:2] - (x, y), (x, y) - hi[:2]))))
            if d < best_d:
                best, best_d = object_id, d
        return best

    def close(self) -> None:
        self.world.close()
