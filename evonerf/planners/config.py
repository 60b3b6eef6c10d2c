"""Config sections of the grasp planners: how many grasps they return, Rad-Net export, the analytic baseline.

Free of torch imports so `evonerf.config` stays cheap to import.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["AnalyticConfig", "PlannerConfig"]


@dataclass
class AnalyticConfig:
    """The analytic top-down antipodal planner (`evonerf.planners.AnalyticPlanner`).

    The gripper, the friction coefficient and how a grasp is fitted to the heightmap (`grasps.fit`) come from
    the `grasps` section, so this planner plans for the same hand, by the same rule, as the labels and Rad-Net.
    """

    n_angles: int = 16
    """closing-axis angles tried at every object pixel over [0, π) — 16 (11.25°), our choice; the best
    candidates are then turned to the angle their contact normals give"""
    max_candidates: int = 20000
    """(pixel, angle) candidates evaluated per heightmap; more are subsampled by the seeded rng — our choice
    (1.3 s a 128² heightmap of 3 glasses through `radnet.hand.fit_top_down`, 2-core machine with a run beside it)"""
    n_refine: int = 64
    """best candidates re-evaluated at the angle of their contact normals — our choice"""
    clearance_scale_m: float = 0.02
    """finger clearance at which the clearance score reaches 1, metres — our choice"""
    object_min_height_m: float = 0.005
    """pixels lower than this are table: never grasp centres, metres — 0.005, as predict.object_min_height_m"""
    max_height_m: float = 0.35
    """heights above this are clipped to it (floaters), metres — 0.35, Evo-NeRF C.1"""
    normal_smoothing_px: float = 1.0
    """Gaussian blur of the heightmap before its gradient gives the contact normals, pixels — our choice"""
    com_scale_m: float = 0.05
    """grasp-centre distance from the object's centroid that halves the gravity-torque score, metres — our choice"""
    nms_radius_m: float = 0.02
    """no two returned grasps have centres closer than this, metres — our choice (4.4 px at 4.5 mm/px)"""


@dataclass
class PlannerConfig:
    """The planners behind `evonerf.planners.Planner`: Rad-Net and the analytic baseline."""

    k: int = 5
    """grasps a planner returns, best first — our choice (the loop executes the first)"""
    min_confidence: float = 0.5
    """Rad-Net's grasps below this calibrated confidence are not planned: one more likely to fail than to hold
    is not tried — 0.5, as the `label` planner plans only labels of robust quality ≥ 0.5 (grasps.min_quality);
    0 plans Rad-Net's best whatever it thinks of it"""
    export_radnet: bool = True
    """run Rad-Net through `RadNet.export()` (plain torch layers, same outputs, faster) — our choice"""
    analytic: AnalyticConfig = field(default_factory=AnalyticConfig)
