"""The radiance field: hash encoding → density MLP (exp activation) → colour MLP on SH view directions.

Instant-NGP's NeRF network with Evo-NeRF A.1's 16-neuron density MLP. Points are world-frame metres;
the field maps them into the scene box itself. A known table (`nerf.table: known`) has a texture of its own.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from evonerf.nerf.config import NeRFConfig
from evonerf.nerf.encoding import HashEncoding

__all__ = ["NeRFField", "TableTexture", "spherical_harmonics", "trunc_exp", "SceneBox", "init_linear_"]


class _TruncExp(torch.autograd.Function):
    """exp(x) whose gradient uses exp(min(x, 15)), Instant-NGP's guard against exploding densities."""

    @staticmethod
    def forward(ctx, x):
        ctx.save_for_backward(x)
        return torch.exp(x)

    @staticmethod
    def backward(ctx, grad):
        (x,) = ctx.saved_tensors
        return grad * torch.exp(x.clamp(max=15.0))


def trunc_exp(x: torch.Tensor) -> torch.Tensor:
    """Exponential density activation with a clamped gradient."""
    return _TruncExp.apply(x)


def spherical_harmonics(dirs: torch.Tensor, degree: int = 4) -> torch.Tensor:
    """Real SH basis of unit directions (N, 3) → (N, degree²), degree 1..4 (Instant-NGP's constants)."""
    x, y, z = dirs.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    out = [torch.full_like(x, 0.28209479177387814)]
    if degree > 1:
        out += [-0.48860251190291987 * y, 0.48860251190291987 * z, -0.48860251190291987 * x]
    if degree > 2:
        out += [
            1.0925484305920792 * x * y,
            -1.0925484305920792 * y * z,
            0.94617469575755997 * zz - 0.31539156525251999,
            -1.0925484305920792 * x * z,
            0.54627421529603959 * (xx - yy),
        ]
    if degree > 3:
        out += [
            0.59004358992664352 * y * (-3.0 * xx + yy),
            2.8906114426405538 * x * y * z,
            0.45704579946446572 * y * (1.0 - 5.0 * zz),
            0.3731763325901154 * z * (5.0 * zz - 3.0),
            0.45704579946446572 * x * (1.0 - 5.0 * zz),
            1.4453057213202769 * z * (xx - yy),
            0.59004358992664352 * x * (-xx + 3.0 * yy),
        ]
    return torch.stack(out, -1)


@torch.no_grad()
def init_linear_(module: nn.Module, generator: torch.Generator) -> None:
    """PyTorch's default init (uniform ±1/sqrt(fan_in)) of every Linear in `module`, drawn from `generator`
    (nn.Linear's own init draws from torch's global RNG, so the same seed would not give the same network)."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            bound = 1.0 / math.sqrt(layer.in_features)
            for p in (layer.weight, layer.bias):
                p.copy_(torch.rand(p.shape, generator=generator) * 2 * bound - bound)


class SceneBox:
    """The cubic scene box: world metres ↔ the encoding's [0, 1]^3."""

    def __init__(self, size_m: float, centre_z_m: float = 0.0) -> None:
        self.size_m = float(size_m)
        self.lo = torch.tensor([-size_m / 2, -size_m / 2, centre_z_m - size_m / 2])
        self.hi = self.lo + size_m

    def normalise(self, x_world: torch.Tensor) -> torch.Tensor:
        """(N, 3) world → (N, 3) in [0, 1] inside the box."""
        return (x_world - self.lo.to(x_world.device)) / self.size_m


