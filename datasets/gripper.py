"""A parallel-jaw gripper as three boxes (palm and two fingers): its mesh, its collisions, its closing pads.

The grasp frame has x along the closing axis, z along the approach (the gripper moves along +z to
reach the object) and y = z × x; its origin is the grasp centre, midway between the finger pads.
The fingers' inner faces sit at x = ±width/2; their pads are centred on z = 0. `close_jaws` finds
where the fingers' flat inner faces, probed by a grid of rays, first touch a mesh. The dimensions
are `radnet.hand.GripperConfig`, the one hand geometry the planners and the simulator share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import fcl
import numpy as np
import trimesh

from radnet.hand import GripperConfig, check_gripper

__all__ = ["GripperConfig", "Gripper", "Contacts", "close_jaws"]


class Gripper:
    """The gripper geometry of a `GripperConfig`: boxes, mesh and collision checks at grasp poses."""

    def __init__(self, config: GripperConfig | None = None):
        self.config = config or GripperConfig()
        check_gripper(self.config)

    def pad_offsets(self) -> np.ndarray:
        """(P, 2) grasp-frame (y, z) of the contact probes on each finger's inner face.

        `pad_points` across the finger; along the approach from the tip to the palm at the spacing the pad's
        `pad_points` rows would have (at most 5 mm), so a rim that meets the finger above its pad stops it.
        """
        c = self.config
        n = c.pad_points
        ys = np.linspace(-c.finger_width_m / 2, c.finger_width_m / 2, n) if n > 1 else np.zeros(1)
        spacing = min(c.pad_length_m / max(n - 1, 1), 0.005)
        tip = c.pad_length_m / 2
        zs = np.linspace(tip, tip - c.finger_length_m, math.ceil(c.finger_length_m / spacing) + 1)
        return np.stack(np.meshgrid(ys, zs, indexing="ij"), axis=-1).reshape(-1, 2)

    def opening(self, width_m: np.ndarray | float) -> np.ndarray:
        """Jaw opening before closing on contacts `width_m` apart: width + 2 margins, at most the stroke."""
        c = self.config
        return np.minimum(np.asarray(width_m, dtype=np.float64) + 2 * c.open_margin_m, c.max_width_m)

    def boxes(self, width_m: np.ndarray | float, approach_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Palm and finger boxes in the grasp frame for jaw openings `width_m`.

        Args:
            width_m: (N,) or scalar distance between the fingers' inner faces, metres.
            approach_m: extend every box this far back along −z: the volume swept on a straight approach.

        Returns:
            extents: (3, 3) box sizes (palm, finger −x, finger +x), metres.
            centres: (N, 3, 3) box centres in the grasp frame (or (3, 3) for a scalar width).
        """
        c = self.config
        width = np.asarray(width_m, dtype=np.float64)
        tip_z = c.pad_length_m / 2
        palm_top = tip_z - c.finger_length_m
        extents = np.array(
            [
                [c.palm_width_m, c.palm_thickness_m, c.palm_height_m + approach_m],
                [c.finger_thickness_m, c.finger_width_m, c.finger_length_m + approach_m],
                [c.finger_thickness_m, c.finger_width_m, c.finger_length_m + approach_m],
            ]
        )
        centres = np.zeros(width.shape + (3, 3))
        centres[..., 0, 2] = palm_top - (c.palm_height_m + approach_m) / 2
        finger_z = tip_z - (c.finger_length_m + approach_m) / 2
        centres[..., 1, 0] = -(width / 2 + c.finger_thickness_m / 2)
        centres[..., 2, 0] = width / 2 + c.finger_thickness_m / 2
        centres[..., 1:, 2] = finger_z
        return extents, centres

    def corners(self, T_world_grasp: np.ndarray, width_m: np.ndarray, approach_m: float = 0.0) -> np.ndarray:
        """World corners of the boxes: (N, 3, 8, 3) for poses (N, 4, 4) and openings (N,)."""
        extents, centres = self.boxes(width_m, approach_m)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        local = centres[:, :, None, :] + signs[None, None] * extents[None, :, None, :] / 2
        R, t = T_world_grasp[:, None, :3, :3], T_world_grasp[:, None, :3, 3]
        return np.einsum("nbij,nbkj->nbki", R, local) + t[:, :, None, :]

    def mesh(self, T_world_grasp: np.ndarray, width_m: float, approach_m: float = 0.0) -> trimesh.Trimesh:
        """The gripper's collision mesh at pose `T_world_grasp` (4, 4) with jaws `width_m` apart."""
        extents, centres = self.boxes(float(width_m), approach_m)
        parts = []
        for size, centre in zip(extents, centres, strict=True):
            T_grasp_box = np.eye(4)
            T_grasp_box[:3, 3] = centre
            parts.append(trimesh.creation.box(extents=size, transform=np.asarray(T_world_grasp) @ T_grasp_box))
        return trimesh.util.concatenate(parts)

    def below_table(self, T_world_grasp: np.ndarray, width_m: np.ndarray, approach_m: float = 0.0) -> np.ndarray:
        """(N,) bool: some box reaches below the table top z = 0 (exact for boxes against a half-space)."""
        return self.corners(T_world_grasp, width_m, approach_m)[..., 2].min(axis=(1, 2)) < 0.0

    def collides(
        self,
        T_world_grasp: np.ndarray,
        width_m: np.ndarray,
        obstacles: list[fcl.CollisionObject],
        obstacle_bounds: list[np.ndarray],
        approach_m: float = 0.0,
    ) -> np.ndarray:
        """(N,) bool: the gripper boxes at each pose touch any obstacle (python-fcl, AABB-prefiltered).

        Args:
            T_world_grasp: (N, 4, 4) grasp poses.
            width_m: (N,) jaw openings.
            obstacles: fcl collision objects in the world frame.
            obstacle_bounds: their (2, 3) world AABBs (min, max), same order.
            approach_m: check the volume swept along this much straight approach, not just the pose.
        """
        T_world_grasp = np.asarray(T_world_grasp, dtype=np.float64).reshape(-1, 4, 4)
        width = np.broadcast_to(np.asarray(width_m, dtype=np.float64), (len(T_world_grasp),))
        hit = np.zeros(len(T_world_grasp), dtype=bool)
        if not obstacles or not len(T_world_grasp):
            return hit
        extents, centres = self.boxes(width, approach_m)
        corners = self.corners(T_world_grasp, width, approach_m)
        box_lo, box_hi = corners.min(axis=2), corners.max(axis=2)  # (N, 3, 3)
        shapes = [fcl.CollisionObject(fcl.Box(*size)) for size in extents]
        request = fcl.CollisionRequest()
        for obstacle, bounds in zip(obstacles, obstacle_bounds, strict=True):
            near = np.all((box_lo <= bounds[1]) & (box_hi >= bounds[0]), axis=2)  # (N, 3)
            for n, b in zip(*np.nonzero(near & ~hit[:, None]), strict=True):
                if hit[n]:
                    continue
                R = T_world_grasp[n, :3, :3]
                shapes[b].setTransform(fcl.Transform(R, R @ centres[n, b] + T_world_grasp[n, :3, 3]))
                if fcl.collide(shapes[b], obstacle, request, fcl.CollisionResult()) > 0:
                    hit[n] = True
        return hit


