"""Adam with a fused numba step for CPU float32 parameters (the 4M-entry hash table above all).

One pass over each parameter reads the gradient, updates both moments and the value, and zeroes the
gradient in place, so the next backward accumulates into the same buffer: no allocation per step.
Other devices take the same update in plain PyTorch.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from evonerf.nerf import kernels

__all__ = ["FusedAdam"]

_FUSED_MIN = 65536
"""Parameters smaller than this take the PyTorch update: a parallel launch costs more than it saves."""


class FusedAdam(torch.optim.Optimizer):
    """`torch.optim.Adam` (no weight decay) whose step also zeroes the gradients it consumed.

    Args:
        params: parameters or parameter groups.
        lr, betas, eps: as in `torch.optim.Adam`.
    """

    def __init__(
        self,
        params: Iterable[torch.Tensor] | Iterable[dict],
        lr: float = 1e-2,
        betas: tuple[float, float] = (0.9, 0.99),
        eps: float = 1e-15,
    ) -> None:
        super().__init__(params, dict(lr=lr, betas=betas, eps=eps))

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102 - torch's signature
        loss = closure() if closure is not None else None
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["step"] = 0
                    state["exp_avg"] = torch.zeros_like(p)
                    state["exp_avg_sq"] = torch.zeros_like(p)
                state["step"] += 1
                t = state["step"]
                bias1, bias2 = 1.0 - beta1**t, 1.0 - beta2**t
                m, v, g = state["exp_avg"], state["exp_avg_sq"], p.grad
                fast = (
                    p.device.type == "cpu"
                    and p.dtype == torch.float32
                    and p.numel() >= _FUSED_MIN
                    and g.is_contiguous()
                )
                if fast:
                    kernels.adam_step(
                        p.detach().view(-1).numpy(),
                        g.view(-1).numpy(),
                        m.view(-1).numpy(),
                        v.view(-1).numpy(),
                        group["lr"],
                        beta1,
                        beta2,
                        group["eps"],
                        bias1,
                        bias2,
                        True,
                    )
                else:
                    m.lerp_(g, 1.0 - beta1)
                    v.mul_(beta2).addcmul_(g, g, value=1.0 - beta2)
                    p.addcdiv_(m, (v / bias2).sqrt_().add_(group["eps"]), value=-group["lr"] / bias1)
                    g.zero_()
        return loss
