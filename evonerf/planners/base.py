"""The one protocol every grasp planner implements: a heightmap in, top-down grasps out, best first."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from radnet.heightmap import HeightmapSpec, TopDownGrasp

__all__ = ["Planner"]


@runtime_checkable
class Planner(Protocol):
    """Plans top-down parallel-jaw grasps on a top-down heightmap; deterministic given its inputs (and seed)."""

    def plan(self, heightmap_m: np.ndarray, spec: HeightmapSpec) -> tuple[list[TopDownGrasp], np.ndarray]:
        """The best grasps of a heightmap.

        Args:
            heightmap_m: (H, W) float32 height above the table, metres, NaN = no surface seen; `H[v, u]`,
                u along world +x, v along world −y (`radnet.heightmap`), on the grid of `spec`.
            spec: pixel ↔ world conversion of the heightmap.

        Returns:
            grasps: world-frame `TopDownGrasp`s (theta in [0, π), confidence in [0, 1]), best first; empty
                when the planner finds none.
            scores: (len(grasps),) float32, the planner's score of each grasp, sorted descending.
        """
        ...
