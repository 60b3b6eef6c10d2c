"""Grasp labels as training targets and as the lookup table of the validation metrics.

Location target: per pixel, the best quality among labels whose centre rounds to it; −1 = unlabelled.
Rotation target: per labelled pixel, the best quality among its labels in each angle bin; −1 = unlabelled.
Geometry target: per labelled pixel and bin, the pad height and width of its best label there, if that holds.
Match map: per pixel and bin, the best quality among labels within `radius_px` in that bin, 0 if none —
the ground-truth quality given to a predicted grasp (unlabelled grasps count as failures).
"""

from __future__ import annotations

import numpy as np

from radnet.groups import angle_to_bin

__all__ = ["location_target", "rotation_targets", "geometry_targets", "match_map"]


def _pixels(grasps: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = np.rint(grasps[:, 0]).astype(np.int64)
    v = np.rint(grasps[:, 1]).astype(np.int64)
    ok = (u >= 0) & (u < shape[1]) & (v >= 0) & (v < shape[0])
    return u, v, ok


def location_target(grasps: np.ndarray, quality: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) float32: best label quality at each pixel, −1 where no label falls."""
    target = np.full(shape, -1.0, dtype=np.float32)
    u, v, ok = _pixels(grasps, shape)
    np.maximum.at(target, (v[ok], u[ok]), quality[ok].astype(np.float32))
    return target


def rotation_targets(
    grasps: np.ndarray, quality: np.ndarray, shape: tuple[int, int], bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """Labelled pixels (M, 2) int64 rows (v, u) and their per-bin targets (M, bins) float32, −1 = no label."""
    u, v, ok = _pixels(grasps, shape)
    u, v, k, q = u[ok], v[ok], angle_to_bin(grasps[ok, 2], bins), quality[ok].astype(np.float32)
    flat = v * shape[1] + u
    pixels, inverse = np.unique(flat, return_inverse=True)
    targets = np.full((len(pixels), bins), -1.0, dtype=np.float32)
    np.maximum.at(targets, (inverse, k), q)
    return np.stack([pixels // shape[1], pixels % shape[1]], axis=1).astype(np.int64), targets


def geometry_targets(
    grasps: np.ndarray, quality: np.ndarray, shape: tuple[int, int], bins: int, min_quality: float
) -> np.ndarray:
    """(M, 2, bins) float32 pad height and width (metres) of the best label in each bin of each labelled pixel, in
    the order of `rotation_targets`' pixels; NaN where no label there reaches `min_quality` (a grasp that does not
    hold teaches no height)."""
    u, v, ok = _pixels(grasps, shape)
    u, v, k, q = u[ok], v[ok], angle_to_bin(grasps[ok, 2], bins), quality[ok].astype(np.float32)
    _, inverse = np.unique(v * shape[1] + u, return_inverse=True)
    targets = np.full((int(inverse.max(initial=-1)) + 1, 2, bins), np.nan, dtype=np.float32)
    cell = inverse * bins + k
    # by cell, then quality, then depth: each cell's best label comes last, the deepest among equals (LabelPlanner's)
    order = np.lexsort((-grasps[ok, 3], q, cell))
    best = order[np.r_[cell[order][1:] != cell[order][:-1], True]] if len(order) else order
    best = best[q[best] >= min_quality]
    targets[inverse[best], 0, k[best]] = grasps[ok][best, 3]
    targets[inverse[best], 1, k[best]] = grasps[ok][best, 4]
    return targets


def match_map(grasps: np.ndarray, quality: np.ndarray, shape: tuple[int, int], bins: int, radius_px: int) -> np.ndarray:
    """(H, W, bins) float32: best label quality within `radius_px` in each bin, 0 where none."""
    table = np.zeros((*shape, bins), dtype=np.float32)
    if len(grasps) == 0:
        return table
    u, v, _ = _pixels(grasps, shape)
    k = angle_to_bin(grasps[:, 2], bins)
    dv, du = np.mgrid[-radius_px : radius_px + 1, -radius_px : radius_px + 1]
    disk = dv**2 + du**2 <= radius_px**2
    dv, du = dv[disk], du[disk]
    vv = (v[:, None] + dv[None]).ravel()
    uu = (u[:, None] + du[None]).ravel()
    kk = np.repeat(k, len(dv))
    qq = np.repeat(quality.astype(np.float32), len(dv))
    ok = (uu >= 0) & (uu < shape[1]) & (vv >= 0) & (vv < shape[0])
    np.maximum.at(table, (vv[ok], uu[ok], kk[ok]), qq[ok])
    return table
