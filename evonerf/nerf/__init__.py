"""The NeRF engine: Instant-NGP in PyTorch with numba CPU kernels, and transmittance-threshold depth."""

from evonerf.nerf.config import NeRFConfig

__all__ = ["NeRFConfig"]
