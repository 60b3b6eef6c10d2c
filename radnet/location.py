"""The location net: an equivariant residual U-Net on C8 mapping a heightmap to a grasp-success map.

Input one invariant field (height above the table / `height_scale_m`), output one invariant field of
logits, so rotating the heightmap by a multiple of 45° rotates the map with it (exactly for 90°, where the
pixel grid maps onto itself). Anti-aliased `BlurPool` halvings instead of 2×2 max pools halve the 45° error
(median 0.16 → 0.08 of the map's range over 4 seeds × 3 smooth heightmaps). Evo-NeRF C.2 after Zhu et al. 2022.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from e2cnn import nn as enn
from torch import nn

from radnet import groups
from radnet.config import RadNetConfig
from radnet.layers import BlurPool, ResBlock, cat, conv

__all__ = ["LocationNet"]


class LocationNet(nn.Module):
    """Residual U-Net: one ResBlock per level going down (`BlurPool` halvings between), one per level coming up.

    Args:
        config: the architecture; `location_widths` gives the regular fields per level.
    """

    def __init__(self, config: RadNetConfig):
        super().__init__()
        order = config.location_group_order
        widths = config.location_widths
        if len(widths) < 1:
            raise ValueError("location_widths needs at least one level")
        if config.location_input_stride not in (1, 2):
            raise ValueError(f"location_input_stride must be 1 or 2, got {config.location_input_stride}")
        self.input_stride = config.location_input_stride
        self.input_pool = BlurPool() if self.input_stride == 2 else None
        types = [groups.regular_type(order, w) for w in widths]
        self.in_type = groups.trivial_type(order, 1)
        self.levels = len(widths)
        self.stem = enn.SequentialModule(
            conv(self.in_type, types[0]), enn.InnerBatchNorm(types[0]), enn.ReLU(types[0], inplace=True)
        )
        self.down = nn.ModuleList([ResBlock(types[max(i - 1, 0)], types[i]) for i in range(self.levels)])
        self.pool = nn.ModuleList([BlurPool() for _ in range(self.levels - 1)])
        self.up = nn.ModuleList(
            [enn.R2Upsampling(types[i + 1], 2, mode="bilinear", align_corners=False) for i in range(self.levels - 1)]
        )
        self.merge = nn.ModuleList([ResBlock(types[i + 1] + types[i], types[i]) for i in range(self.levels - 1)])
        # 1×1 conv to one regular field, then max over the group: an invariant map. (A direct 1×1 conv to
        # the trivial field hits an e2cnn bug with torch ≥ 2: a single-element basis breaks masked_fill.)
        head_type = groups.regular_type(order, 1)
        head = conv(types[0], head_type, 1, bias=True)
        with torch.no_grad():  # start near the prior, not confidently wrong (see RadNetConfig.location_prior)
            head.weights.mul_(0.01)
            p = config.location_prior
            head.bias.fill_(math.log(p / (1 - p)) / float(head.bias_expansion.mean()))
        self.head = enn.SequentialModule(head, enn.GroupPooling(head_type))
        self.equivariant = True

    @property
    def multiple_px(self) -> int:
        """Heightmap sides must be a multiple of this (the input stride, then one halving per level below the top)."""
        return self.input_stride * 2 ** (self.levels - 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 1, H, W) scaled heights → (B, 1, H, W) success logits."""
        if self.input_pool is not None:
            x = self.input_pool(x)
        if self.equivariant:
            x = enn.GeometricTensor(x, self.in_type)
        x = self.stem(x)
        skips = []
        for i in range(self.levels):
            x = self.down[i](x)
            if i < self.levels - 1:
                skips.append(x)
                x = self.pool[i](x)
        for i in reversed(range(self.levels - 1)):
            x = self.merge[i](cat(self.up[i](x), skips[i]))
        x = self.head(x)
        x = x.tensor if self.equivariant else x
        if self.input_stride == 2:  # symmetric about the centre, like the halving: 90° turns stay exact
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
        return x
