"""Equivariant building blocks shared by both nets, and `export_module` to plain torch layers.

Blocks work on e2cnn `GeometricTensor`s; their forward code only adds, concatenates and calls children,
so the same code runs on plain tensors once every e2cnn child is swapped for its `export()`. `BlurPool` and
`DiscPool` are plain modules that accept both (they act on each channel alike, so they commute with any
permutation of channels within a field and are equivariant for every field type built of regular fields).

Why they exist: e2cnn nets are exactly equivariant only to the rotations that map the pixel grid onto itself
(multiples of 90°). For a 45° (or 22.5°) turn they are equivariant only as far as every layer approximates a
continuous-space operation: smooth features sampled finely enough that the steerable 3×3 filters act like
isotropic differential operators. A 2×2 max pool is not isotropic and aliases; several halvings leave a 4×4 map
of a 32 px patch, on which a 45° turn means nothing; and averaging over the square (whose corners a 45° turn
swaps for content from outside) is not rotation invariant. `BlurPool` (binomial low-pass, centre-preserving
stride 2) and `DiscPool` (average over the inscribed disc) replace those.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from e2cnn import nn as enn
from torch import nn

__all__ = ["conv", "ResBlock", "BlurPool", "DiscPool", "disc_weights", "cat", "export_module"]


def conv(in_type: enn.FieldType, out_type: enn.FieldType, kernel_size: int = 3, bias: bool = False) -> enn.R2Conv:
    """A 'same'-padded steerable convolution."""
    return enn.R2Conv(in_type, out_type, kernel_size, padding=kernel_size // 2, bias=bias)


class ResBlock(nn.Module):
    """conv-BN-ReLU-conv-BN plus a shortcut (1×1 conv when the field types differ), then ReLU."""

    def __init__(self, in_type: enn.FieldType, out_type: enn.FieldType):
        super().__init__()
        self.in_type, self.out_type = in_type, out_type
        self.body = enn.SequentialModule(
            conv(in_type, out_type),
            enn.InnerBatchNorm(out_type),
            enn.ReLU(out_type, inplace=True),
            conv(out_type, out_type),
            enn.InnerBatchNorm(out_type),
        )
        self.shortcut = enn.IdentityModule(in_type) if in_type == out_type else conv(in_type, out_type, 1)
        self.act = enn.ReLU(out_type, inplace=True)

    def forward(self, x):
        return self.act(self.body(x) + self.shortcut(x))


def disc_weights(size: int, device: torch.device | None = None) -> torch.Tensor:
    """(size, size) float32: 1 inside the disc inscribed in the square, 0 outside, a 1 px linear ramp between."""
    c = torch.arange(size, dtype=torch.float32, device=device) - (size - 1) / 2
    radius = torch.hypot(c[:, None], c[None, :])
    return (size / 2 - radius).clamp(0.0, 1.0)


def _wrap(tensor: torch.Tensor, like) -> torch.Tensor | enn.GeometricTensor:
    return enn.GeometricTensor(tensor, like.type) if isinstance(like, enn.GeometricTensor) else tensor


class BlurPool(nn.Module):
    """Anti-aliased halving: a separable binomial low-pass [1, 5, 10, 10, 5, 1]/32 with stride 2, per channel.

    The even-length filter keeps the image centre where it was (output pixel i is centred on input pixels
    2i, 2i + 1, like a 2×2 pool), so a rotation about the patch centre stays a rotation about the centre.
    Zero padding, so an all-zero background stays zero. (An odd side shifts the centre by half a pixel.)
    """

    TAPS = (1.0, 5.0, 10.0, 10.0, 5.0, 1.0)

    def __init__(self):
        super().__init__()
        taps = torch.tensor(self.TAPS) / sum(self.TAPS)
        self.register_buffer("kernel", (taps[:, None] * taps[None, :])[None, None], persistent=False)
        self.pad = (len(self.TAPS) - 2) // 2

    def forward(self, x):
        t = x.tensor if isinstance(x, enn.GeometricTensor) else x
        c = t.shape[1]
        y = F.conv2d(t, self.kernel.expand(c, 1, -1, -1).contiguous(), stride=2, padding=self.pad, groups=c)
        return _wrap(y, x)


class DiscPool(nn.Module):
    """Average of each channel over the disc inscribed in the (square) map (`disc_weights`): (B, C, 1, 1).

    Unlike a mean over the square it is invariant to turning the map by any angle about its centre.
    """

    def forward(self, x):
        t = x.tensor if isinstance(x, enn.GeometricTensor) else x
        w = disc_weights(t.shape[-1], t.device).to(t.dtype)
        return _wrap((t * (w / w.sum())).sum(dim=(-2, -1), keepdim=True), x)


def cat(a, b):
    """Channel concatenation of two feature maps, equivariant (direct sum) or plain."""
    if isinstance(a, enn.GeometricTensor):
        return enn.tensor_directsum([a, b])
    return torch.cat([a, b], dim=1)


def export_module(module: nn.Module) -> nn.Module:
    """A copy of `module` with every e2cnn module replaced by its plain-torch `export()`, in eval mode.

    The original is left untouched (it is put in eval mode so its filters are expanded first).
    """
    if isinstance(module, enn.EquivariantModule):
        module.eval()
        with torch.no_grad():
            plain = module.export().eval()
            for tensor in list(plain.parameters()) + list(plain.buffers()):
                tensor.data = tensor.data.detach().clone()  # a snapshot, not shared with the original
        return plain.requires_grad_(False)
    out = copy.copy(module)
    out._modules = {name: export_module(child) for name, child in module._modules.items()}
    out._parameters = dict(module._parameters)
    out._buffers = dict(module._buffers)
    return out.eval()
