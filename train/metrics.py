"""Validation metrics of Rad-Net: ground-truth quality of the top-1 grasp, a random baseline, precision.

Per validation scene the top-1 grasp is the one inference ranks first (`train.module`: the best of the
location net's peaks by location × rotation probability); its quality is the match-map entry
(`train.targets.match_map`). The random-pixel baseline is the mean match-map value over all object pixels
and bins: the expected quality of a grasp at a uniformly random object pixel and angle bin. Precision at
threshold t is the fraction of scenes whose top-1 confidence is at least t that succeed (quality ≥
`success_quality`); coverage is the fraction of scenes that have such a grasp. The module adds
`top1_quality_ceiling`: the mean over scenes of their best label, what a perfect top-1 pick would score
(objects without a grasp that holds cap it), and the confidence's expected calibration error.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["random_baseline", "summarize"]


def random_baseline(match: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B,) mean match quality over object pixels and bins (0 for a scene without objects)."""
    per_pixel = match.mean(dim=-1)
    count = mask.sum(dim=(1, 2)).clamp(min=1)
    return (per_pixel * mask).sum(dim=(1, 2)) / count


def summarize(
    quality: np.ndarray,
    confidence: np.ndarray,
    baseline: np.ndarray,
    location_quality: np.ndarray,
    thresholds: tuple[float, ...],
    success_quality: float,
) -> dict[str, float]:
    """Scalar metrics from per-scene arrays (all (S,)); precision is omitted at a threshold no scene reaches."""
    out = {
        "top1_quality": float(np.mean(quality)),
        "top1_quality_random": float(np.mean(baseline)),
        "top1_location_quality": float(np.mean(location_quality)),
        "top1_success": float(np.mean(quality >= success_quality)),
        "mean_confidence": float(np.mean(confidence)),
    }
    for t in thresholds:
        sure = confidence >= t
        out[f"coverage@{t:g}"] = float(np.mean(sure))
        if sure.any():
            out[f"precision@{t:g}"] = float(np.mean(quality[sure] >= success_quality))
    return out
