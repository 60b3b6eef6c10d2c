"""Training losses: Huber photometric loss, Evo-NeRF A.3's TV regulariser on density, RGBGrasp's depth rank."""

from __future__ import annotations

import torch

from evonerf.nerf.occupancy import OccupancyGrid

__all__ = ["huber", "sample_tv_points", "tv_loss", "depth_rank_loss", "distortion_loss"]


def huber(pred: torch.Tensor, target: torch.Tensor, delta: float) -> torch.Tensor:
    """Mean Huber loss of colours (R, 3)."""
    return torch.nn.functional.huber_loss(pred, target, delta=delta)


def sample_tv_points(
    grid: OccupancyGrid, n_points: int, min_density: float, radius_m: float, generator: torch.Generator
) -> torch.Tensor | None:
    """TV sample pairs: points where the local density is at least `min_density`, and a neighbour of each.

    Rejection sampling of uniform points against the occupancy grid's stored density is the same as
    drawing cells uniformly among the accepted ones and a uniform position inside; each neighbour is
    `radius_m` away in a uniformly random direction (Evo-NeRF A.3).

    Returns:
        (2N, 3) world points, the N points then their N neighbours; None if no cell qualifies.
    """
    cells = grid.density_at_least(min_density)
    if n_points <= 0 or cells.numel() == 0:
        return None
    device = grid.values.device
    pick = cells[torch.randint(0, cells.numel(), (n_points,), generator=generator, device=device)]
    g = grid.resolution
    ijk = torch.stack([pick // (g * g), (pick // g) % g, pick % g], -1).float()
    points = (ijk + torch.rand(n_points, 3, generator=generator, device=device)) * grid.cell_size + grid.box_lo
    direction = torch.randn(n_points, 3, generator=generator, device=device)
    direction = direction / direction.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    return torch.cat([points, points + radius_m * direction])


def tv_loss(sigmas: torch.Tensor, weight: float) -> torch.Tensor:
    """weight / N · Σ |σ(p) − σ(p')| over the N pairs of (2N,) densities from `sample_tv_points`."""
    n = sigmas.shape[0] // 2
    return (weight / max(n, 1)) * (sigmas[:n] - sigmas[n:]).abs().sum()


def depth_rank_loss(
    depth_a: torch.Tensor, depth_b: torch.Tensor, prior_a: torch.Tensor, prior_b: torch.Tensor, margin: float
) -> torch.Tensor:
    """RGBGrasp's depth-rank hinge: mean over pairs of max(0, D_near − D_far + margin).

    For each pair the prior (relative depth, larger = farther; only its order counts) names the nearer
    pixel; the rendered depths (P,) are penalised when they put it farther, or nearer by less than `margin`.
    Pairs the prior ties on are skipped.
    """
    a_nearer = prior_a < prior_b
    untied = prior_a != prior_b
    d_near = torch.where(a_nearer, depth_a, depth_b)
    d_far = torch.where(a_nearer, depth_b, depth_a)
    hinge = torch.relu(d_near - d_far + margin)[untied]
    return hinge.mean() if hinge.numel() else hinge.sum()


def distortion_loss(
    weights: torch.Tensor, t_starts: torch.Tensor, t_ends: torch.Tensor, ray_indices: torch.Tensor, n_rays: int
) -> torch.Tensor:
    """mip-NeRF 360's distortion loss, mean over rays, of packed samples (M,) sorted by ray, distances in metres.

    Σ_ij w_i w_j |m_i − m_j| + ⅓ Σ_i w_i² (t_end,i − t_start,i), m the sample midpoints: small when a ray's
    weight sits in one short stretch (a surface), large when it is spread (fog in front of the surface).
    The double sum is 2 Σ_i w_i (m_i W_<i − (wm)_<i), with the exclusive per-ray sums by cumulative sums.
    """
    if weights.numel() == 0:
        return weights.sum()
    mids = 0.5 * (t_starts + t_ends)
    counts = torch.bincount(ray_indices, minlength=n_rays)
    first = (torch.cumsum(counts, 0) - counts)[ray_indices]

    def exclusive(x: torch.Tensor) -> torch.Tensor:
        cs = torch.cumsum(x.double(), 0)
        excl = cs - x.double()
        return (excl - excl[first]).to(x.dtype)

    pairs = 2.0 * weights * (mids * exclusive(weights) - exclusive(weights * mids))
    own = weights.square() * (t_ends - t_starts) / 3.0
    return (pairs + own).sum() / max(n_rays, 1)
