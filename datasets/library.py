"""The mesh library and its label store: fixed procedural meshes per kind, labelled once per stable pose.

Dex-Net's way: a dataset draws its objects from a fixed set of meshes (`MeshLibrary`), and each mesh's
vertical grasps are labelled once per stable pose and kept (`TopDownLabels`), in memory and, given a
folder, on disk. A scene then only places library meshes, filters their labels for collisions and
projects them. The first `test_meshes_per_kind` meshes of each kind are held out: a test scene places
only those and a train scene never does, so validation measures unseen objects.

A cached label file is keyed by everything that changes it — `LABEL_VERSION`, the mesh's vertices and
faces, the whole `grasps` config (gripper, fit, sampling, quality), the heightmap pitch and the seed —
so a cache made with another gripper or config is never read.
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from configs import InputError, atomic_write
from datasets.grasps import GraspBatch, GraspConfig
from datasets.labels import ObjectLabels, PoseLabels, SceneGrasps, label_object, scene_grasps
from datasets.objects import GLASSWARE_KINDS, make_glassware
from datasets.quality import object_mass
from datasets.scene import Scene, SceneObject, stable_poses

__all__ = ["LABEL_VERSION", "MeshLibrary", "TopDownLabels"]

LABEL_VERSION = 1
"""Bumped whenever the labeller gives other labels for the same mesh and config, so old caches go unread."""

POSE_TOLERANCE_RAD = 0.05
"""an object rests on a stable pose when their up directions agree within this (settling tilts them)"""


class MeshLibrary:
    """`meshes_per_kind` procedural meshes of each kind, the same for the same seed on any machine.

    Args:
        kinds: procedural kinds (`datasets.objects.GLASSWARE_KINDS`).
        meshes_per_kind: meshes made of each kind.
        test_meshes_per_kind: how many of them (the first) only the test split places.
        seed: the library's seed; mesh i of a kind comes from (seed, kind, i) alone.
    """

    def __init__(self, kinds: tuple[str, ...], meshes_per_kind: int, test_meshes_per_kind: int, seed: int = 0):
        unknown = [k for k in kinds if k not in GLASSWARE_KINDS]
        if unknown:
            raise InputError(f"unknown kind(s) {unknown}; kinds: {', '.join(GLASSWARE_KINDS)}")
        if not 0 < test_meshes_per_kind < meshes_per_kind:
            raise InputError(
                f"a mesh library needs 0 < test meshes ({test_meshes_per_kind}) < meshes per kind ({meshes_per_kind})"
            )
        self.test_meshes_per_kind = test_meshes_per_kind
        self.meshes = {kind: [self._make(kind, i, seed) for i in range(meshes_per_kind)] for kind in kinds}

    @staticmethod
    def _make(kind: str, index: int, seed: int) -> trimesh.Trimesh:
        mesh = make_glassware(kind, np.random.default_rng([seed, GLASSWARE_KINDS.index(kind), index]))
        mesh.metadata["library_mesh"] = f"{kind}/{index:02d}"  # kept by copies; scene records name it
        return mesh

    def mesh(self, name: str) -> trimesh.Trimesh:
        """The library mesh a scene record names (`wineglass/03`)."""
        if not isinstance(name, str):  # a record of fresh or user meshes names none
            raise InputError(f"the record names no library mesh ({name!r}): its meshes were not the library's")
        kind, _, index = name.partition("/")
        try:
            return self.meshes[kind][int(index)]
        except (KeyError, ValueError, IndexError):
            raise InputError(f"mesh {name!r} is not in this library (kinds {', '.join(self.meshes)})") from None

    def scene(self, objects: list[dict]) -> Scene:
        """The scene a dataset record's `meta["objects"]` describes, its meshes drawn from this library."""
        return Scene(
            [
                SceneObject(
                    o["object_id"],
                    o["kind"],
                    self.mesh(o["mesh"]),
                    np.asarray(o["T_world_obj"], np.float64),
                    o.get("stable_pose", 0),
                )
                for o in objects
            ]
        )

    def split(self, split: str) -> dict[str, list[trimesh.Trimesh]]:
        """The meshes a scene of `split` ("train" or "test") may place, by kind."""
        if split not in ("train", "test"):
            raise InputError(f"unknown split {split!r}; splits: train, test")
        n = self.test_meshes_per_kind
        return {kind: (m[:n] if split == "test" else m[n:]) for kind, m in self.meshes.items()}


