"""The simulated table: a pybullet world of glassware and a floating gripper that executes grasps.

Each `World` owns its own `BulletClient` in DIRECT mode (never pybullet's global state), so worlds
are independent and a world replays identically given the same calls. A grasp goes pre-grasp →
straight approach (aborted on contact) → close → lift; success is an object between both fingers
that rose with the hand, and that object leaves the world.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import Literal

import numpy as np

from configs import ConfigError, InputError
from datasets.gripper import GripperConfig
from datasets.scene import Scene
from evonerf.sim.decomposition import default_cache_dir, redirect_c_stdout

with redirect_c_stdout(os.devnull, fd=2):  # pybullet's C code prints its build time to stderr on import
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

from evonerf.sim.body import Body  # noqa: E402
from evonerf.sim.config import SimConfig  # noqa: E402
from evonerf.sim.gripper import Gripper, write_gripper_urdf  # noqa: E402
from radnet.heightmap import TopDownGrasp  # noqa: E402
from sixdof.candidates import SixDofGrasp  # noqa: E402

__all__ = ["World", "GraspOutcome", "GraspReason"]

log = logging.getLogger(__name__)

GraspReason = Literal["success", "pregrasp_collision", "approach_collision", "nothing_between_fingers", "not_lifted"]

_PARK_HEIGHT_M = 1.0
"""the hand waits this high above the table between grasps, out of every object's way"""


@dataclass(frozen=True)
class GraspOutcome:
    """What happened when the gripper tried one grasp."""

    success: bool
    reason: GraspReason
    object_id: int | None
    """the object held between the fingers (removed from the world on success), else None"""
    closed_width_m: float | None
    """jaw opening after closing (about 0 when the fingers met), metres; None when it never closed"""
    sim_seconds: float
    """simulated time the attempt took, including the settling after it, seconds"""
    collided_with: str | None = None
    """on a collision, what the hand met highest: "table" or "object N" (N its scene id); else None"""
    collision_z_m: float | None = None
    """on a collision, the height of that contact above the table, metres; else None"""


