"""Settings of the pybullet simulator: physics, object mass and decomposition, gripper, grasp motion.

Importable without pybullet, so the root config can list the section cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["SimConfig", "SimGripperConfig"]


@dataclass
class SimGripperConfig:
    """Dynamics of the simulated parallel-jaw gripper.

    Its geometry is not here: the hand is built from `grasps.gripper` (`datasets.gripper.GripperConfig`),
    the gripper the grasp labels were made for, so the simulated and the labelling hand cannot drift apart.
    """

    palm_mass_kg: float = 0.25
    """mass of the palm, kg — 0.25 kg, our estimate of the YuMi smart gripper body"""
    finger_mass_kg: float = 0.02
    """mass of each finger, kg — 20 g, our estimate"""
    finger_force_n: float = 20.0
    """squeeze of each finger once both touch the object (an applied joint force; the closing before it is
    speed-limited), newtons — 20 N, the YuMi smart gripper's grip force"""
    finger_speed_m_s: float = 0.025
    """largest finger speed, m/s — 25 mm/s, the YuMi smart gripper's maximum speed"""
    finger_friction: float = 1.0
    """lateral friction of the finger pads; bullet multiplies the two bodies' values — 1.0, so finger-object μ is
    the object's"""
    finger_spinning_friction_m: float = 0.0033
    """torsional friction of the pads about the contact normal, metres; bullet multiplies it by the object's μ —
    2/3 × 5 mm, so the torque limit is the labels' soft-finger 2/3 μ r f_n (grasps.soft_contact_radius_m); without
    it a box gripped above its centre swings out of the jaws (8 of 30 centre grasps failed, 0 of 30 with it)"""
    hand_force_n: float = 300.0
    """largest force of the constraint that moves the hand kinematically, newtons — 300 N, VGN's btsim"""


@dataclass
class SimConfig:
    """The pybullet simulator used for grasp execution and decluttering."""

    timestep_s: float = 1.0 / 240.0
    """physics step, seconds — 1/240 s, pybullet's default and VGN's"""
    solver_iterations: int = 50
    """constraint solver iterations per step — 50, pybullet's default"""
    gravity_m_s2: float = 9.81
    """gravitational acceleration, m/s² — standard gravity"""
    density_kg_m3: float = 2500.0
    """object density for mass and inertia (volume × density), kg/m³ — 2500, soda-lime glass"""
    object_friction: float = 0.5
    """lateral friction of objects (glass) — 0.5, the μ of the grasp labels (Dex-Net 2.0)"""
    table_friction: float = 1.0
    """lateral friction of the table; object-table μ is this × object_friction — 1.0, our choice"""
    vhacd_resolution: int = 10000
    """voxels of V-HACD's voxelisation — 10 000, V-HACD's smallest (default 100 000 gave the same 12 parts on a
    tumbler; 1 000 000 gave 17 parts but took 19 s instead of 1.5 s)"""
    vhacd_concavity: float = 0.0025
    """largest concavity V-HACD leaves in a part, metres — 0.0025, V-HACD's default"""
    vhacd_max_vertices: int = 64
    """most vertices of one convex part — 64, V-HACD's default"""
    shrinkwrap_spacing_m: float = 0.002
    """V-HACD parts are re-hulled onto mesh surface points this far apart (0 = off), metres — 2 mm, our choice:
    removes V-HACD's voxel bloat (a tumbler's hull 0.7 mm below its base and 2 mm outside its wall) for +0.7 s"""
    collision_margin_m: float = 1e-4
    """bullet collision margin of object shapes, metres — 0.1 mm, our choice (bullet's default ~1 mm floats objects
    1 mm above the table)"""
    cache_dir: str = ""
    """folder of cached convex decompositions; empty = $XDG_CACHE_HOME/evonerf/vhacd (~/.cache/evonerf/vhacd)"""
    settle_s: float = 0.5
    """simulated time objects settle after loading and after each grasp, seconds — our choice"""
    pregrasp_distance_m: float = 0.1
    """the pre-grasp pose is this far back along the approach, metres — 0.1 m, the approach the labels check"""
    approach_speed_m_s: float = 0.1
    """speed of the hand on the approach and the lift, m/s — 0.1 m/s, VGN's btsim"""
    waypoint_step_m: float = 0.002
    """distance between the waypoints of a straight hand motion, metres — 2 mm, VGN's btsim"""
    contact_force_n: float = 5.0
    """total normal force on the hand during the approach that counts as a collision, newtons — 5 N, VGN's btsim"""
    close_s: float = 1.0
    """simulated time given to the fingers to close, seconds — 1 s, covers the 50 mm stroke at 25 mm/s × 2"""
    lift_height_m: float = 0.1
    """the hand lifts this far along world +z after closing, metres — 10 cm (issue 8)"""
    hold_s: float = 0.25
    """simulated time the lifted object is held before the success check, seconds — our choice"""
    success_lift_fraction: float = 0.5
    """an object counts as lifted when it rose at least this fraction of lift_height_m — our choice"""
    gripper: SimGripperConfig = field(default_factory=SimGripperConfig)
