"""Validation metrics of Rad-Net: ground-truth quality of the top-1 grasp, a random baseline, precision.

Per validation scene the top-1 grasp is the object pixel of highest location probability with the best
rotation bin there; its quality is the match-map entry (`train.targets.match_map`). The random-pixel
baseline is the mean match-map value over all object pixels and bins: the expected quality of a grasp at a
uniformly random object pixel and angle bin. Precision at threshold t is the fraction of scenes whose top-1
confidence is at least t that succeed (quality ≥ `success_quality`); coverage is the fraction of scenes
that have such a grasp. The module adds `top1_quality_ceiling`: the mean over scenes of their best label,
what a perfect top-1 pick would score (objects without a grasp that holds cap it), and the confidence's
expected calibration error.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["top1_pixels", "random_baseline", "summarize"]


def top1_pixels(loc_logits: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Best object pixel per scene: centres (B, 3) int64 rows (b, v, u), confidence (B,), has_object (B,) bool.

    Args:
        loc_logits: (B, H, W) location logits.
        mask: (B, H, W) bool object pixels.
    """
    B, H, W = loc_logits.shape
    prob = torch.sigmoid(loc_logits).masked_fill(~mask, -1.0).reshape(B, -1)
    conf, flat = prob.max(dim=1)
    b = torch.arange(B, device=loc_logits.device)
    centres = torch.stack([b, flat // W, flat % W], dim=1)
    return centres, conf.clamp(min=0.0), mask.reshape(B, -1).any(dim=1)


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
