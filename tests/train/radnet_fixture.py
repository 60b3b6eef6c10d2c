"""Test tool: small Rad-Net datasets of simple shapes with grasp labels computed from geometry.

Cups are rings (wall 2 px, a low floor inside): pinching the wall radially is a grasp (quality 1), pinching
it tangentially is not (0), the floor is not graspable (0). Boxes are rotated rectangles: closing across
the short side on the centre line is a grasp (1), along the long side or off the centre line is not (0).
Every object pixel carries labels, so any predicted grasp on an object can be scored. `heightmap_nerf` is
the ground truth with 1 mm noise and 1 % of pixels NaN (nothing seen).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import yaml

__all__ = ["make_scene", "write_fixture_dataset"]


def _cup(rng, u0, v0, r_px, uu, vv, h, labels):
    height = rng.uniform(0.06, 0.10)
    du, dv = uu - u0, vv - v0
    d = np.hypot(du, dv)
    wall = (d <= r_px) & (d >= r_px - 2.0)
    floor = d < r_px - 2.0
    h[wall] = height
    h[floor] = 0.008
    phi = np.arctan2(-dv, du)  # world angle of the radial direction (v runs along −y)
    for v, u in zip(*np.nonzero(wall), strict=True):
        labels.append((u, v, phi[v, u] % math.pi, height - 0.01, 0.03, 1.0))
        labels.append((u, v, (phi[v, u] + math.pi / 2) % math.pi, height - 0.01, 0.03, 0.0))
    for v, u in zip(*np.nonzero(floor), strict=True):
        labels.append((u, v, rng.uniform(0, math.pi), 0.005, 0.03, 0.0))


def _box(rng, u0, v0, half_len, half_wid, uu, vv, h, labels, mpp):
    height = rng.uniform(0.04, 0.08)
    alpha = rng.uniform(0, math.pi)
    along = (uu - u0) * math.cos(alpha) - (vv - v0) * math.sin(alpha)
    across = -(uu - u0) * math.sin(alpha) - (vv - v0) * math.cos(alpha)
    inside = (np.abs(along) <= half_len) & (np.abs(across) <= half_wid)
    h[inside] = height
    for v, u in zip(*np.nonzero(inside), strict=True):
        good = 1.0 if abs(across[v, u]) <= 1.0 else 0.0
        labels.append((u, v, (alpha + math.pi / 2) % math.pi, height - 0.02, 2 * half_wid * mpp, good))
        labels.append((u, v, alpha % math.pi, height - 0.02, 2 * half_len * mpp, 0.0))


def make_scene(rng: np.random.Generator, size_px: int = 64, metres_per_px: float = 0.006):
    """One scene: (heightmap_gt, heightmap_nerf, grasps (K, 5), quality (K,), kinds)."""
    vv, uu = np.mgrid[0:size_px, 0:size_px].astype(np.float64)
    h = np.zeros((size_px, size_px), dtype=np.float32)
    labels: list[tuple] = []
    placed: list[tuple[float, float, float]] = []
    kinds = []
    for _ in range(int(rng.integers(1, 4))):
        kind = "cup" if rng.random() < 0.5 else "box"
        if kind == "cup":
            radius = rng.uniform(0.03, 0.045) / metres_per_px
            half_len, half_wid = radius, radius
        else:
            half_len = rng.uniform(0.035, 0.055) / metres_per_px
            half_wid = rng.uniform(0.0125, 0.0175) / metres_per_px
        for _attempt in range(50):
            u0, v0 = rng.uniform(half_len + 2, size_px - half_len - 2, size=2)
            if all(math.hypot(u0 - pu, v0 - pv) > half_len + pr + 2 for pu, pv, pr in placed):
                break
        else:
            continue
        placed.append((u0, v0, half_len))
        kinds.append(kind)
        if kind == "cup":
            _cup(rng, u0, v0, half_len, uu, vv, h, labels)
        else:
            _box(rng, u0, v0, half_len, half_wid, uu, vv, h, labels, metres_per_px)
    table = np.array(labels, dtype=np.float32).reshape(-1, 6)
    nerf = h + rng.normal(0.0, 0.001, h.shape).astype(np.float32)
    nerf[rng.random(h.shape) < 0.01] = np.nan
    return h, nerf.astype(np.float32), table[:, :5].copy(), table[:, 5].copy(), kinds


def write_fixture_dataset(
    root: str | Path, n_train: int = 48, n_val: int = 16, size_px: int = 64, metres_per_px: float = 0.006, seed: int = 0
) -> Path:
    """Write a dataset folder in the DESIGN.md format; returns `root`."""
    root = Path(root)
    (root / "scenes").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    lines = []
    for index in range(n_train + n_val):
        gt, nerf, grasps, quality, kinds = make_scene(rng, size_px, metres_per_px)
        file = f"scenes/{index:06d}.npz"
        meta = {"seed": seed, "metres_per_px": metres_per_px, "objects": kinds}
        np.savez_compressed(
            root / file, heightmap_nerf=nerf, heightmap_gt=gt, grasps=grasps, quality=quality, meta=json.dumps(meta)
        )
        split = "train" if index < n_train else "test"
        lines.append(
            json.dumps(
                {
                    "id": f"{index:06d}",
                    "split": split,
                    "n_objects": len(kinds),
                    "kinds": kinds,
                    "file": file,
                    "status": "ok",
                }
            )
        )
    (root / "index.jsonl").write_text("\n".join(lines) + "\n")
    summary = {"version": 1, "generator": "tests fixture", "counts": {"train": n_train, "test": n_val}}
    (root / "dataset.yaml").write_text(yaml.safe_dump(summary))
    return root