class TableTexture(nn.Module):
    """The known table's colour at points (x, y) of the table top: a hash encoding of its own (z held at the table)
    and a small MLP, no view direction.

    Its own encoding, so the field's hash table spends none of its entries on the table (sharing them, a small table
    lost the objects to it); a colour of the point alone, so it cannot paint on the table what stands on it, parallax
    and all, in place of density.
    """

    LEVELS, LOG2_SIZE, HIDDEN = 8, 16, 32
    """hash levels (doubling from 16 to the finest), log2 entries per level, MLP width — our choice: 1 M parameters"""

    def __init__(self, box: SceneBox, finest_resolution: int, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.box = box
        self.encoding = HashEncoding(self.LEVELS, 2, self.LOG2_SIZE, 16, finest_resolution, generator=generator)
        self.mlp = nn.Sequential(
            nn.Linear(self.encoding.output_dim, self.HIDDEN), nn.ReLU(), nn.Linear(self.HIDDEN, 3), nn.Sigmoid()
        )

    def forward(self, xy: torch.Tensor) -> torch.Tensor:
        """xy: (N, 2) world metres on the table top z = 0 → (N, 3) colour in [0, 1]."""
        points = torch.cat([xy, torch.zeros_like(xy[:, :1])], -1)
        return self.mlp(self.encoding(self.box.normalise(points)))


BACKGROUND_SH_DEGREE = 2
"""Spherical-harmonics degree of the learned background: a smooth sky and horizon, not a second scene."""


class NeRFField(nn.Module):
    """σ(x) and rgb(x, d) of a scene; world-frame metres in, density (1/m) and colour in [0, 1] out."""

    def __init__(self, config: NeRFConfig, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.config = config
        self.box = SceneBox(config.aabb_size_m, config.aabb_centre_z_m)
        self.encoding = HashEncoding(
            config.num_levels,
            config.features_per_level,
            config.log2_table_size,
            config.base_resolution,
            config.finest_resolution,
            generator=generator,
        )
        self.density_mlp = nn.Sequential(
            nn.Linear(self.encoding.output_dim, config.density_hidden),
            nn.ReLU(),
            nn.Linear(config.density_hidden, 1 + config.geo_features),
        )
        layers: list[nn.Module] = []
        width = config.sh_degree**2 + config.geo_features
        for _ in range(config.color_layers):
            layers += [nn.Linear(width, config.color_hidden), nn.ReLU()]
            width = config.color_hidden
        layers += [nn.Linear(width, 3), nn.Sigmoid()]
        self.color_mlp = nn.Sequential(*layers)
        # What rays see once they leave the box (sky, the far table): a colour of the view direction alone.
        self.background_head = nn.Linear(BACKGROUND_SH_DEGREE**2, 3)
        self.table_texture = (
            TableTexture(self.box, config.table_texture_resolution, generator) if config.table == "known" else None
        )
        if generator is not None:
            init_linear_(self, generator)

    def _density_and_geo(self, x_world: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.density_mlp(self.encoding(self.box.normalise(x_world)))
        return trunc_exp(h[:, 0]), h[:, 1:]

    def background(self, dirs: torch.Tensor) -> torch.Tensor:
        """dirs: (R, 3) unit view directions → (R, 3) colour in [0, 1] of what lies beyond the scene box."""
        return torch.sigmoid(self.background_head(spherical_harmonics(dirs, BACKGROUND_SH_DEGREE)))

    def density(self, x_world: torch.Tensor) -> torch.Tensor:
        """x_world: (N, 3) metres → σ (N,) 1/m."""
        return self._density_and_geo(x_world)[0]

    def forward(
        self, x_world: torch.Tensor, dirs_sh: torch.Tensor, n_density_only: int = 0
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Density of all points and colour of the first N − n_density_only.

        Args:
            x_world: (N, 3) metres. dirs_sh: (N − n_density_only, sh_degree²) SH of the view directions.
            n_density_only: trailing points (e.g. TV samples) that need density only; one encoding call serves all.

        Returns:
            sigma (N,) 1/m, rgb (N − n_density_only, 3).
        """
        sigma, geo = self._density_and_geo(x_world)
        n_color = x_world.shape[0] - n_density_only
        rgb = self.color_mlp(torch.cat([dirs_sh, geo[:n_color]], -1))
        return sigma, rgb
