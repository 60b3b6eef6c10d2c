"""A rigid object in a pybullet world: convex-decomposed collision shape, mass from density, pose.

pybullet reports a body's pose at its inertial frame; `Body` converts to and from the object frame
of the scene (`T_world_obj`), so callers never see the centre-of-mass offset.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from evonerf.sim.config import SimConfig
from evonerf.sim.decomposition import MassProperties, convex_decomposition, mass_properties

__all__ = ["Body", "pose_to_matrix", "matrix_to_pose"]


def pose_to_matrix(position: tuple, quaternion_xyzw: tuple) -> np.ndarray:
    """(4, 4) float64 transform of a pybullet position and (x, y, z, w) quaternion."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quaternion_xyzw).as_matrix()
    T[:3, 3] = position
    return T


def matrix_to_pose(T: np.ndarray) -> tuple[list[float], list[float]]:
    """pybullet position and (x, y, z, w) quaternion of a (4, 4) transform."""
    return T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist()


@dataclass
class Body:
    """One dynamic object of the world."""

    client: object
    """the `BulletClient` it lives in"""
    uid: int
    """pybullet body id"""
    object_id: int
    """the scene's id of the object (1-based, as in the masks)"""
    mass: MassProperties
    parts_path: Path
    """OBJ file of its convex parts, object frame"""

    @classmethod
    def from_mesh(
        cls, client, object_id: int, mesh: trimesh.Trimesh, T_world_obj: np.ndarray, config: SimConfig, name: str
    ) -> "Body":
        """Add `mesh` at `T_world_obj` as a dynamic body: V-HACD parts, mass = volume × density.

        Raises:
            MeshError: the mesh is not watertight, has no volume, or cannot be decomposed.
        """
        mass = mass_properties(mesh, config.density_kg_m3, name)
        parts_path = convex_decomposition(
            mesh,
            config.cache_dir or None,
            config.vhacd_resolution,
            config.vhacd_concavity,
            config.vhacd_max_vertices,
            config.shrinkwrap_spacing_m,
            name,
        )
        shape = client.createCollisionShape(client.GEOM_MESH, fileName=str(parts_path))
        position, quaternion = matrix_to_pose(np.asarray(T_world_obj, dtype=np.float64))
        inertial_position, inertial_quaternion = matrix_to_pose(mass.T_obj_inertial)
        uid = client.createMultiBody(
            baseMass=mass.mass_kg,
            baseCollisionShapeIndex=shape,
            basePosition=position,
            baseOrientation=quaternion,
            baseInertialFramePosition=inertial_position,
            baseInertialFrameOrientation=inertial_quaternion,
        )
        client.changeDynamics(
            uid,
            -1,
            localInertiaDiagonal=mass.inertia_diagonal.tolist(),
            lateralFriction=config.object_friction,
            collisionMargin=config.collision_margin_m,
        )
        return cls(client, uid, object_id, mass, parts_path)

    def pose(self) -> np.ndarray:
        """(4, 4) float64 `T_world_obj` now."""
        T_world_inertial = pose_to_matrix(*self.client.getBasePositionAndOrientation(self.uid))
        return T_world_inertial @ np.linalg.inv(self.mass.T_obj_inertial)

    def centre_world(self) -> np.ndarray:
        """(3,) world position of its centre of mass, metres."""
        return np.asarray(self.client.getBasePositionAndOrientation(self.uid)[0], dtype=np.float64)
