"""Multiresolution hash encoding (Instant-NGP, with Evo-NeRF A.1's 2^17-entry tables).

Two implementations of one rule set: numba kernels (`evonerf.nerf.kernels`) for CPU tensors, and
plain PyTorch (`reference_encode`) for every other device and as the yardstick the tests compare
the kernels with. Level l has scale s_l = base·b^l − 1; a point x in [0, 1]^3 sits at x·s_l + 0.5;
levels whose (ceil(s_l) + 2)^3 grid fits the table are indexed densely, finer ones by Instant-NGP's
spatial hash (x ⊕ 2654435761·y ⊕ 805459861·z) mod T.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from evonerf.nerf import kernels

__all__ = ["HashEncoding", "reference_encode", "level_layout"]


def level_layout(
    num_levels: int, log2_table_size: int, base_resolution: int, finest_resolution: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-level grid scale (float32), resolution (int64) and dense flag (bool), each (L,)."""
    growth = math.exp((math.log(finest_resolution) - math.log(base_resolution)) / max(num_levels - 1, 1))
    scales = np.array([base_resolution * growth**lev - 1.0 for lev in range(num_levels)], dtype=np.float32)
    res = np.ceil(scales).astype(np.int64) + 2
    dense = res.astype(np.float64) ** 3 <= 2**log2_table_size
    return scales, res, dense


def reference_encode(
    x: torch.Tensor, table: torch.Tensor, scales: torch.Tensor, res: torch.Tensor, dense: torch.Tensor
) -> torch.Tensor:
    """The encoding in plain PyTorch (differentiable in `x` and `table`; the CUDA path).

    Args:
        x: (N, 3) float32 in [0, 1]. table: (L, T, F). scales (L,) float32, res (L,) int64, dense (L,) bool.

    Returns:
        (N, L*F) features.
    """
    n_levels, size, n_feat = table.shape
    pos = x[:, None, :] * scales[None, :, None] + 0.5  # (N, L, 3)
    floor = pos.detach().floor()
    frac = pos - floor
    lo = floor.long()
    out = None
    r = res[None, :]
    levels = torch.arange(n_levels, device=x.device)[None, :]
    for c in range(8):
        bits = [(c >> k) & 1 for k in range(3)]
        ix, iy, iz = (lo[..., k] + bits[k] for k in range(3))
        dense_idx = ix + iy * r + iz * r * r
        hashed = (ix ^ (iy * kernels.PRIME_Y) ^ (iz * kernels.PRIME_Z)) & (size - 1)
        idx = torch.where(dense[None, :], dense_idx, hashed)  # (N, L)
        w = torch.ones_like(frac[..., 0])
        for k in range(3):
            w = w * (frac[..., k] if bits[k] else 1.0 - frac[..., k])
        term = table[levels, idx] * w[..., None]  # (N, L, F)
        out = term if out is None else out + term
    return out.reshape(x.shape[0], n_levels * n_feat)


class _FastEncode(torch.autograd.Function):
    """The numba path: table gradients go straight into the encoding's persistent `table.grad`."""

    @staticmethod
    def forward(ctx, x, table, module):
        out = module._buffer("out", (x.shape[0], table.shape[0] * table.shape[2]))
        # Overwriting the buffer bumps its version, so a graph still holding the last output fails loudly.
        torch.autograd.graph.increment_version(out)
        kernels.encode_forward(
            x.numpy(), table.detach().numpy(), module._scales, module._res, module._dense, out.numpy()
        )
        ctx.module = module
        ctx.save_for_backward(x, table)
        return out

    @staticmethod
    def backward(ctx, grad_out):
        x, table = ctx.saved_tensors
        module = ctx.module
        grad_out = grad_out.contiguous().float()
        grad_x = None
        if ctx.needs_input_grad[0]:
            grad_x = torch.empty_like(x)
            kernels.encode_backward_input(
                x.numpy(),
                table.detach().numpy(),
                grad_out.numpy(),
                module._scales,
                module._res,
                module._dense,
                grad_x.numpy(),
            )
        if ctx.needs_input_grad[1]:
            param = module.table
            accumulate = param.grad is not None
            if param.grad is None:
                grad = module._grad_buffer
                if grad is None or grad.shape != param.shape:
                    grad = module._grad_buffer = torch.empty_like(param)
                param.grad = grad
            kernels.encode_backward_table(
                x.numpy(), grad_out.numpy(), module._scales, module._res, module._dense, param.grad.numpy(), accumulate
            )
        return grad_x, None, None


class HashEncoding(nn.Module):
    """(N, 3) points in [0, 1]^3 → (N, L·F) features; numba kernels on CPU, PyTorch elsewhere.

    On the CPU path the table gradient is accumulated straight into `table.grad` (a buffer kept
    between steps) rather than returned through autograd; any optimiser reading `.grad` works.
    The forward output buffer is reused too: use it before the next forward on the same module.

    Args:
        num_levels: L. features_per_level: F. log2_table_size: log2 T. base_resolution, finest_resolution:
            coarsest and finest grid resolution.
        force_reference: use the PyTorch path even on CPU (tests, comparison).
    """

    def __init__(
        self,
        num_levels: int = 16,
        features_per_level: int = 2,
        log2_table_size: int = 17,
        base_resolution: int = 16,
        finest_resolution: int = 2048,
        force_reference: bool = False,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        scales, res, dense = level_layout(num_levels, log2_table_size, base_resolution, finest_resolution)
        self._scales, self._res, self._dense = scales, res, dense
        self.register_buffer("scales", torch.from_numpy(scales.copy()), persistent=False)
        self.register_buffer("res", torch.from_numpy(res.copy()), persistent=False)
        self.register_buffer("dense", torch.from_numpy(dense.copy()), persistent=False)
        table = torch.rand(num_levels, 2**log2_table_size, features_per_level, generator=generator) * 2 - 1
        self.table = nn.Parameter(table * 1e-4)  # Instant-NGP's U(-1e-4, 1e-4) initialisation
        self.force_reference = force_reference
        self.output_dim = num_levels * features_per_level
        self._buffers_cache: dict[str, torch.Tensor] = {}
        self._grad_buffer: torch.Tensor | None = None

    def _buffer(self, name: str, shape: tuple[int, ...]) -> torch.Tensor:
        """A float32 CPU tensor of `shape`, reused from the last call when large enough."""
        numel = math.prod(shape)
        buf = self._buffers_cache.get(name)
        if buf is None or buf.numel() < numel:
            buf = self._buffers_cache[name] = torch.empty(max(numel, 1), dtype=torch.float32)
        return buf[:numel].view(shape)

    def uses_kernels(self, x: torch.Tensor) -> bool:
        return not self.force_reference and x.device.type == "cpu" and self.table.dtype == torch.float32

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, 3) in [0, 1] (clamped) → (N, L·F) float32."""
        x = x.float().clamp(0.0, 1.0)
        if self.uses_kernels(x):
            return _FastEncode.apply(x.contiguous(), self.table, self)
        return reference_encode(x, self.table, self.scales, self.res, self.dense)
