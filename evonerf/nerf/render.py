"""Ray marching and volume rendering as pure functions over packed samples (nerfacc's style).

Samples of all rays are packed into flat tensors `t_starts, t_ends, ray_indices` (sorted by ray) with
`n_rays` rays; the field is a callback. The step schedule is shared by every ray: from `near` the
step is clamp(t · cone_angle, dt_min, dt_max) (Instant-NGP's rule), so a sample is identified by its
step index and the CPU and CUDA paths pick the same samples.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from evonerf.nerf import kernels

__all__ = [
    "step_boundaries",
    "ray_aabb",
    "march_rays",
    "transmittance_and_alpha",
    "render_weights",
    "accumulate_along_rays",
    "depth_at_transmittance",
]


def step_boundaries(near: float, far: float, cone_angle: float, dt_min: float, dt_max: float) -> torch.Tensor:
    """Distances t_0 = near < t_1 < ... ≥ far of the shared step schedule, float64 (S + 1,)."""
    ts = [float(near)]
    t = float(near)
    while t < far:
        t += min(max(t * cone_angle, dt_min), dt_max)
        ts.append(t)
    return torch.tensor(ts, dtype=torch.float64)


def ray_aabb(
    rays_o: torch.Tensor, rays_d: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Entry and exit distances (R,) of rays (R, 3) through the box [lo, hi]; exit < entry means a miss."""
    inv = 1.0 / torch.where(rays_d.abs() < 1e-12, torch.full_like(rays_d, 1e-12), rays_d)
    t0 = (lo - rays_o) * inv
    t1 = (hi - rays_o) * inv
    t_near = torch.minimum(t0, t1).amax(-1)
    t_far = torch.maximum(t0, t1).amin(-1)
    return t_near.clamp(min=0.0), t_far


