"""Multi-object tabletop scenes: objects on stable poses, random SE(2) placement, no overlap.

Evo-NeRF B: each object rests on one of its most probable stable poses, at x, y uniform in ±0.2 m
and yaw uniform in ±π/2, placed only where python-fcl finds it clear of the objects already there.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import fcl
import numpy as np
import trimesh

from configs import InputError, atomic_write
from datasets.objects import GLASS_KINDS, GLASSWARE_KINDS, make_glassware

MeshChoice = trimesh.Trimesh | Sequence[trimesh.Trimesh]
"""what a name stands for when composing: one mesh, or several of one kind to draw from"""

__all__ = [
    "SceneConfig",
    "SceneObject",
    "Scene",
    "stable_poses",
    "resting_side",
    "compose_scene",
    "draw_object",
    "fcl_object",
    "in_collision",
]


@dataclass
class SceneConfig:
    """How scenes are composed."""

    n_objects_min: int = 1
    """fewest objects in a scene — 1, Evo-NeRF B"""
    n_objects_max: int = 3
    """most objects in a scene — 3, Evo-NeRF B"""
    kinds: tuple[str, ...] = GLASS_KINDS
    """procedural kinds to draw from — the glass ones; tape_dispenser is out of distribution (Evo-NeRF D.1)"""
    placement_range_m: float = 0.2
    """object x and y are uniform in ± this, metres — ±0.2 m, Evo-NeRF B"""
    yaw_range_rad: float = math.pi / 2
    """object yaw about z is uniform in ± this, radians — ±π/2, Evo-NeRF B"""
    n_stable_poses: int = 10
    """the most probable stable poses an object is placed on — 10, Evo-NeRF B"""
    max_placement_tries: int = 200
    """random placements tried per object before the scene is declared too crowded (our choice)"""


@dataclass
class SceneObject:
    """One object of a scene: its mesh in its own frame and where it stands."""

    object_id: int
    """1-based id, as in the masks (0 is background)"""
    kind: str
    mesh: trimesh.Trimesh
    T_world_obj: np.ndarray
    """(4, 4) float64 pose of the object frame in the world frame"""
    stable_pose: int = 0
    """index of the stable pose it rests on, most probable first"""

    def world_mesh(self) -> trimesh.Trimesh:
        return self.mesh.copy().apply_transform(self.T_world_obj)


@dataclass
class Scene:
    """Objects on the table (z = 0) and the seed that made them."""

    objects: list[SceneObject]
    seed: int | None = None

    def world_meshes(self) -> list[trimesh.Trimesh]:
        return [o.world_mesh() for o in self.objects]

    def obstacles(self) -> tuple[list[fcl.CollisionObject], list[np.ndarray]]:
        """Each object's fcl collision object and world axis-aligned box (2, 3) — what `Gripper.collides` checks."""
        bounds = []
        for o in self.objects:
            corners = trimesh.bounds.corners(o.mesh.bounds) @ o.T_world_obj[:3, :3].T + o.T_world_obj[:3, 3]
            bounds.append(np.stack([corners.min(0), corners.max(0)]))
        return [fcl_object(o.mesh, o.T_world_obj) for o in self.objects], bounds

    def save(self, folder: Path, extra: dict | None = None) -> None:
        """Write `scene.json` (objects, poses and any `extra` fields) and `meshes/<id>_<kind>.ply` (object frame)."""
        folder = Path(folder)
        (folder / "meshes").mkdir(parents=True, exist_ok=True)
        records = []
        for obj in self.objects:
            mesh_path = f"meshes/{obj.object_id:02d}_{obj.kind}.ply"
            obj.mesh.export(folder / mesh_path)
            records.append(
                {
                    "object_id": obj.object_id,
                    "kind": obj.kind,
                    "mesh": mesh_path,
                    "stable_pose": obj.stable_pose,
                    "T_world_obj": np.asarray(obj.T_world_obj).tolist(),
                }
            )
        data = {"format": SCENE_FORMAT, "version": SCENE_VERSION, "seed": self.seed, "objects": records}
        data.update(extra or {})
        atomic_write(folder / "scene.json", json.dumps(data, indent=1))

    @classmethod
    def load(cls, folder: Path) -> "Scene":
        """The scene of a folder `save` wrote; an InputError naming the file if its `scene.json` is not one
        (missing, another tool's, or naming a mesh that is not there)."""
        folder = Path(folder)
        path = folder / "scene.json"
        if not path.is_file():
            raise InputError(f"{folder}: no scene.json (not a rendered scene folder)")
        data = _scene_data(path)
        if data is None:
            raise InputError(f"{path} is not an evonerf scene (another tool's scene.json?)")
        for r in data["objects"]:
            if not (folder / r["mesh"]).is_file():
                raise InputError(f"{path}: object {r['object_id']}'s mesh {r['mesh']} does not exist")
        objects = [
            SceneObject(
                r["object_id"],
                r["kind"],
                trimesh.load(folder / r["mesh"], force="mesh"),
                np.asarray(r["T_world_obj"], dtype=np.float64),
                r.get("stable_pose", 0),
            )
            for r in data["objects"]
        ]
        return cls(objects, data.get("seed"))


