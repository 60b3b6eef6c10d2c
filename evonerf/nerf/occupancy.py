"""The occupancy grid that lets ray marching skip empty space (Instant-NGP's rules).

Each cell holds the decayed running max of the optical thickness σ·dt_min seen in it; a cell is
occupied above min(threshold, mean). Cells that no camera has seen hold −1 and are never occupied
nor evaluated; `mark_visible` (called for every added frame) makes newly seen cells eligible and
has the next update evaluate them. The grid is a module with buffers and two verbs: `update`, `sample`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from evonerf.nerf.render import march_rays

__all__ = ["OccupancyGrid", "UNSEEN"]

UNSEEN = -1.0
"""Value of a cell that no camera has seen."""


class OccupancyGrid(nn.Module):
    """A (G, G, G) grid over the cubic box [lo, lo + size], indexed [ix, iy, iz].

    Args:
        box_lo: (3,) corner, metres. box_size: side, metres. resolution: G.
        dt_min: smallest marching step, metres (optical thickness = σ · dt_min).
        decay, threshold: Instant-NGP's 0.95 and 0.01.
    """

    def __init__(
        self,
        box_lo: torch.Tensor,
        box_size: float,
        resolution: int,
        dt_min: float,
        decay: float = 0.95,
        threshold: float = 0.01,
    ) -> None:
        super().__init__()
        self.resolution = int(resolution)
        self.box_size = float(box_size)
        self.dt_min = float(dt_min)
        self.decay = float(decay)
        self.threshold = float(threshold)
        g = self.resolution
        self.register_buffer("box_lo", torch.as_tensor(box_lo, dtype=torch.float32).clone())
        self.register_buffer("values", torch.full((g, g, g), UNSEEN))
        self.register_buffer("occupied", torch.zeros((g, g, g), dtype=torch.bool))
        self.register_buffer("pending", torch.zeros((g, g, g), dtype=torch.bool))
        self.register_buffer("allowed", torch.ones((g, g, g), dtype=torch.bool))

    @torch.no_grad()
    def allow_only(self, boxes: list[tuple[np.ndarray, np.ndarray]]) -> None:
        """Let density exist only in cells that overlap one of the world `boxes` (box_min, box_max): every other
        cell stays unseen, so it is never sampled and rays cross it as free space."""
        lo = self.cell_centres() - 0.5 * self.cell_size
        hi = lo + self.cell_size
        allowed = torch.zeros(lo.shape[0], dtype=torch.bool, device=lo.device)
        for box_min, box_max in boxes:
            b_lo = torch.as_tensor(box_min, dtype=lo.dtype, device=lo.device)
            b_hi = torch.as_tensor(box_max, dtype=lo.dtype, device=lo.device)
            allowed |= ((hi > b_lo) & (lo < b_hi)).all(-1)
        self.allowed.copy_(allowed.reshape(self.allowed.shape))
        self.values[~self.allowed] = UNSEEN
        self.pending &= self.allowed
        self.refresh()

    @property
    def cell_size(self) -> float:
        return self.box_size / self.resolution

    def cell_centres(self, cells: torch.Tensor | None = None) -> torch.Tensor:
        """(G³, 3) world centres, flat in [ix, iy, iz] order; or (C, 3), those of the flat cell indices `cells`."""
        g = self.resolution
        if cells is None:
            cells = torch.arange(g**3, device=self.values.device)
        ijk = torch.stack([cells // (g * g), (cells // g) % g, cells % g], -1).float()
        return (ijk + 0.5) * self.cell_size + self.box_lo

    @torch.no_grad()
    def mark_visible(self, K: np.ndarray, T_world_cam: np.ndarray, width: int, height: int) -> int:
        """Make the cells whose centre projects into this image eligible; returns how many were new."""
        candidates = (self.allowed & (self.values == UNSEEN)).reshape(-1).nonzero()[:, 0]  # not every cell
        centres = self.cell_centres(candidates).double()
        T_cam_world = torch.linalg.inv(torch.as_tensor(T_world_cam, dtype=torch.float64, device=centres.device))
        p = centres @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        K = torch.as_tensor(K, dtype=torch.float64, device=centres.device)
        uv = p @ K.T
        z = p[:, 2]
        u, v = uv[:, 0] / z.clamp(min=1e-9), uv[:, 1] / z.clamp(min=1e-9)
        new = candidates[(z > 0) & (u >= 0) & (u < width) & (v >= 0) & (v < height)]
        self.values.view(-1)[new] = 0.0
        self.pending.view(-1)[new] = True
        return int(new.numel())

    @torch.no_grad()
    def update(
        self,
        density_fn: Callable[[torch.Tensor], torch.Tensor],
        warmup: bool,
        sample_fraction: float,
        generator: torch.Generator,
        chunk: int = 2**18,
    ) -> None:
        """Re-evaluate cells and refresh occupancy: values ← max(decay · values, new) on every seen cell.

        Args:
            density_fn: (P, 3) world points → (P,) density, 1/m.
            warmup: evaluate every seen cell (Instant-NGP's first 256 steps); otherwise `sample_fraction`
                of all cells uniformly plus as many occupied cells, and every pending (newly seen) cell.
            generator: the random source of cell choice and positions inside cells.
        """
        seen = self.values.reshape(-1) != UNSEEN
        n_cells = seen.numel()
        device = self.values.device
        if warmup:
            cells = seen.nonzero()[:, 0]
        else:
            m = max(1, int(sample_fraction * n_cells))
            uniform = torch.randint(0, n_cells, (m,), generator=generator, device=device)
            occ = self.occupied.reshape(-1).nonzero()[:, 0]
            parts = [uniform, self.pending.reshape(-1).nonzero()[:, 0]]
            if occ.numel():
                parts.append(occ[torch.randint(0, occ.numel(), (m,), generator=generator, device=device)])
            cells = torch.cat(parts)
            cells = cells[seen[cells]]
        fresh = torch.zeros(n_cells, device=device)
        if cells.numel():
            g = self.resolution
            ijk = torch.stack([cells // (g * g), (cells // g) % g, cells % g], -1).float()
            jitter = torch.rand(cells.shape[0], 3, generator=generator, device=device)
            points = (ijk + jitter) * self.cell_size + self.box_lo
            thickness = torch.cat([density_fn(points[i : i + chunk]) for i in range(0, points.shape[0], chunk)])
            fresh.scatter_reduce_(0, cells, thickness.float() * self.dt_min, reduce="amax")
        values = self.values.reshape(-1)
        values.copy_(torch.where(seen, torch.maximum(values * self.decay, fresh), torch.full_like(values, UNSEEN)))
        self.pending.zero_()
        self.refresh()

    @torch.no_grad()
    def refresh(self) -> None:
        """Occupied = seen and value above min(threshold, mean of seen values)."""
        seen = self.values != UNSEEN
        mean = float(self.values[seen].mean()) if seen.any() else 0.0
        self.occupied.copy_(seen & (self.values > min(self.threshold, mean)))

    def sample(
        self,
        rays_o: torch.Tensor,
        rays_d: torch.Tensor,
        boundaries: torch.Tensor,
        step_lo: int = 0,
        step_hi: int | None = None,
        t_stop: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Packed samples (t_starts, t_ends, ray_indices) of the rays in occupied cells; see `march_rays`."""
        return march_rays(
            rays_o, rays_d, self.occupied, self.box_lo, self.box_size, boundaries, step_lo, step_hi, t_stop
        )

    def density_at_least(self, min_density: float) -> torch.Tensor:
        """Flat indices of seen cells whose stored density (value / dt_min) is at least `min_density`, 1/m."""
        return (self.values.reshape(-1) >= min_density * self.dt_min).nonzero()[:, 0]
