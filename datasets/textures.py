"""Procedural textures of Evo-NeRF B: a Voronoi work surface and scratches on glass."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["voronoi_background", "scratch_roughness"]


def _voronoi(size: int, n_cells: int, rng: np.random.Generator) -> np.ndarray:
    """(size, size, 3) colours of a Voronoi pattern with `n_cells` random cells, tiled seamlessly."""
    seeds = rng.uniform(0, 1, size=(n_cells, 2))
    tiled = np.concatenate([seeds + [dx, dy] for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
    grid = (np.stack(np.mgrid[0:size, 0:size], -1).reshape(-1, 2) + 0.5) / size
    distance, index = cKDTree(tiled).query(grid)
    base = rng.uniform(0.15, 0.85, size=3)
    colours = np.clip(base + rng.normal(0, 0.15, size=(n_cells, 3)), 0, 1)
    cell_colour = colours[index % n_cells]
    # Darken towards the cell edges' complement: F1 distance gives each cell a soft gradient.
    shade = 1.0 - 0.5 * np.clip(distance * np.sqrt(n_cells), 0, 1)
    return (cell_colour * shade[:, None]).reshape(size, size, 3)


def voronoi_background(size: int, rng: np.random.Generator) -> np.ndarray:
    """The table texture: a low- and a high-frequency Voronoi pattern blended, (size, size, 3) float32 in [0, 1]."""
    low = _voronoi(size, int(rng.integers(6, 16)), rng)
    high = _voronoi(size, int(rng.integers(200, 600)), rng)
    weight = rng.uniform(0.3, 0.7)
    return (weight * low + (1 - weight) * high).astype(np.float32)


def scratch_roughness(
    size: int, base_roughness: float, rng: np.random.Generator, n_scratches: int | None = None
) -> np.ndarray:
    """A (size, size, 1) float32 GGX roughness map: `base_roughness` with thin rough scratch lines."""
    import cv2

    image = np.full((size, size), base_roughness, dtype=np.float32)
    n = int(rng.integers(5, 25)) if n_scratches is None else n_scratches
    for _ in range(n):
        start = rng.uniform(0, size, 2)
        length = rng.uniform(0.05, 0.4) * size
        angle = rng.uniform(0, np.pi)
        end = start + length * np.array([np.cos(angle), np.sin(angle)])
        cv2.line(image, tuple(int(c) for c in start), tuple(int(c) for c in end), float(rng.uniform(0.15, 0.4)), 1)
    return image[:, :, None]
