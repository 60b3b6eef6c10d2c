"""The pybullet simulator: glassware on a table and a floating parallel-jaw gripper that grasps it.

`World` and `GraspOutcome` load on first use: pybullet announces itself on stderr when imported,
and the root config (which lists `SimConfig`) is imported by every command.
"""

import importlib

from evonerf.sim.config import SimConfig, SimGripperConfig

__all__ = [
    "SimConfig",
    "SimGripperConfig",
    "World",
    "GraspOutcome",
    "Body",
    "Gripper",
    "convex_decomposition",
    "default_cache_dir",
    "mass_properties",
]

_LAZY = {
    "World": "evonerf.sim.world",
    "GraspOutcome": "evonerf.sim.world",
    "Body": "evonerf.sim.body",
    "Gripper": "evonerf.sim.gripper",
    "convex_decomposition": "evonerf.sim.decomposition",
    "default_cache_dir": "evonerf.sim.decomposition",
    "mass_properties": "evonerf.sim.decomposition",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'evonerf.sim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
