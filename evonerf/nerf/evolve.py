"""What changes between grasps: the box a removed object leaves, and where new frames disagree with the NeRF.

The decluttering loop calls `removal_box` after a grasp and `NeRFTrainer.reset_region` on it; after the
new frames arrive, `detect_changes` finds what else moved (a knocked-over neighbour) by comparing
each new frame with the NeRF's render of it, and each box it returns is reset the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from configs import InputError
from evonerf.camera import Camera
from evonerf.nerf.config import EvolveConfig

__all__ = ["removal_box", "detect_changes", "Changes", "changed_pixels"]

CHANGE_LEVEL_STEP_M = 0.01
"""Vertical spacing of the points tested for change, metres: finer than the objects' smallest features."""


def removal_box(
    footprint_xy: np.ndarray, config: EvolveConfig, table_z_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The world box (box_min, box_max), each (3,), over a footprint that changed, up to `reset_height_m`.

    Args:
        footprint_xy: (P, 2) world x, y of what changed: a removed object's footprint (its mesh vertices, or
            the corners of its outline) and whatever else the robot knows it disturbed (the open jaws), metres.
        config: the `evolve` section (margin, height, depth below the table).
        table_z_m: world z of the table top.
    """
    points = np.asarray(footprint_xy, dtype=np.float64).reshape(-1, 2)
    if points.shape[0] == 0 or not np.isfinite(points).all():
        raise InputError("removal_box: need at least one finite footprint point or a grasp")
    lo = points.min(0) - config.reset_margin_m
    hi = points.max(0) + config.reset_margin_m
    box_min = np.array([lo[0], lo[1], table_z_m - config.reset_below_m])
    box_max = np.array([hi[0], hi[1], table_z_m + config.reset_height_m])
    return box_min, box_max


def changed_pixels(rendered_rgb: np.ndarray, image: np.ndarray, config: EvolveConfig) -> np.ndarray:
    """(H, W) bool: mean absolute RGB difference above `change_threshold`, blobs under `change_min_pixels` dropped."""
    diff = np.abs(np.asarray(rendered_rgb, np.float32) - np.asarray(image, np.float32)[..., :3]).mean(-1)
    mask = (diff > config.change_threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    keep = np.zeros(n, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= config.change_min_pixels
    return keep[labels]


@dataclass
class Changes:
    """Where the new frames disagree with the NeRF."""

    boxes: list[tuple[np.ndarray, np.ndarray]]
    """world boxes (box_min, box_max) to pass to `NeRFTrainer.reset_region`"""
    changed_xy: np.ndarray
    """(H, W) bool on the heightmap grid: table cells over which something changed"""
    pixel_masks: list[np.ndarray]
    """per new view, (h, w) bool pixels that disagree with the render"""


def detect_changes(
    trainer,
    images: list[np.ndarray],
    cameras: list[Camera],
    grid_xy: tuple[np.ndarray, np.ndarray],
    config: EvolveConfig,
    table_z_m: float = 0.0,
) -> Changes:
    """Compare new frames with the current NeRF's renders and box the regions where they disagree.

    A pixel disagrees when its colour differs from the render by more than `change_threshold`. A point
    of the workspace (heightmap pixel centres, at 1 cm levels from the table to `reset_height_m`) has
    changed when at least `change_min_views` of the views that see it, and at least half of them,
    disagree at its projection: a visual hull of the change, so the table seen through a changed region
    from one side only is not flagged. Columns with a changed point form the changed table cells; each
    connected group becomes one box with `removal_box`'s margin and height.

    Args:
        trainer: a `NeRFTrainer` (only `render` is used).
        images: new (h, w, 3) frames in [0, 1]; cameras: their cameras.
        grid_xy: world x and y, each (H, W), of the centres of the table cells the changes are gathered on.
    """
    if len(images) != len(cameras) or not images:
        raise InputError(f"detect_changes: need as many cameras as images, got {len(cameras)} and {len(images)}")
    x, y = (np.asarray(a, dtype=np.float64) for a in grid_xy)
    levels = np.arange(CHANGE_LEVEL_STEP_M / 2, config.reset_height_m, CHANGE_LEVEL_STEP_M) + table_z_m
    points = np.stack(
        [np.repeat(x.ravel()[None], levels.size, 0), np.repeat(y.ravel()[None], levels.size, 0)]
        + [np.repeat(levels[:, None], x.size, 1)],
        -1,
    ).reshape(-1, 3)
    n_seen = np.zeros(points.shape[0], np.int32)
    n_flag = np.zeros(points.shape[0], np.int32)
    masks = []
    for image, camera in zip(images, cameras, strict=True):
        mask = changed_pixels(trainer.render(camera, table_z_m)["rgb"], image, config)
        masks.append(mask)
        uv, z = camera.project(points)
        u, v = np.floor(uv[:, 0]).astype(np.int64), np.floor(uv[:, 1]).astype(np.int64)
        seen = (z > 0) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
        n_seen += seen
        n_flag[seen] += mask[v[seen], u[seen]]
    changed = (n_flag >= config.change_min_views) & (2 * n_flag >= n_seen)
    changed_xy = changed.reshape(levels.size, *x.shape).any(0)
    n, labels = cv2.connectedComponents(changed_xy.astype(np.uint8), connectivity=8)
    boxes = []
    for k in range(1, n):
        sel = labels == k
        boxes.append(removal_box(np.stack([x[sel], y[sel]], -1), config, table_z_m=table_z_m))
    return Changes(boxes, changed_xy, masks)
