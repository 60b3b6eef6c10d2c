"""nerfacto's proposal sampler, RGBGrasp's alternative to the occupancy grid.

Two small density fields choose where the radiance field samples each ray. Each ray's part of the
scene box is cut into `proposal_samples[0]` equal intervals; the first proposal network's weights
along it, raised to an exponent that anneals from 0 (uniform) to 1, are resampled by inverse CDF into
`proposal_samples[1]` intervals; the second network does the same, giving the
`proposal_field_samples` intervals the field evaluates. The proposals train only through
mip-NeRF 360's interlevel loss: the weight mass a proposal puts over each of the field's intervals
must bound the field's (detached) weight there.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from evonerf.nerf.config import NeRFConfig
from evonerf.nerf.encoding import HashEncoding
from evonerf.nerf.field import SceneBox, init_linear_, trunc_exp

__all__ = ["ProposalNetwork", "ProposalSampler", "sample_pdf", "interlevel_loss", "dense_weights"]


class ProposalNetwork(nn.Module):
    """σ(x) of a coarse hash grid and a one-hidden-layer MLP; world metres in, 1/m out."""

    def __init__(self, config: NeRFConfig, finest_resolution: int, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.box = SceneBox(config.aabb_size_m, config.aabb_centre_z_m)
        self.encoding = HashEncoding(
            config.proposal_levels,
            config.features_per_level,
            config.proposal_log2_table_size,
            config.base_resolution,
            finest_resolution,
            generator=generator,
        )
        self.mlp = nn.Sequential(
            nn.Linear(self.encoding.output_dim, config.proposal_hidden), nn.ReLU(), nn.Linear(config.proposal_hidden, 1)
        )
        if generator is not None:
            init_linear_(self, generator)

    def forward(self, x_world: torch.Tensor) -> torch.Tensor:
        return trunc_exp(self.mlp(self.encoding(self.box.normalise(x_world)))[:, 0])


def dense_weights(edges: torch.Tensor, sigmas: torch.Tensor) -> torch.Tensor:
    """Volume-rendering weights (R, N) of N intervals per ray, edges (R, N + 1) and densities (R, N)."""
    tau = sigmas * (edges[:, 1:] - edges[:, :-1])
    before = torch.cumsum(tau, -1) - tau
    return torch.exp(-before) * (1.0 - torch.exp(-tau))


def sample_pdf(
    edges: torch.Tensor,
    weights: torch.Tensor,
    n_samples: int,
    padding: float,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Edges (R, n_samples + 1) of intervals drawn by inverse CDF from the histogram (edges, weights).

    Args:
        edges: (R, N + 1) sorted interval edges; weights: (R, N) non-negative.
        padding: added to every weight, so every interval keeps some chance.
        generator: jitter each ray's stratified draws (training); None puts them at stratum centres.
    """
    w = weights + padding
    cdf = F.pad(torch.cumsum(w, -1) / w.sum(-1, keepdim=True), (1, 0)).clamp(max=1.0).contiguous()
    n_edges = n_samples + 1
    u = torch.arange(n_edges, device=edges.device, dtype=edges.dtype).expand(edges.shape[0], n_edges)
    if generator is None:
        u = (u + 0.5) / n_edges
    else:
        u = (u + torch.rand(u.shape, generator=generator, device=edges.device)) / n_edges
    above = torch.searchsorted(cdf, u.contiguous(), right=True).clamp(1, cdf.shape[1] - 1)
    below = above - 1
    c0, c1 = cdf.gather(1, below), cdf.gather(1, above)
    e0, e1 = edges.gather(1, below), edges.gather(1, above)
    frac = ((u - c0) / (c1 - c0).clamp(min=1e-12)).clamp(0.0, 1.0)
    return e0 + frac * (e1 - e0)


def interlevel_loss(
    edges: torch.Tensor, weights: torch.Tensor, proposal_edges: torch.Tensor, proposal_weights: torch.Tensor
) -> torch.Tensor:
    """mip-NeRF 360's proposal loss: mean over rays of Σ_i max(0, w_i − bound_i)² / w_i.

    bound_i is the proposal's weight mass over its intervals that overlap the field's interval i; the
    field's weights are detached, so only the proposal learns from it.
    """
    w = weights.detach()
    m = proposal_weights.shape[1]
    mass = F.pad(torch.cumsum(proposal_weights, -1), (1, 0))
    proposal_edges = proposal_edges.contiguous()
    lo = (torch.searchsorted(proposal_edges, edges[:, :-1].contiguous(), right=True) - 1).clamp(0, m)
    hi = torch.searchsorted(proposal_edges, edges[:, 1:].contiguous(), right=True).clamp(0, m)
    bound = mass.gather(1, hi) - mass.gather(1, lo)
    return (torch.relu(w - bound) ** 2 / (w + 1e-7)).sum(-1).mean()


class ProposalSampler(nn.Module):
    """The two proposal networks and the schedule that turns them into the field's samples."""

    def __init__(self, config: NeRFConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        if len(config.proposal_samples) != len(config.proposal_finest_resolution):
            raise ValueError("nerf.proposal_samples and nerf.proposal_finest_resolution need one entry per network")
        self.config = config
        self.networks = nn.ModuleList(
            ProposalNetwork(config, res, generator) for res in config.proposal_finest_resolution
        )

    def anneal(self, step: int) -> float:
        """Exponent of the proposal weights at training step `step` (nerfacto's schedule)."""
        f = min(max(step / max(self.config.proposal_anneal_steps, 1), 0.0), 1.0)
        s = self.config.proposal_anneal_slope
        return s * f / ((s - 1.0) * f + 1.0)

    def sample(
        self,
        origins: torch.Tensor,
        dirs: torch.Tensor,
        near: torch.Tensor,
        far: torch.Tensor,
        anneal: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]]]:
        """The field's interval edges (R, proposal_field_samples + 1) between each ray's `near` and `far` (R,).

        Returns also each proposal's (edges, weights) for `interlevel_loss`; the weights carry gradients
        when grad is enabled. `generator` jitters the draws (training); None draws them deterministically.
        """
        cfg = self.config
        counts = [*cfg.proposal_samples[1:], cfg.proposal_field_samples]
        steps = torch.linspace(0.0, 1.0, cfg.proposal_samples[0] + 1, device=origins.device)
        edges = near[:, None] + (far - near)[:, None] * steps
        levels = []
        for network, n_next in zip(self.networks, counts, strict=True):
            mids = 0.5 * (edges[:, 1:] + edges[:, :-1])
            points = origins[:, None, :] + dirs[:, None, :] * mids[..., None]
            sigmas = network(points.reshape(-1, 3)).reshape(mids.shape)
            weights = dense_weights(edges, sigmas)
            levels.append((edges, weights))
            with torch.no_grad():
                edges = sample_pdf(edges, weights.detach() ** anneal, n_next, cfg.proposal_histogram_padding, generator)
        return edges, levels
