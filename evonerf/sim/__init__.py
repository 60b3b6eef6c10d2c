"""The pybullet simulator: glassware on a table and a floating parallel-jaw gripper that grasps it."""

from evonerf.sim.body import Body
from evonerf.sim.config import SimConfig, SimGripperConfig
from evonerf.sim.decomposition import convex_decomposition, default_cache_dir, mass_properties
from evonerf.sim.gripper import Gripper
from evonerf.sim.world import GraspOutcome, World

__all__ = [
    "SimConfig",
    "SimGripperConfig",
    "World",
    "Body",
    "Gripper",
    "GraspOutcome",
    "convex_decomposition",
    "default_cache_dir",
    "mass_properties",
]
