"""Augmentations of Evo-NeRF C.3 with their labels moved along (affine warps), and NeRF-like depth artifacts.

A warp maps pixel coordinates p = (u, v) of the input to p' = M (p − c) + c + t, c the image centre, with
M = s · [[1, tan a], [0, 1]] (scale s, shear a along u). Grasp centres move with p, grasp angles with M
applied to the closing direction in pixel axes (u, v) = (cos θ, −sin θ), widths with its stretch.

`nerf_artifacts` makes a ground-truth heightmap look like one rendered from a NeRF at transmittance 0.9:
haze a few centimetres above the table, holes where glass was not seen, and thin rims lost. Labels stay:
the object is still where it was.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

__all__ = ["random_affine", "warp_heightmap", "warp_grasps", "nerf_artifacts"]


def random_affine(
    rng: np.random.Generator, size_px: int, shift_frac: float, shear_deg: float, scale_min: float, scale_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """A random warp: (2, 2) M and (2,) t in pixels, translation ±shift_frac·size, shear ±shear_deg."""
    scale = rng.uniform(scale_min, scale_max)
    shear = math.radians(rng.uniform(-shear_deg, shear_deg))
    M = scale * np.array([[1.0, math.tan(shear)], [0.0, 1.0]])
    t = rng.uniform(-shift_frac, shift_frac, size=2) * size_px
    return M, t


def warp_heightmap(heightmap: np.ndarray, M: np.ndarray, t: np.ndarray, order: int = 1) -> np.ndarray:
    """(H, W) image warped by (M, t); outside the input becomes 0 (table). `order` 1 bilinear, 0 nearest."""
    H, W = heightmap.shape
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    Minv = np.linalg.inv(M)
    # scipy maps output index (v, u) to input index: (v, u)_in = A (v, u)_out + offset
    P = np.array([[0.0, 1.0], [1.0, 0.0]])
    A = P @ Minv @ P
    offset = P @ (c - Minv @ (c + t))
    return ndimage.affine_transform(heightmap, A, offset=offset, order=order, mode="constant", cval=0.0)


def warp_grasps(
    grasps: np.ndarray, M: np.ndarray, t: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Grasps (K, 5) moved by the warp, and a (K,) bool of those that stay inside `shape` (H, W)."""
    H, W = shape
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    out = grasps.astype(np.float64).copy()
    uv = (grasps[:, :2] - c) @ M.T + c + t
    d = np.stack([np.cos(grasps[:, 2]), -np.sin(grasps[:, 2])], axis=1) @ M.T
    out[:, :2] = uv
    out[:, 2] = np.mod(np.arctan2(-d[:, 1], d[:, 0]), math.pi)
    out[:, 4] = grasps[:, 4] * np.linalg.norm(d, axis=1)
    inside = (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < H - 0.5)
    return out.astype(np.float32), inside


def _blobs(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float, fraction: float) -> np.ndarray:
    """(H, W) bool: smooth random blobs covering about `fraction` of the image."""
    field = ndimage.gaussian_filter(rng.standard_normal(shape), sigma_px)
    return field > np.quantile(field, 1.0 - fraction) if fraction > 0 else np.zeros(shape, dtype=bool)


def nerf_artifacts(
    heightmap_m: np.ndarray, rng: np.random.Generator, fog_max_m: float, hole_fraction: float, rim_loss_prob: float
) -> np.ndarray:
    """A copy of an (H, W) heightmap (NaN = no surface) with NeRF-like artifacts drawn from `rng`.

    Args:
        fog_max_m: haze blobs (up to a tenth of the image) rise at most this far above the table.
        hole_fraction: at most this share of object pixels loses its surface (NaN), in blobs.
        rim_loss_prob: chance that structures thinner than 2 px (glass rims) sink to what is around them.
    """
    h = np.array(heightmap_m, dtype=np.float32)
    shape = h.shape
    objects = np.nan_to_num(h, nan=0.0) > 0.005
    fog = _blobs(rng, shape, rng.uniform(2.0, 6.0), rng.uniform(0.0, 0.1))
    haze = ndimage.gaussian_filter(fog.astype(np.float32), 2.0) * rng.uniform(0.0, fog_max_m)
    h = np.fmax(h, np.where(haze > 0.002, haze, np.nan)).astype(np.float32)
    if rng.random() < rim_loss_prob:
        filled = np.nan_to_num(h, nan=0.0)
        opened = ndimage.grey_opening(filled, size=(3, 3))
        thin = filled - opened > 0.01
        h[thin] = opened[thin]
    holes = _blobs(rng, shape, rng.uniform(1.0, 3.0), rng.uniform(0.0, hole_fraction) * objects.mean()) & objects
    h[holes] = np.nan
    return h
