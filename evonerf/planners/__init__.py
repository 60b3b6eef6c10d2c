"""Grasp planners behind one protocol: Rad-Net and an analytic antipodal baseline on top-down heightmaps.

`Planner` is the protocol (`plan(heightmap_m, spec) -> grasps, scores`); `RadNetPlanner` wraps Rad-Net's
inference, `AnalyticPlanner` plans from heightmap geometry alone (Dex-Net 2.0's analytic baseline in spirit,
not its learned GQ-CNN). `SixDofPlanner` plans 6-DoF grasps on a point cloud instead (`plan(cloud)`).
Names load on first use, so the config sections import without torch.
"""

from __future__ import annotations

import configs

_SOURCES = {
    "Planner": "evonerf.planners.base",
    "AnalyticPlanner": "evonerf.planners.analytic",
    "RadNetPlanner": "evonerf.planners.learned",
    "LabelPlanner": "evonerf.planners.label",
    "SixDofPlanner": "evonerf.planners.sixdof",
    "AnalyticConfig": "evonerf.planners.config",
    "PlannerConfig": "evonerf.planners.config",
}

__all__ = list(_SOURCES)


__getattr__, __dir__ = configs.lazy_exports(__name__, _SOURCES, globals())