@dataclass
class Contacts:
    """Where closing jaws touch a mesh: jaw 0 moves along +axis, jaw 1 along −axis, P probes per pad."""

    valid: np.ndarray
    """(N,) bool: both jaws touched the outside of the mesh within the opening, no pad started inside it"""
    points: np.ndarray
    """(N, 2, P, 3) where each pad probe meets the mesh, metres (NaN where it does not)"""
    normals: np.ndarray
    """(N, 2, P, 3) outward surface normals there (NaN where no hit)"""
    touching: np.ndarray
    """(N, 2, P) bool: the probe touches, within the pad compliance of its jaw's first touch"""
    widths: np.ndarray
    """(N,) jaw opening at first touch on both sides, metres (NaN where invalid)"""
    travel: np.ndarray
    """(N, 2) distance each jaw moved before its first touch, metres (inf where it touched nothing)"""


def close_jaws(
    mesh: trimesh.Trimesh,
    centers: np.ndarray,
    axes: np.ndarray,
    approaches: np.ndarray,
    openings: np.ndarray,
    gripper: GripperConfig,
) -> Contacts:
    """Close two flat pads that start `openings` apart onto `mesh`, by batched ray casts from pad probes.

    Each jaw stops at its first touch; its probes within `pad_compliance_m` of that touch are contacts.
    A jaw whose probe starts inside the material (its first hit is an exit) or that meets nothing is invalid.

    Args:
        mesh: watertight mesh, same frame as the grasps.
        centers, axes, approaches: (N, 3) grasp centres, unit closing axes, unit approaches.
        openings: (N,) jaw distance before closing, metres.
        gripper: pad size, probes and compliance.
    """
    n = len(centers)
    offsets = Gripper(gripper).pad_offsets()  # (P, 2)
    p = len(offsets)
    ys = np.cross(approaches, axes)
    pad = offsets[None, :, 0, None] * ys[:, None, :] + offsets[None, :, 1, None] * approaches[:, None, :]  # (N, P, 3)
    half = (openings / 2)[:, None, None]
    origins = np.stack(
        [centers[:, None] - axes[:, None] * half + pad, centers[:, None] + axes[:, None] * half + pad], axis=1
    )  # (N, 2, P, 3)
    directions = np.broadcast_to(np.stack([axes, -axes], axis=1)[:, :, None, :], origins.shape)
    flat_o, flat_d = origins.reshape(-1, 3), np.ascontiguousarray(directions).reshape(-1, 3)
    tri, ray, loc = mesh.ray.intersects_id(flat_o, flat_d, multiple_hits=False, return_locations=True)
    t = np.full(len(flat_o), np.inf)
    normals = np.full((len(flat_o), 3), np.nan)
    t[ray] = np.einsum("ij,ij->i", loc - flat_o[ray], flat_d[ray])
    normals[ray] = mesh.face_normals[tri]
    t = t.reshape(n, 2, p)
    normals = normals.reshape(n, 2, p, 3)
    within = t <= openings[:, None, None]
    exiting = within & (np.einsum("njpi,njpi->njp", np.nan_to_num(normals), directions) >= 0)
    t_first = np.where(within, t, np.inf).min(axis=2)  # (N, 2)
    valid = np.isfinite(t_first).all(axis=1) & ~exiting.any(axis=(1, 2))
    valid &= t_first.sum(axis=1) <= openings
    touching = within & (t <= t_first[..., None] + gripper.pad_compliance_m) & valid[:, None, None]
    points = origins + directions * np.where(touching, t, np.nan)[..., None]
    widths = np.where(valid, openings - t_first.sum(axis=1), np.nan)
    return Contacts(valid, points, normals, touching, widths, t_first)
