"""The rotation net: a 9-layer equivariant ResNet on C16 whose output lives in the quotient C16/C2.

A patch centred on the chosen pixel is cut to its inscribed disc, goes through a stem conv and four residual
blocks (1 + 4×2 = 9 conv layers; the last `rotation_halvings` blocks each start with an anti-aliased halving),
is averaged over the inscribed disc (so any patch size works) and mapped by an equivariant 1×1 layer — the
extra fully connected layer of Evo-NeRF C.2 — to one quotient field: 8 logits, one per grasp angle bin
k·π/8, which roll by one bin per 22.5° turn of the patch.

Exactly so for 90° turns; for 45° turns approximately, which is what the disc cut, the disc pooling, the
`BlurPool` halvings and keeping the deepest map at 8×8 for a 32 px patch buy (see `radnet.layers`): with
2×2 max pools before blocks 2–4 (a 4×4 deepest map) and a square mean, the 2-bin roll was the nearest roll of
the bins for only about half of smooth random patches.
"""

from __future__ import annotations

import torch
from e2cnn import nn as enn
from torch import nn

from radnet import groups
from radnet.config import RadNetConfig
from radnet.layers import BlurPool, DiscPool, ResBlock, conv, disc_weights

__all__ = ["RotationNet"]


class RotationNet(nn.Module):
    """Patch → per-bin grasp-success logits.

    Args:
        config: the architecture; `rotation_widths` gives the regular fields of the four blocks.
    """

    def __init__(self, config: RadNetConfig):
        super().__init__()
        order = config.rotation_group_order
        widths = config.rotation_widths
        if len(widths) < 1:
            raise ValueError("rotation_widths needs at least one block")
        if not 0 <= config.rotation_halvings < len(widths):
            raise ValueError(f"rotation_halvings must be in [0, {len(widths) - 1}] for {len(widths)} blocks")
        first_halved = len(widths) - config.rotation_halvings
        types = [groups.regular_type(order, w) for w in widths]
        self.in_type = groups.trivial_type(order, 1)
        self.bins = groups.n_bins(order, config.rotation_quotient_order)
        stem = [conv(self.in_type, types[0]), enn.InnerBatchNorm(types[0]), enn.ReLU(types[0], inplace=True)]
        blocks = []
        for i, t in enumerate(types):
            if i >= first_halved:
                blocks.append(BlurPool())
            blocks.append(ResBlock(types[max(i - 1, 0)], t))
        self.body = nn.Sequential(enn.SequentialModule(*stem), *blocks)
        self.pool = DiscPool()
        self.fc = conv(types[-1], groups.quotient_type(order, config.rotation_quotient_order), 1, bias=True)
        # two more quotient fields, a bin's pad height and width: they turn with the patch as its logit does
        self.geometry_fc = None
        if config.grasp_geometry:
            self.geometry_fc = conv(types[-1], groups.quotient_type(order, config.rotation_quotient_order, 2), 1, True)
            with torch.no_grad():  # start every bin at a pinch 1 cm under the top, 1 cm wide, not at random heights
                self.geometry_fc.weights.mul_(0.01)
                start = torch.tensor([-0.01, 0.01]) / config.height_scale_m
                self.geometry_fc.bias.copy_(start / self.geometry_fc.bias_expansion.amax(dim=0))
        self.equivariant = True

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(B, 1, P, P) scaled heights → (B, bins) logits and (B, 2, bins) scaled pad heights and widths (None
        without `grasp_geometry`); P a multiple of 2**rotation_halvings."""
        x = x * disc_weights(x.shape[-1], x.device).to(x.dtype)
        if self.equivariant:
            x = enn.GeometricTensor(x, self.in_type)
        features = self.pool(self.body(x))
        logits = self.fc(features)
        logits = (logits.tensor if self.equivariant else logits).flatten(1)
        if self.geometry_fc is None:
            return logits, None
        geometry = self.geometry_fc(features)
        geometry = geometry.tensor if self.equivariant else geometry
        return logits, geometry.reshape(len(geometry), 2, self.bins)
