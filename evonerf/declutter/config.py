"""The `declutter` config section: the sequential decluttering loop's clock, early stop, reset and protocol.

Free of heavy imports so `evonerf.config` stays cheap to import.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["DeclutterConfig", "METHODS", "CAPTURES"]

METHODS = {
    "evonerf": "Rad-Net on the evolving NeRF's heightmap, kept and reset between grasps (Evo-NeRF)",
    "scratch": "Rad-Net on a NeRF trained from scratch before every grasp",
    "analytic": "an analytic top-down antipodal planner on the evolving NeRF's heightmap",
    "oracle": "Rad-Net on the ground-truth heightmap (no capture): what Rad-Net does with perfect depth",
    "label": "the best ground-truth labels, fitted like Rad-Net's grasps: the upper bound of any planner",
    "rgbd": "Rad-Net on a simulated depth sensor, which reads glass as what is behind it or nothing",
    "sixdof": "6-DoF grasps of the learned scorer on the evolving NeRF's point cloud (RGBGrasp's mode)",
    "sixdof_gt": "6-DoF grasps of the learned scorer on the ground-truth point cloud of the capture views",
    "sixdof_rgbd": "6-DoF grasps of the learned scorer on the simulated depth sensor's point cloud",
}
"""the planners the loop compares, each with what it is (see `evonerf.declutter.methods`)"""
CAPTURES = ("early", "full")
"""capture modes: stop when Rad-Net is confident (Evo-NeRF's early stop), or always the whole trajectory"""


@dataclass
class DeclutterConfig:
    """Sequential decluttering in simulation (Evo-NeRF D.2; VGN's protocol as an option)."""

    methods: tuple[str, ...] = ("evonerf", "scratch", "analytic", "oracle", "label", "rgbd")
    """methods to run, each on every scene — evonerf, scratch, analytic, oracle, label (the upper bound), rgbd"""
    captures: tuple[str, ...] = ("early", "full")
    """capture modes to run — early (stop when Rad-Net is confident) and full (the whole trajectory), Evo-NeRF
    Table 1's two columns"""
    n_scenes: int = 6
    """scenes per method — 6, Evo-NeRF Table 2"""
    n_objects: int = 4
    """objects per scene — 4, the most common count of Evo-NeRF Table 2 (4 or 5)"""
    protocol: Literal["evonerf", "vgn"] = "evonerf"
    """evonerf: as many attempts as objects (Evo-NeRF D.2); vgn: until the table is clear or `max_failures` in a
    row fail (Breyer et al. 2020, VGN)"""
    max_failures: int = 2
    """consecutive failed attempts that end a round under the vgn protocol — 2, VGN"""
    scene_type: Literal["packed", "pile"] = "packed"
    """packed: objects on stable poses, placed clear of each other (Evo-NeRF B's composition); pile: objects
    dropped at random orientations onto a small area and left where physics puts them (VGN's pile)"""
    pile_range_m: float = 0.08
    """pile objects are dropped with x and y uniform in ± this, metres — our choice (VGN drops into a 30 cm box)"""
    pile_drop_gap_m: float = 0.03
    """vertical gap between the dropped pile objects' bounding boxes, metres — our choice (no initial overlap)"""
    pile_settle_s: float = 2.0
    """simulated seconds the pile settles before the round starts — our choice (falls of ~0.3 m stop in < 1 s)"""
    frame_interval_s: float = 0.5
    """simulated seconds between two captured frames along the trajectory — our choice (52 views in 26 s)"""
    nerf_step_s: float = 0.026
    """simulated seconds one NeRF step takes; between frames the NeRF trains frame_interval_s / this steps —
    0.026 s: 1000 steps over the 52-view trajectory, what the robot trains in real time (Evo-NeRF B). The clock
    stands for a GPU in every preset; a cpu-preset step takes 0.06-0.09 s on 2 cores (`python -m bench.depth`)"""
    min_pass_steps: int = 0
    """after its last frame a pass trains the NeRF until it has taken at least this many steps, then plans — 0:
    Evo-NeRF plans when capture ends (its 1000 steps come with the 52 views); RGBGrasp trains about 1200 steps a
    scene (Liu et al. 2023, §3), which its 8-view arc's clock alone (152) does not give: configs/rgbgrasp.yaml"""
    early_stop_confidence: float = 0.7
    """capture stops once Rad-Net's best grasp on the 0.9-transmittance heightmap is at least this confident
    (calibrated: the chance its label holds) — 0.7, chosen on 300 held-out ground-truth scenes
    (`train --evaluate`'s early_stop.png, docs/radnet_early_stop.png): 95 % of the scenes that reach it hold,
    and 63 % reach it of the 66 % that have a grasp that holds at all; lower thresholds stop a few more scenes
    at 92–95 %. Far above the ≤ 0.2 % of upside-down glasses (Evo-NeRF D.3). `captures: [full]` runs record
    each check's confidence, for choosing it on NeRF depth once that is not fog"""
    early_stop_every: int = 4
    """frames between two early-stop checks (heightmap render + Rad-Net) — our choice"""
    early_stop_min_frames: int = 8
    """no early stop before this many frames of a capture pass — our choice"""
    early_stop_min_views: int = 24
    """no early stop before the heightmap stands on this many frames in all, this pass's and those an evolving NeRF
    kept from earlier ones — our choice, measured: the first 8 of the 52 views see the front of the table only, and
    a round's first pass read the footprints 2.7 / 2.1 / 0.8 cm off after 8 / 16 / 24 frames (seed 2, `evonerf
    declutter --methods evonerf --captures full`), a later pass of the evolving NeRF 1.2-1.6 cm after its 8 (seeds
    1, 2)"""
    moved_tolerance_m: float = 0.005
    """an object whose pose moved more than this (any point of its bounding box) counts as changed and is reset
    where it was and where it is, metres — our choice. The simulator's poses stand in for a real robot's
    image-based `evonerf.nerf.evolve.detect_changes`, which needs a pass's new frames before the NeRF trains on
    them (the loop trains on each frame as it arrives) and a full NeRF render of each; the reset boxes come from
    `removal_box` with the `evolve` section's margins either way"""
    retry_exclusion_m: float = 0.02
    """after a failed attempt that moved nothing, the next attempt skips planned grasps whose centre is within this of
    it (the table and so the plan are unchanged: the same grasp would fail again) — our choice (a jaw's width)"""
    pictures: bool = True
    """write a picture per grasp: heightmap, Rad-Net heatmap, chosen grasp, outcome"""
