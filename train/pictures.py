"""Pictures of validation scenes: heightmap with the predicted grasps, and the location heatmap."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from radnet.heightmap import HeightmapSpec, TopDownGrasp  # noqa: E402

__all__ = ["draw_grasps"]


def draw_grasps(
    path: str | Path,
    heightmap_m: np.ndarray,
    heatmap: np.ndarray,
    grasps: list[TopDownGrasp],
    spec: HeightmapSpec,
    title: str = "",
) -> Path:
    """Save a two-panel PNG: heightmap with grasps as jaw lines (best in red), and the success heatmap.

    Args:
        path: output file.
        heightmap_m: (S, S) heights, metres (NaN shown blank).
        heatmap: (S, S) success probability in [0, 1].
        grasps: world-frame grasps, best first.
        spec: the heightmap grid (world → pixel).
        title: figure title.
    """
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.4))
    im = axes[0].imshow(heightmap_m, cmap="viridis")
    fig.colorbar(im, ax=axes[0], fraction=0.046, label="height (m)")
    hm = axes[1].imshow(heatmap, cmap="magma", vmin=0.0, vmax=1.0)
    fig.colorbar(hm, ax=axes[1], fraction=0.046, label="success probability")
    for rank, grasp in enumerate(grasps):
        u, v = spec.world_to_pixel(grasp.x, grasp.y)
        half = grasp.width / spec.metres_per_px / 2
        du, dv = half * math.cos(grasp.theta), -half * math.sin(grasp.theta)
        colour = "red" if rank == 0 else "white"
        for ax in axes:
            ax.plot([u - du, u + du], [v - dv, v + dv], color=colour, linewidth=2)
            ax.plot([u], [v], "o", color=colour, markersize=3)
        axes[0].annotate(
            f"{grasp.confidence:.2f}", (u, v), color=colour, fontsize=7, xytext=(3, 3), textcoords="offset points"
        )
    for ax, name in zip(axes, ("heightmap + grasps", "location heatmap"), strict=True):
        ax.set_title(name)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
