"""Pictures of dataset records: what the NeRF saw, NeRF vs ground-truth heightmaps, the grasp labels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from configs import InputError
from datasets import format as fmt

__all__ = ["draw_grasps", "show_scene"]


def draw_grasps(ax, grasps: np.ndarray, quality: np.ndarray, metres_per_px: float, max_grasps: int = 300) -> None:
    """Draw (K, 5) labels `u, v, theta, z, width` as jaw lines on a heightmap axis, coloured by quality."""
    import matplotlib.pyplot as plt

    order = np.argsort(quality)[-max_grasps:]  # the best drawn last, on top
    cmap = plt.get_cmap("RdYlGn")
    for (u, v, theta, _, width), q in zip(grasps[order], quality[order]):
        half = max(width / 2 / metres_per_px, 1.0)
        # theta is a world angle (x right, y up); image rows run along −y.
        du, dv = half * np.cos(theta), -half * np.sin(theta)
        ax.plot([u - du, u + du], [v - dv, v + dv], color=cmap(float(q)), lw=1.2, alpha=0.8)
        ax.plot([u], [v], marker=".", ms=2, color=cmap(float(q)))


def show_scene(root: str | Path, scene: int, out: str | Path) -> Path:
    """Write a PNG of scene `scene` of the dataset at `root`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(root)
    entry = fmt.latest_index(root).get(fmt.scene_id(scene))
    if entry is None:
        raise InputError(f"{root}: no scene {scene} in index.jsonl")
    if entry["status"] != "ok":
        raise InputError(f"{root}: scene {scene} is not complete ({entry.get('error', entry['status'])})")
    with np.load(root / entry["file"], allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    gt, grasps, quality = arrays["heightmap_gt"], arrays["grasps"], arrays["quality"]
    nerf = arrays.get("heightmap_nerf")
    previews = arrays.get("preview_rgb", np.zeros((0, 1, 1, 3), np.uint8))
    columns = max(len(previews), 4)
    fig, axes = plt.subplots(2, columns, figsize=(3.2 * columns, 6.4), squeeze=False)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_visible(False)
    for ax, image in zip(axes[0], previews):
        ax.set_visible(True)
        ax.imshow(image)
    axes[0, 0].set_title("capture views", fontsize=9, loc="left")
    vmax = float(np.nanmax(gt)) if np.isfinite(gt).any() and np.nanmax(gt) > 0 else 0.1
    panels = [("ground-truth heightmap (m)", gt, "viridis", 0, vmax)]
    if nerf is not None:
        panels.insert(0, ("NeRF heightmap, T = 0.9 (m)", nerf, "viridis", 0, vmax))
        difference = nerf - gt
        panels.append(("NeRF − ground truth (m)", difference, "coolwarm", -0.03, 0.03))
    for ax, (title, image, cmap, lo, hi) in zip(axes[1], panels):
        ax.set_visible(True)
        shown = ax.imshow(np.ma.masked_invalid(image), cmap=cmap, vmin=lo, vmax=hi)
        ax.set_title(title, fontsize=9)
        fig.colorbar(shown, ax=ax, fraction=0.046)
    ax = axes[1, len(panels)]
    ax.set_visible(True)
    ax.imshow(nerf if nerf is not None else gt, cmap="gray", vmin=0, vmax=vmax)
    draw_grasps(ax, grasps, quality, meta["metres_per_px"])
    ax.set_xlim(-0.5, gt.shape[1] - 0.5)
    ax.set_ylim(gt.shape[0] - 0.5, -0.5)
    ax.set_title(f"{len(quality)} grasp labels (red 0 → green 1)", fontsize=9)
    kinds = ", ".join(o["kind"] for o in meta["objects"])
    fig.suptitle(f"scene {entry['id']} ({entry['split']}): {kinds}", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
