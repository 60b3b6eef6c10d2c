"""The `sixdof` config section: candidate sampling on a cloud, the scoring network, and planning."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SixDofConfig"]


@dataclass
class SixDofConfig:
    """RGBGrasp's mode: 6-DoF parallel-jaw grasps detected on a fused point cloud (GPD-style candidates)."""

    n_seed_points: int = 400
    """cloud points a candidate set starts from, drawn uniformly among those above the table — 400, our choice
    (GPD samples a few hundred per scene)"""
    n_orientations: int = 4
    """approach directions tried per seed point, spread over the half turn about its closing axis that starts at
    the most downward one, each jittered within its share — 4, our choice"""
    depths_m: tuple[float, ...] = (0.0, 0.01, 0.02)
    """how far past the seed point, along the approach, the pad centre is placed, metres — our choice (GPD
    pushes the hand forward in steps until it collides)"""
    max_tilt_rad: float = 1.4
    """approaches at most this far from straight down, radians — 80°, our choice: the whole upper hemisphere
    but the grazing directions a wrist camera arm cannot reach over the table"""
    axis_noise_rad: float = 0.1
    """the closing axis is the seed point's normal turned by up to this at random, radians — our choice (a normal
    from 12 neighbours of a curved glass is off by a few degrees)"""
    min_seed_height_m: float = 0.005
    """seed points lower than this above the table are the table, not an object, metres — our choice"""
    material_gap_m: float = 0.006
    """points along the closing axis closer than this belong to one run of material the jaws close on, metres —
    our choice (two voxels)"""
    context_radius_m: float = 0.06
    """the network sees the cloud within this of the grasp centre, in the grasp frame, metres — our choice (the
    open hand's half span plus the finger length)"""
    n_context_points: int = 128
    """points per candidate the network reads (drawn with replacement where fewer) — 128, our choice (PointNetGPD
    uses 500–1000 on a GPU); a dataset may store more, training draws this many of them afresh every time"""
    hidden: tuple[int, ...] = (32, 64, 128)
    """widths of the shared per-point layers before the max-pool — our choice (PointNet's 64-128-1024; at
    64-128-256 and 256 points a 2-core step trains 10× slower: 297 against 3022 candidates/s, `python -m
    bench.sixdof`)"""
    head: int = 64
    """width of the scoring layer after the max-pool — our choice"""
    min_confidence: float = 0.5
    """grasps scored lower are not planned — our choice (the success threshold of the labels)"""
    nms_radius_m: float = 0.02
    """two planned grasps have centres at least this far apart — a jaw's width, as the top-down planners"""
    k: int = 5
    """grasps returned per plan — as `planner.k`"""
    checkpoint: str = ""
    """6-DoF detector checkpoint the `sixdof*` methods plan with; empty: the shipped one"""
    epochs: int = 30
    """training epochs of `evonerf train --model sixdof` — our choice (the loss flattens by then on 2 cores)"""
    epoch_candidates: int = 65536
    """training candidates drawn (without replacement within an epoch) per epoch; all of them if fewer — our
    choice: a checkpoint and a validation every few minutes on 2 cores"""
    batch_size: int = 256
    """candidates per training step — our choice"""
    lr: float = 1e-3
    """Adam learning rate — 1e-3, PointNet's"""
    weight_decay: float = 1e-5
    """Adam weight decay — our choice, Rad-Net's (Evo-NeRF C.3)"""
