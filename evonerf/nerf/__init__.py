"""The NeRF engine: Instant-NGP in PyTorch with numba CPU kernels, and transmittance-threshold depth."""

import torch

from evonerf.nerf.config import NeRFConfig

__all__ = ["NeRFConfig", "flush_denormals"]


def flush_denormals() -> None:
    """Flush float32 denormals to zero in the calling thread and in every thread it starts from now on.

    Denormals (gradients through a transmittance of 1e-40, through a saturated sigmoid) cost x86 cores 10-100
    times a normal number: a fifth of the colour MLP's gradients were denormal and its backward matmuls ran 3-5
    times slower. A thread takes the mode from the thread that starts it, so call this before torch's, numba's
    or Mitsuba's worker pools start: at import (below), and first thing in a task a worker runs.
    """
    torch.set_flush_denormal(True)


flush_denormals()
