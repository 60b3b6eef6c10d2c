"""The NeRF engine: Instant-NGP in PyTorch with numba CPU kernels, and transmittance-threshold depth."""

import torch

from evonerf.nerf.config import NeRFConfig

__all__ = ["NeRFConfig"]

# Float32 denormals (gradients through a transmittance of 1e-40, through a saturated sigmoid) cost x86 cores
# 10-100 times a normal number: a fifth of the colour MLP's gradients were denormal and its backward matmuls
# ran 3-5 times slower. Flush them to zero. At import, because a thread takes the mode from the thread that
# starts it, and torch's and numba's worker pools start later.
torch.set_flush_denormal(True)