@dataclass
class _ObjectEntry:
    key: str
    transforms: np.ndarray
    mass_kg: float
    labels: dict[int, ObjectLabels]


class TopDownLabels:
    """Top-down labels of objects by stable pose, computed on first use and kept (keyed by mesh and settings).

    Args:
        config: the `grasps` section (gripper, fit, sampling, quality).
        metres_per_px: pitch of the heightmap the labels are fitted to.
        seed: seed of the labelling; each (mesh, pose) gets its own stream, so labels do not depend on order.
        cache_dir: folder that keeps labels between runs and processes (None: memory only).
    """

    def __init__(self, config: GraspConfig, metres_per_px: float, seed: int = 0, cache_dir: str | Path | None = None):
        self.config, self.metres_per_px, self.seed = config, metres_per_px, seed
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self._key = repr((LABEL_VERSION, config, metres_per_px, seed)).encode()
        self._objects: dict[str, _ObjectEntry] = {}

    def _entry(self, mesh: trimesh.Trimesh) -> _ObjectEntry:
        digest = hashlib.sha256(self._key)
        digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
        digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
        key = digest.hexdigest()
        if key not in self._objects:
            transforms, _ = stable_poses(mesh, self.config.n_stable_poses)
            self._objects[key] = _ObjectEntry(key, transforms, object_mass(mesh, self.config), {})
        return self._objects[key]

    def labels(self, obj: SceneObject) -> ObjectLabels:
        """The labels of the stable pose `obj` rests on now (no poses if it rests on none of them)."""
        entry = self._entry(obj.mesh)
        agree = entry.transforms[:, 2, :3] @ obj.T_world_obj[2, :3]
        if not len(agree) or agree.max() < math.cos(POSE_TOLERANCE_RAD):
            return ObjectLabels([], entry.mass_kg)
        pose = int(np.argmax(agree))
        if pose not in entry.labels:
            cached = self._read(entry, pose)
            entry.labels[pose] = cached if cached is not None else self._label(obj.mesh, entry, pose)
        return entry.labels[pose]

    def scene_grasps(self, scene: Scene) -> SceneGrasps:
        """The collision-free top-down labels of every object of `scene` at its present pose."""
        labels = [self.labels(o) for o in scene.objects]
        return scene_grasps(scene, labels, self.config, top_down=True, pose_tolerance_rad=POSE_TOLERANCE_RAD)

    def _label(self, mesh: trimesh.Trimesh, entry: _ObjectEntry, pose: int) -> ObjectLabels:
        words = [self.seed, pose, *np.frombuffer(bytes.fromhex(entry.key[:16]), dtype=np.uint32).tolist()]
        rng = np.random.default_rng(np.random.SeedSequence(words))
        labels = label_object(mesh, rng, self.config, pose_indices=[pose], top_down_metres_per_px=self.metres_per_px)
        if self.cache_dir is not None:
            self._write(entry, pose, labels)
        return labels

    def _path(self, entry: _ObjectEntry, pose: int) -> Path:
        return self.cache_dir / entry.key[:2] / f"{entry.key}_{pose}.npz"

    def _write(self, entry: _ObjectEntry, pose: int, labels: ObjectLabels) -> None:
        """Full float64 precision, so a cached label is the label, bit for bit (datasets stay deterministic)."""
        found = labels.poses[0] if labels.poses else None
        grasps = found.grasps if found else GraspBatch.empty()
        buffer = io.BytesIO()
        np.savez(
            buffer,
            labelled=np.array(found is not None),
            T_table_obj=found.T_table_obj if found else np.eye(4),
            probability=np.array(found.probability if found else 0.0),
            quality=found.quality if found else np.zeros(0),
            **{f: getattr(grasps, f) for f in ("centers", "axes", "approaches", "widths")},
        )
        atomic_write(self._path(entry, pose), buffer.getvalue())

    def _read(self, entry: _ObjectEntry, pose: int) -> ObjectLabels | None:
        if self.cache_dir is None or not self._path(entry, pose).is_file():
            return None
        with np.load(self._path(entry, pose)) as data:
            if not bool(data["labelled"]):
                return ObjectLabels([], entry.mass_kg)
            grasps = GraspBatch(*(data[f] for f in ("centers", "axes", "approaches", "widths")))
            found = PoseLabels(pose, data["T_table_obj"], float(data["probability"]), grasps, data["quality"])
        return ObjectLabels([found], entry.mass_kg)
