"""A floating parallel-jaw gripper in pybullet: a generated URDF, moved by a fixed constraint.

The hand's base frame is the grasp frame of `datasets.gripper` (x along the closing axis, z along
the approach, origin midway between the finger pads); the fingers are prismatic joints along ∓x.
Closing is speed-limited until both fingers touch, then each finger squeezes with exactly
`finger_force_n` (an applied joint force): a velocity motor's force is capped by the solver, not by
its limit, and stalls at a quarter of 20 N. The hand follows targets through a JOINT_FIXED
constraint with a force limit (VGN's btsim), so it pushes objects but yields to hard obstacles.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from configs import ConfigError, atomic_write
from datasets.gripper import Gripper as HandGeometry
from datasets.gripper import GripperConfig
from evonerf.sim.body import matrix_to_pose, pose_to_matrix
from evonerf.sim.config import SimGripperConfig

__all__ = ["gripper_urdf", "write_gripper_urdf", "Gripper"]

_FINGERS = (0, 1)
"""joint (= link) indices of the −x and +x fingers"""


def _box_inertia(mass: float, size: np.ndarray) -> str:
    a, b, c = np.square(size)
    ixx, iyy, izz = mass / 12 * (b + c), mass / 12 * (a + c), mass / 12 * (a + b)
    return f'<inertia ixx="{ixx:.9g}" iyy="{iyy:.9g}" izz="{izz:.9g}" ixy="0" ixz="0" iyz="0"/>'


def _link(name: str, mass: float, size: np.ndarray, centre: np.ndarray) -> str:
    box = (
        f'<origin xyz="{centre[0]:.9g} {centre[1]:.9g} {centre[2]:.9g}"/><geometry><box size="{size[0]:.9g} '
        f'{size[1]:.9g} {size[2]:.9g}"/></geometry>'
    )
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="{mass:.9g}"/>{_box_inertia(mass, size)}'
        f"</inertial><visual>{box}</visual><collision>{box}</collision></link>"
    )


def gripper_urdf(geometry: GripperConfig, dynamics: SimGripperConfig) -> str:
    """URDF text of the hand: the palm and finger boxes of `datasets.gripper`, fingers on prismatic joints.

    Each finger joint's position is half the jaw opening; at 0 the fingers' inner faces meet at x = 0.
    """
    extents, centres = HandGeometry(geometry).boxes(0.0)  # (3, 3) each: palm, finger -x, finger +x
    d = dynamics
    for name in ("palm_mass_kg", "finger_mass_kg", "finger_force_n", "finger_speed_m_s", "hand_force_n"):
        if not getattr(d, name) > 0:
            raise ConfigError(f"sim.gripper.{name} must be positive, got {getattr(d, name)}")
    parts = [_link("palm", d.palm_mass_kg, extents[0], centres[0])]
    for name, sign, size, centre in (
        ("finger_neg", -1.0, extents[1], centres[1]),
        ("finger_pos", 1.0, extents[2], centres[2]),
    ):
        parts.append(_link(name, d.finger_mass_kg, size, centre))
        parts.append(
            f'<joint name="{name}_joint" type="prismatic"><parent link="palm"/><child link="{name}"/>'
            f'<origin xyz="0 0 0"/><axis xyz="{sign:g} 0 0"/><limit lower="0" upper="{geometry.max_width_m / 2:.9g}" '
            f'effort="{d.finger_force_n:.9g}" velocity="{d.finger_speed_m_s:.9g}"/></joint>'
        )
    return '<?xml version="1.0"?>\n<robot name="parallel_jaw">' + "".join(parts) + "</robot>\n"


def write_gripper_urdf(geometry: GripperConfig, dynamics: SimGripperConfig, folder: Path) -> Path:
    """Write the hand's URDF into `folder` (named by its content's hash) and return its path."""
    text = gripper_urdf(geometry, dynamics)
    path = Path(folder) / f"gripper_{hashlib.sha256(text.encode()).hexdigest()[:16]}.urdf"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, text)
    return path


class Gripper:
    """The hand in one pybullet client: teleport, track a target pose, command the jaw opening."""

    def __init__(
        self, client, geometry: GripperConfig, dynamics: SimGripperConfig, urdf_path: Path, T_world_park: np.ndarray
    ):
        self.client = client
        self.geometry = HandGeometry(geometry)
        self.config = config = dynamics
        self.max_width_m = geometry.max_width_m
        position, quaternion = matrix_to_pose(T_world_park)
        self.uid = client.loadURDF(str(urdf_path), position, quaternion, useFixedBase=False)
        for link in (-1, *_FINGERS):
            client.changeDynamics(
                self.uid,
                link,
                lateralFriction=config.finger_friction,
                spinningFriction=config.finger_spinning_friction_m,
            )
        self.squeezing = False
        """True once both closing fingers touch something: each then pushes with `finger_force_n`"""
        self._closing = False
        self.constraint = client.createConstraint(
            self.uid, -1, -1, -1, client.JOINT_FIXED, [0, 0, 0], [0, 0, 0], position, childFrameOrientation=quaternion
        )
        self.track(T_world_park)
        self.teleport(T_world_park, self.max_width_m)

    def pose(self) -> np.ndarray:
        """(4, 4) `T_world_grasp` of the hand now (its base frame is the grasp frame)."""
        return pose_to_matrix(*self.client.getBasePositionAndOrientation(self.uid))

    def teleport(self, T_world_grasp: np.ndarray, opening_m: float) -> None:
        """Put the hand at a pose with the jaws `opening_m` apart, at rest, and hold it there."""
        position, quaternion = matrix_to_pose(T_world_grasp)
        self.client.resetBasePositionAndOrientation(self.uid, position, quaternion)
        self.client.resetBaseVelocity(self.uid, [0, 0, 0], [0, 0, 0])
        half = float(np.clip(opening_m, 0.0, self.max_width_m)) / 2
        for joint in _FINGERS:
            self.client.resetJointState(self.uid, joint, half, 0.0)
        self.track(T_world_grasp)
        self.command_opening(opening_m)

    def track(self, T_world_grasp: np.ndarray) -> None:
        """Make the constraint pull the hand toward `T_world_grasp` (takes effect as the world steps)."""
        position, quaternion = matrix_to_pose(T_world_grasp)
        self.client.changeConstraint(
            self.constraint,
            jointChildPivot=position,
            jointChildFrameOrientation=quaternion,
            maxForce=self.config.hand_force_n,
        )

    def command_opening(self, opening_m: float) -> None:
        """Drive both fingers toward a jaw opening, each with the force and speed limits."""
        half = float(np.clip(opening_m, 0.0, self.max_width_m)) / 2
        self._closing = self.squeezing = False
        for joint in _FINGERS:
            self.client.setJointMotorControl2(
                self.uid,
                joint,
                self.client.POSITION_CONTROL,
                targetPosition=half,
                force=self.config.finger_force_n,
                maxVelocity=self.config.finger_speed_m_s,
            )

    def close(self) -> None:
        """Close the jaws: at most `finger_speed_m_s` until both fingers touch, then squeeze (`before_step`)."""
        self.command_opening(0.0)
        self._closing = True

    def before_step(self) -> None:
        """Called before every physics step: switches a closing hand to squeezing, and applies the squeeze.

        pybullet clears applied joint forces after each step, so the squeeze is applied anew every step.
        """
        if self._closing and not self.squeezing and all(self.finger_contacts()):
            self.squeezing = True
            for joint in _FINGERS:  # release the velocity motor; the applied force alone drives the finger
                self.client.setJointMotorControl2(self.uid, joint, self.client.VELOCITY_CONTROL, force=0.0)
        if self.squeezing:
            for joint in _FINGERS:
                self.client.setJointMotorControl2(
                    self.uid, joint, self.client.TORQUE_CONTROL, force=-self.config.finger_force_n
                )

    def finger_normal_forces(self, body_uid: int) -> tuple[float, float]:
        """Total normal force each finger (−x, +x) exerts on one body now, newtons."""
        return tuple(
            float(sum(p[9] for p in self.client.getContactPoints(bodyA=self.uid, bodyB=body_uid, linkIndexA=joint)))
            for joint in _FINGERS
        )

    def opening(self) -> float:
        """Distance between the fingers' inner faces now, metres."""
        return float(sum(self.client.getJointState(self.uid, joint)[0] for joint in _FINGERS))

    def contact_force(self) -> float:
        """Total normal force of every contact on the hand, newtons."""
        return float(sum(point[9] for point in self.client.getContactPoints(bodyA=self.uid)))

    def finger_contacts(self) -> list[set[int]]:
        """For each finger, the set of body ids it touches."""
        return [
            {point[2] for point in self.client.getContactPoints(bodyA=self.uid, linkIndexA=joint)} for joint in _FINGERS
        ]

    def penetrates(self, body_uids: list[int]) -> bool:
        """Whether the hand overlaps any of these bodies (signed distance below zero), without stepping."""
        return any(
            point[8] < 0 for uid in body_uids for point in self.client.getClosestPoints(self.uid, uid, distance=0.0)
        )
