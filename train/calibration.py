"""Confidence that means what it says: Platt scaling of the top-1 logit, its calibration error and diagram.

Rad-Net's confidence is the location net's probability at the chosen pixel. Trained on soft quality targets
it estimates a pixel's label quality, not the chance that the chosen grasp succeeds, so it is refitted on
validation scenes: confidence = sigmoid(a · logit + b), (a, b) maximising the likelihood of the top-1 grasps'
successes (Platt 1999). Two parameters keep it from overfitting a few hundred scenes, and a > 0 keeps the
ranking, so only what the confidence reads changes, never which grasp is chosen.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["fit_platt", "expected_calibration_error", "draw_reliability", "threshold_curve", "draw_threshold_curve"]


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def fit_platt(logits: np.ndarray, success: np.ndarray, steps: int = 100) -> tuple[float, float]:
    """(a, b) of sigmoid(a · logit + b) maximising the likelihood of `success`, by damped Newton steps.

    Platt's smoothed targets ((n₊ + 1) / (n₊ + 2) and 1 / (n₋ + 2)) keep the optimum finite when the scenes
    are separable; each Newton step is halved until the loss falls, since from a = 1 on saturated logits a
    full step overshoots without end. A fit that would reverse the ranking (a ≤ 0: the logits carry no
    signal) gives a = 0: one constant confidence, the success rate.
    """
    z = np.asarray(logits, dtype=np.float64)
    y = np.asarray(success, dtype=bool)
    if z.shape != y.shape or z.ndim != 1 or len(z) == 0:
        raise ValueError(f"logits {z.shape} and success {y.shape} must be equal, non-empty 1-D arrays")
    positives, negatives = int(y.sum()), int((~y).sum())
    target = np.where(y, (positives + 1) / (positives + 2), 1 / (negatives + 2))
    X = np.stack([z, np.ones_like(z)], axis=1)

    def loss(w: np.ndarray) -> float:  # cross-entropy against the smoothed targets, stable for any logit
        s = X @ w
        return float(np.sum(target * np.logaddexp(0.0, -s) + (1 - target) * np.logaddexp(0.0, s)))

    w = np.array([1.0, 0.0])
    current = loss(w)
    for _ in range(steps):
        p = _sigmoid(X @ w)
        gradient = X.T @ (p - target)
        hessian = (X * (p * (1 - p))[:, None]).T @ X + 1e-9 * np.eye(2)
        step = np.linalg.solve(hessian, gradient)
        while loss(w - step) > current and np.abs(step).max() > 1e-12:
            step = step / 2
        w -= step
        current = loss(w)
        if np.abs(step).max() < 1e-10:
            break
    if w[0] <= 0:
        rate = float(np.clip(target.mean(), 1e-6, 1 - 1e-6))
        return 0.0, float(np.log(rate / (1 - rate)))
    return float(w[0]), float(w[1])


def expected_calibration_error(confidence: np.ndarray, success: np.ndarray, bins: int = 10) -> float:
    """Σ over equal-width confidence bins of (share of scenes) × |mean confidence − success rate|."""
    c = np.asarray(confidence, dtype=np.float64)
    y = np.asarray(success, dtype=np.float64)
    which = np.minimum((c * bins).astype(int), bins - 1)
    error = 0.0
    for b in range(bins):
        inside = which == b
        if inside.any():
            error += inside.mean() * abs(c[inside].mean() - y[inside].mean())
    return float(error)


def draw_reliability(
    path: str | Path, curves: dict[str, np.ndarray], success: np.ndarray, bins: int = 10, title: str = ""
) -> Path:
    """A reliability diagram: success rate against mean confidence per bin, one line per confidence in `curves`."""
    y = np.asarray(success, dtype=np.float64)
    fig, (ax, hist) = plt.subplots(2, 1, figsize=(4.5, 5.5), height_ratios=(3, 1), sharex=True)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfectly calibrated")
    for name, confidence in curves.items():
        c = np.asarray(confidence, dtype=np.float64)
        which = np.minimum((c * bins).astype(int), bins - 1)
        used = [b for b in range(bins) if (which == b).any()]
        ece = expected_calibration_error(c, y, bins)
        ax.plot(
            [c[which == b].mean() for b in used],
            [y[which == b].mean() for b in used],
            marker="o",
            label=f"{name} (ECE {ece:.3f})",
        )
        hist.hist(c, bins=bins, range=(0, 1), histtype="step", label=name)
    ax.set(ylabel="top-1 success rate", xlim=(0, 1), ylim=(0, 1), title=title or "Rad-Net confidence")
    ax.legend(fontsize=8, loc="upper left")
    hist.set(xlabel="confidence of the top-1 grasp", ylabel="scenes")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def threshold_curve(confidence: np.ndarray, success: np.ndarray, thresholds: np.ndarray | None = None) -> dict:
    """Per threshold t: `coverage` (share of scenes whose top-1 confidence ≥ t) and `precision` (their success
    rate, NaN where none): what an early stop at confidence t would act on, and how often it is right."""
    c = np.asarray(confidence, dtype=np.float64)
    y = np.asarray(success, dtype=bool)
    t = np.linspace(0.0, 0.95, 20) if thresholds is None else np.asarray(thresholds, dtype=np.float64)
    sure = c[None, :] >= t[:, None]
    count = sure.sum(axis=1)
    precision = np.where(count > 0, (sure & y[None, :]).sum(axis=1) / np.maximum(count, 1), np.nan)
    return {"threshold": t, "coverage": count / max(len(c), 1), "precision": precision}


def draw_threshold_curve(path: str | Path, confidence: np.ndarray, success: np.ndarray, chosen: float) -> Path:
    """Precision and coverage of the top-1 grasp against the confidence threshold, `chosen` marked."""
    curve = threshold_curve(confidence, success)
    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    ax.plot(curve["threshold"], curve["precision"], marker="o", ms=3, label="precision (success rate)")
    ax.plot(curve["threshold"], curve["coverage"], marker="s", ms=3, label="coverage (scenes that stop)")
    ax.axvline(chosen, color="0.4", ls="--", lw=1, label=f"declutter.early_stop_confidence = {chosen:g}")
    ax.set(xlabel="confidence threshold", ylim=(0, 1.02), title="early stop: top-1 grasps above a threshold")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