SCENE_FORMAT = "evonerf.scene"
"""the `format` a `scene.json` written by `Scene.save` names, so another tool's file is told apart"""
SCENE_VERSION = 1
"""its `version`; files from before the marker carry neither and read as version 0 when their layout is ours"""


def _scene_data(path: Path) -> dict | None:
    """The content of a `scene.json` this project wrote, or None for another tool's (or an unreadable one)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(data, dict):
        return None
    if "format" in data:
        return data if data["format"] == SCENE_FORMAT and data.get("version") == SCENE_VERSION else None
    keys = {"object_id", "kind", "mesh", "T_world_obj"}
    objects = data.get("objects")
    ours = isinstance(objects, list) and all(isinstance(o, dict) and keys <= o.keys() for o in objects)
    return data if ours else None


def has_scene(folder: Path) -> bool:
    """Whether `folder` holds a `scene.json` that `Scene.load` reads (ours, not another tool's of the same name)."""
    path = Path(folder) / "scene.json"
    return path.is_file() and _scene_data(path) is not None


def resting_side(T_world_obj: np.ndarray) -> str:
    """ "upright", "side" or "upside_down": where the object frame's +z (a glass's mouth) points, within 30°."""
    up = float(np.asarray(T_world_obj)[2, 2])
    return "upright" if up > math.cos(math.pi / 6) else "upside_down" if up < -math.cos(math.pi / 6) else "side"


_POSES: dict[str, tuple[np.ndarray, np.ndarray]] = {}
"""`stable_poses` results by mesh and count: library meshes recur in every scene, and the search costs 0.3 s"""


def stable_poses(mesh: trimesh.Trimesh, n: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """The `n` most probable stable poses of `mesh` on a plane, as trimesh computes them (kept per mesh).

    Returns:
        transforms: (k, 4, 4) float64, each placing the mesh at rest on z = 0, k ≤ n.
        probabilities: (k,) float64 quasi-static probabilities renormalised to sum to 1.
    """
    digest = hashlib.sha256(str(n).encode())
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    key = digest.hexdigest()
    if key not in _POSES:
        if len(_POSES) >= 1024:  # fresh procedural meshes never recur: keep memory bounded
            _POSES.clear()
        transforms, probs = trimesh.poses.compute_stable_poses(mesh, n_samples=1)
        order = np.argsort(-probs, kind="stable")[:n]
        transforms, probs = transforms[order], probs[order]
        for T in transforms:  # rest exactly on the table, whatever trimesh's rounding
            T[2, 3] -= (mesh.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min()
        _POSES[key] = transforms, probs / probs.sum()
    transforms, probs = _POSES[key]
    return transforms.copy(), probs.copy()


def fcl_object(mesh: trimesh.Trimesh, T_world_mesh: np.ndarray | None = None) -> fcl.CollisionObject:
    """A python-fcl collision object of a mesh (BVH of its triangles) at a pose."""
    model = fcl.BVHModel()
    model.beginModel(len(mesh.vertices), len(mesh.faces))
    model.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32))
    model.endModel()
    T = np.eye(4) if T_world_mesh is None else np.asarray(T_world_mesh)
    return fcl.CollisionObject(model, fcl.Transform(T[:3, :3], T[:3, 3]))


def in_collision(a: fcl.CollisionObject, b: fcl.CollisionObject) -> bool:
    """Whether two fcl objects touch or intersect."""
    return fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0


def _yaw(angle: float, x: float, y: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)


def draw_object(
    config: SceneConfig, rng: np.random.Generator, meshes: Mapping[str, MeshChoice] | None = None
) -> tuple[str, trimesh.Trimesh]:
    """A random object: a procedural one of `config.kinds`, or a copy of one of `meshes` (a name, then its mesh).

    `meshes` maps a name (a kind) to a mesh or to several meshes of that kind (a `MeshLibrary` split).
    """
    if meshes is None:
        kind = str(rng.choice(list(config.kinds)))
        return kind, make_glassware(kind, rng)
    kind = str(rng.choice(sorted(meshes)))
    choice = meshes[kind]
    if isinstance(choice, trimesh.Trimesh):
        return kind, choice.copy()
    return kind, choice[int(rng.integers(len(choice)))].copy()


def compose_scene(
    config: SceneConfig,
    rng: np.random.Generator,
    meshes: Mapping[str, MeshChoice] | None = None,
    n_objects: int | None = None,
) -> Scene:
    """Place objects one by one on stable poses at random SE(2) poses, clear of each other.

    Args:
        config: composition rules.
        rng: the only source of randomness.
        meshes: meshes by name (user meshes, or a mesh library's split by kind) to draw from instead of
            procedural `config.kinds`.
        n_objects: a fixed count instead of one uniform in [n_objects_min, n_objects_max].
    """
    unknown = [k for k in config.kinds if k not in GLASSWARE_KINDS]
    if unknown and meshes is None:
        raise InputError(f"scene.kinds: unknown kind(s) {unknown}; kinds: {', '.join(GLASSWARE_KINDS)}")
    if meshes is not None and not meshes:
        raise InputError("no object meshes to compose a scene from")
    if n_objects is None:
        n_objects = int(rng.integers(config.n_objects_min, config.n_objects_max + 1))
    if n_objects < 1:
        raise InputError(f"a scene needs at least one object, got {n_objects}")
    objects: list[SceneObject] = []
    placed: list[fcl.CollisionObject] = []
    for object_id in range(1, n_objects + 1):
        kind, mesh = draw_object(config, rng, meshes)
        poses, probs = stable_poses(mesh, config.n_stable_poses)
        pose_index = int(rng.choice(len(probs), p=probs))
        T_table_rest = poses[pose_index]
        # Centre the footprint on the sampled (x, y) so the range applies to the object, not its frame.
        rest_centre = mesh.bounds.mean(0) @ T_table_rest[:3, :3].T + T_table_rest[:3, 3]
        for _ in range(config.max_placement_tries):
            x, y = rng.uniform(-config.placement_range_m, config.placement_range_m, size=2)
            yaw = rng.uniform(-config.yaw_range_rad, config.yaw_range_rad)
            centring = np.eye(4)
            centring[:2, 3] = -rest_centre[:2]
            T_world_obj = _yaw(yaw, x, y) @ centring @ T_table_rest
            candidate = fcl_object(mesh, T_world_obj)
            if not any(in_collision(candidate, other) for other in placed):
                break
        else:
            raise InputError(
                f"could not place object {object_id} ({kind}) clear of the others in "
                f"{config.max_placement_tries} tries; use fewer objects"
            )
        placed.append(candidate)
        objects.append(SceneObject(object_id, kind, mesh, T_world_obj, pose_index))
    return Scene(objects)