def march_rays(
    rays_o: torch.Tensor,
    rays_d: torch.Tensor,
    occupied: torch.Tensor,
    box_lo: torch.Tensor,
    box_size: float,
    boundaries: torch.Tensor,
    step_lo: int = 0,
    step_hi: int | None = None,
    t_stop: torch.Tensor | None = None,
    force_reference: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Samples of the shared schedule that lie inside the box and in occupied cells.

    Args:
        rays_o, rays_d: (R, 3) world origins and unit directions.
        occupied: (G, G, G) bool occupancy of the box's cells, indexed [ix, iy, iz].
        box_lo: (3,) box corner, metres; box_size: side, metres.
        boundaries: (S + 1,) from `step_boundaries`; steps [step_lo, step_hi) are considered.
        t_stop: (R,) distances where rays end (e.g. the table top): steps that start there or beyond are not taken.
        force_reference: take the vectorised PyTorch path (the CUDA path) on CPU too.

    Returns:
        t_starts, t_ends: (M,) float32; ray_indices: (M,) int64, sorted.
    """
    device = rays_o.device
    step_hi = boundaries.numel() - 1 if step_hi is None else min(step_hi, boundaries.numel() - 1)
    if step_hi <= step_lo or rays_o.shape[0] == 0:
        empty = torch.zeros(0, device=device)
        return empty, empty, torch.zeros(0, dtype=torch.long, device=device)
    if t_stop is None:
        t_stop = torch.full((rays_o.shape[0],), math.inf, device=device)
    if device.type == "cpu" and not force_reference:
        return _march_numba(rays_o, rays_d, occupied, box_lo, box_size, boundaries, step_lo, step_hi, t_stop)
    b = boundaries[step_lo : step_hi + 1].to(device=device, dtype=torch.float32)
    starts, ends = b[:-1], b[1:]
    mids = 0.5 * (starts + ends)
    box_lo = box_lo.to(device)
    t_near, t_far = ray_aabb(rays_o, rays_d, box_lo, box_lo + box_size)
    grid = occupied.shape[0]
    pos = (rays_o[:, None, :] - box_lo) + rays_d[:, None, :] * mids[None, :, None]  # (R, S, 3)
    cell = torch.floor(pos * (grid / box_size)).long()
    inside = (
        ((cell >= 0) & (cell < grid)).all(-1)
        & (mids[None, :] > t_near[:, None])
        & (mids[None, :] < t_far[:, None])
        & (starts[None, :] < t_stop[:, None])
    )
    cell = cell.clamp(0, grid - 1)
    flat = (cell[..., 0] * grid + cell[..., 1]) * grid + cell[..., 2]
    keep = inside & occupied.reshape(-1)[flat]
    ray_indices, step = keep.nonzero(as_tuple=True)
    return starts[step], ends[step], ray_indices


def _march_numba(rays_o, rays_d, occupied, box_lo, box_size, boundaries, step_lo, step_hi, t_stop):
    o = rays_o.detach().float().contiguous().numpy()
    d = rays_d.detach().float().contiguous().numpy()
    occ = occupied.contiguous().numpy()
    lo = box_lo.float().numpy()
    b = boundaries.double().numpy()
    stop = t_stop.detach().float().contiguous().numpy()
    counts = np.empty(o.shape[0], dtype=np.int64)
    kernels.march_count(o, d, occ, lo, np.float32(box_size), b, step_lo, step_hi, stop, counts)
    offsets = np.cumsum(counts) - counts
    total = int(counts.sum())
    t_starts = np.empty(total, np.float32)
    t_ends = np.empty(total, np.float32)
    ray_indices = np.empty(total, np.int64)
    kernels.march_fill(
        o, d, occ, lo, np.float32(box_size), b, step_lo, step_hi, stop, offsets, t_starts, t_ends, ray_indices
    )
    return torch.from_numpy(t_starts), torch.from_numpy(t_ends), torch.from_numpy(ray_indices)


def _segment_offsets(ray_indices: torch.Tensor, n_rays: int) -> torch.Tensor:
    counts = torch.bincount(ray_indices, minlength=n_rays)
    return torch.cumsum(counts, 0) - counts


def transmittance_and_alpha(
    t_starts: torch.Tensor,
    t_ends: torch.Tensor,
    sigmas: torch.Tensor,
    ray_indices: torch.Tensor,
    n_rays: int,
    transmittance_init: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Transmittance in front of each sample and its opacity (both (M,)), differentiable in `sigmas`.

    Args:
        transmittance_init: (n_rays,) transmittance before the first sample (1 when omitted).
    """
    tau = sigmas * (t_ends - t_starts)
    if tau.numel() == 0:
        return tau, tau
    cs = torch.cumsum(tau.double(), 0)
    excl = cs - tau.double()
    offsets = _segment_offsets(ray_indices, n_rays)
    before = (excl - excl[offsets[ray_indices]]).to(tau.dtype)  # optical depth in front, this ray only
    trans = torch.exp(-before)
    if transmittance_init is not None:
        trans = trans * transmittance_init[ray_indices]
    return trans, 1.0 - torch.exp(-tau)


def render_weights(
    t_starts: torch.Tensor, t_ends: torch.Tensor, sigmas: torch.Tensor, ray_indices: torch.Tensor, n_rays: int
) -> torch.Tensor:
    """Volume-rendering weight T_i · α_i of each sample, (M,)."""
    trans, alpha = transmittance_and_alpha(t_starts, t_ends, sigmas, ray_indices, n_rays)
    return trans * alpha


def accumulate_along_rays(
    weights: torch.Tensor, ray_indices: torch.Tensor, n_rays: int, values: torch.Tensor | None = None
) -> torch.Tensor:
    """Σ weight · value per ray: (n_rays, C) for values (M, C), or (n_rays, 1) opacity when values is None."""
    src = weights[:, None] if values is None else weights[:, None] * values
    out = torch.zeros(n_rays, src.shape[1], dtype=src.dtype, device=src.device)
    return out.index_add(0, ray_indices, src)


def depth_at_transmittance(
    t_starts: torch.Tensor,
    t_ends: torch.Tensor,
    sigmas: torch.Tensor,
    ray_indices: torch.Tensor,
    n_rays: int,
    threshold: float = 0.9,
    transmittance_init: torch.Tensor | None = None,
) -> torch.Tensor:
    """Distance along each ray at which transmittance first falls below `threshold` (Evo-NeRF C.1).

    Inside a sample the density is constant, so T(t) = T_i · exp(−σ_i (t − t_start)) and the crossing
    is solved exactly: t = t_start + ln(T_i / threshold) / σ_i.

    Args:
        t_starts, t_ends, sigmas: (M,) packed samples and their density (1/m); ray_indices (M,) sorted.
        threshold: transmittance at which the ray ends, in (0, 1).
        transmittance_init: (n_rays,) transmittance before the first sample, for marching in stages.

    Returns:
        (n_rays,) float32 distance along the ray, NaN where transmittance never fell below `threshold`.
    """
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold}")
    depth = torch.full((n_rays,), math.nan, dtype=torch.float32, device=sigmas.device)
    if sigmas.numel() == 0:
        return depth
    trans, _ = transmittance_and_alpha(t_starts, t_ends, sigmas, ray_indices, n_rays, transmittance_init)
    after = trans * torch.exp(-sigmas * (t_ends - t_starts))
    cross = (trans >= threshold) & (after < threshold) & (sigmas > 0)
    t = t_starts[cross] + torch.log(trans[cross] / threshold) / sigmas[cross]
    depth[ray_indices[cross]] = torch.minimum(t, t_ends[cross]).float()
    return depth
