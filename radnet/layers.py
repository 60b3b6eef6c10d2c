"""Equivariant building blocks shared by both nets, and `export_module` to plain torch layers.

Blocks work on e2cnn `GeometricTensor`s; their forward code only adds, concatenates and calls children,
so the same code runs on plain tensors once every e2cnn child is swapped for its `export()`.
"""

from __future__ import annotations

import copy

import torch
from e2cnn import nn as enn
from torch import nn

__all__ = ["conv", "ResBlock", "cat", "export_module"]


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
