"""Relative-depth priors for RGBGrasp's depth-rank loss: any callable `image (H, W, 3) -> relative depth (H, W)`.

In simulation there is no monocular depth network offline, so the prior is ground-truth depth pushed
through a monotone distortion and noise — named `sim_distorted_gt` wherever results use it, since it
knows more than a real network would (its order is right wherever the noise is smaller than the gap).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SIM_PRIOR_NAME", "distorted_gt_depth"]

SIM_PRIOR_NAME = "sim_distorted_gt"
"""What configs and results call the simulated prior."""


def distorted_gt_depth(
    depth_m: np.ndarray, rng: np.random.Generator, gamma: float = 0.5, noise: float = 0.01
) -> np.ndarray:
    """A relative depth (H, W) float32 from ground-truth z-depth: (d / max d)^gamma plus Gaussian noise.

    The power keeps the order and loses the scale, as a monocular network's output would; `noise` is
    the standard deviation on the [0, 1] relative scale. Pixels with no depth (NaN, the sky) are the
    farthest: 1 plus noise.
    """
    depth_m = np.asarray(depth_m, dtype=np.float64)
    finite = np.isfinite(depth_m)
    far = float(depth_m[finite].max()) if finite.any() else 1.0
    relative = np.where(finite, np.clip(np.nan_to_num(depth_m) / far, 0.0, 1.0) ** gamma, 1.0)
    return (relative + noise * rng.standard_normal(depth_m.shape)).astype(np.float32)