def _check_pose(T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"grasp pose must be a finite (4, 4) matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or np.any(T[3] != (0, 0, 0, 1)):
        raise InputError("grasp pose is not a rigid transform (its rotation is not orthonormal with det +1)")
    return T


class World:
    """A table (static plane at z = 0), dynamic objects by scene id, and the gripper."""

    def __init__(self, config: SimConfig | None = None, gripper: GripperConfig | None = None):
        """An empty table and the parked hand.

        Args:
            config: the `sim` section.
            gripper: the hand's geometry — pass `grasps.gripper` so it is the hand the labels assume.
        """
        self.config = config = config or SimConfig()
        geometry = gripper or GripperConfig()
        if not config.timestep_s > 0 or not config.waypoint_step_m > 0 or not config.approach_speed_m_s > 0:
            raise ConfigError("sim.timestep_s, sim.waypoint_step_m and sim.approach_speed_m_s must be positive")
        with redirect_c_stdout(os.devnull):  # pybullet prints "argv[0]=" to stdout on connecting
            self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self.client.setPhysicsEngineParameter(
            fixedTimeStep=config.timestep_s, numSolverIterations=config.solver_iterations
        )
        self.client.setGravity(0.0, 0.0, -config.gravity_m_s2)
        plane = self.client.createCollisionShape(pybullet.GEOM_PLANE)
        self.table = self.client.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=plane)
        self.client.changeDynamics(self.table, -1, lateralFriction=config.table_friction)
        cache = config.cache_dir or default_cache_dir()
        T_world_park = np.eye(4)
        T_world_park[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach pointing down
        T_world_park[2, 3] = _PARK_HEIGHT_M
        self._T_world_park = T_world_park
        urdf = write_gripper_urdf(geometry, config.gripper, cache)
        self.gripper = Gripper(self.client, geometry, config.gripper, urdf, T_world_park)
        self.bodies: dict[int, Body] = {}
        self.steps = 0

    @classmethod
    def from_scene(cls, scene: Scene, config: SimConfig | None = None, gripper: GripperConfig | None = None) -> "World":
        """A world with every object of `scene` at its pose, settled for `config.settle_s` (see `__init__`)."""
        world = cls(config, gripper)
        for obj in scene.objects:
            world.add(obj.object_id, obj.mesh, obj.T_world_obj, f"object {obj.object_id} ({obj.kind})")
        world.step_for(world.config.settle_s)
        return world

    def add(self, object_id: int, mesh, T_world_obj: np.ndarray, name: str | None = None) -> Body:
        """Add a watertight mesh (object frame, metres) as a dynamic body under the scene id `object_id`."""
        if object_id in self.bodies:
            raise InputError(f"object id {object_id} is already in the world")
        body = Body.from_mesh(self.client, object_id, mesh, T_world_obj, self.config, name or f"object {object_id}")
        self.bodies[object_id] = body
        return body

    def remove(self, object_id: int) -> None:
        """Take an object out of the world."""
        if object_id not in self.bodies:
            raise InputError(f"no object {object_id} in the world (objects: {sorted(self.bodies)})")
        self.client.removeBody(self.bodies.pop(object_id).uid)

    def object_poses(self) -> dict[int, np.ndarray]:
        """`{object_id: T_world_obj}` of the objects still in the world, (4, 4) float64 each."""
        return {object_id: body.pose() for object_id, body in self.bodies.items()}

    @property
    def sim_time_s(self) -> float:
        """Simulated seconds since the world was made."""
        return self.steps * self.config.timestep_s

    def step(self, n: int = 1) -> None:
        """Advance the physics `n` steps."""
        for _ in range(n):
            self.gripper.before_step()
            self.client.stepSimulation()
        self.steps += n

    def step_for(self, seconds: float) -> None:
        """Advance the physics by `seconds` (rounded to whole steps)."""
        self.step(max(0, round(seconds / self.config.timestep_s)))

    def close(self) -> None:
        """Disconnect the physics client."""
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def move_hand(self, T_world_target: np.ndarray, abort_on_contact: bool = False) -> bool:
        """Drive the hand in a straight line to a target pose; False if it touched something on the way."""
        c = self.config
        T_start = self.gripper.pose()
        distance = float(np.linalg.norm(T_world_target[:3, 3] - T_start[:3, 3]))
        n_waypoints = max(1, math.ceil(distance / c.waypoint_step_m))
        steps_per_waypoint = max(1, round(distance / n_waypoints / c.approach_speed_m_s / c.timestep_s))
        T = T_world_target.copy()
        for k in range(1, n_waypoints + 1):
            T[:3, 3] = T_start[:3, 3] + (T_world_target[:3, 3] - T_start[:3, 3]) * k / n_waypoints
            self.gripper.track(T)
            self.step(steps_per_waypoint)
            if abort_on_contact and self.gripper.contact_force() > c.contact_force_n:
                return False
        return True

    def execute_grasp(
        self, grasp: TopDownGrasp | SixDofGrasp | np.ndarray, width_m: float | None = None
    ) -> GraspOutcome:
        """Try one grasp: pre-grasp, approach along the grasp frame's +z, close, lift along world +z.

        Args:
            grasp: a `TopDownGrasp` or `SixDofGrasp` (its pose and width are used) or a (4, 4) `T_world_grasp` whose
                x is the closing axis and +z the approach; the origin is midway between the finger pads.
            width_m: the object width between the contacts, metres; required with a matrix, overrides
                a `TopDownGrasp`'s width. The jaws open to width + 2 × `open_margin_m` of the
                gripper geometry (at most its stroke), as the labelling gripper does.

        Returns:
            the outcome. On success the held object is removed; otherwise every object stays where
            physics left it. Either way the hand goes back to its park pose and the objects settle.
        """
        if isinstance(grasp, TopDownGrasp):
            T_world_grasp = _check_pose(grasp.T_world_grasp())
            width_m = grasp.width if width_m is None else width_m
        elif isinstance(grasp, SixDofGrasp):
            T_world_grasp = _check_pose(grasp.T_world_grasp)
            width_m = grasp.width if width_m is None else width_m
        else:
            T_world_grasp = _check_pose(grasp)
            if width_m is None:
                raise InputError("execute_grasp: a grasp pose needs its width_m")
        if not (math.isfinite(width_m) and width_m >= 0):
            raise InputError(f"grasp width must be a finite number >= 0, got {width_m}")
        c, max_width = self.config, self.gripper.max_width_m
        start = self.steps
        opening = float(self.gripper.geometry.opening(width_m))
        T_world_pregrasp = T_world_grasp.copy()
        T_world_pregrasp[:3, 3] -= c.pregrasp_distance_m * T_world_grasp[:3, 2]
        self.gripper.teleport(T_world_pregrasp, opening)
        others = [self.table] + [b.uid for b in self.bodies.values()]
        held, closed, reason, collision = None, None, "success", (None, None)
        if self.gripper.penetrates(others):
            reason, collision = "pregrasp_collision", self._highest_contact()
        elif not self.move_hand(T_world_grasp, abort_on_contact=True):
            reason, collision = "approach_collision", self._highest_contact()
        else:
            heights = {object_id: b.centre_world()[2] for object_id, b in self.bodies.items()}
            self.gripper.close()
            self.step_for(c.close_s)
            closed = self.gripper.opening()
            between = self._between_fingers()
            if between is None:
                reason = "nothing_between_fingers"
            else:
                T_world_lift = self.gripper.pose()
                T_world_lift[2, 3] += c.lift_height_m
                self.move_hand(T_world_lift, abort_on_contact=False)
                self.step_for(c.hold_s)
                held = self._between_fingers()
                rose = held is not None and (
                    self.bodies[held].centre_world()[2] - heights[held] >= c.success_lift_fraction * c.lift_height_m
                )
                if not rose:
                    reason, held = "not_lifted", between
        success = reason == "success"
        if success:
            self.remove(held)
        self.gripper.command_opening(max_width)
        self.step_for(c.close_s if not success and closed is not None else 0.0)
        self.gripper.teleport(self._T_world_park, max_width)
        self.step_for(c.settle_s)
        outcome = GraspOutcome(success, reason, held, closed, (self.steps - start) * c.timestep_s, *collision)
        log.debug("grasp at %s: %s", np.round(T_world_grasp[:3, 3], 4).tolist(), outcome)
        return outcome

    def _highest_contact(self) -> tuple[str | None, float | None]:
        """What the hand touches or overlaps now, highest first: ("table" or "object N", its height), metres."""
        names = {self.table: "table"} | {b.uid: f"object {object_id}" for object_id, b in self.bodies.items()}
        points = [
            (point[6][2], names[uid])  # the point on the other body
            for uid in names
            for point in self.client.getClosestPoints(self.gripper.uid, uid, distance=0.0)
        ]
        if not points:
            return None, None
        z, name = max(points)
        return name, round(float(z), 4)

    def _between_fingers(self) -> int | None:
        """The scene id of an object both fingers touch, if any (the lowest id if several)."""
        neg, pos = self.gripper.finger_contacts()
        common = [object_id for object_id, body in self.bodies.items() if body.uid in neg and body.uid in pos]
        return min(common) if common else None
