"""Evo-NeRF D.3's sanity check: Rad-Net's confidence on three upright and three upside-down glasses.

The paper saw at most 15 % on the upside-down (ungraspable) glasses against about 80 % on the upright ones.
The check renders the scene along the full trajectory, trains a NeRF on the loop's simulated clock, and
reports Rad-Net's peak confidence inside each glass's footprint on the NeRF heightmap and, as a NeRF-free
reference, on the ground-truth heightmap.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import configs
from datasets.heightmap import gt_heightmap
from datasets.objects import make_glassware
from datasets.render import SceneRenderer, sample_look
from datasets.scene import Scene, SceneObject
from datasets.trajectory import capture_poses, intrinsics, view_poses
from evonerf.camera import Camera
from evonerf.declutter.loop import steps_per_frame
from evonerf.declutter.table import world_box
from radnet.heightmap import HeightmapSpec

__all__ = ["d3_scene", "run_d3"]

_UPSIDE_DOWN = np.diag([1.0, -1.0, -1.0, 1.0])
"""a turn by π about x: the glass stands on its rim"""


def d3_scene(rng: np.random.Generator, kind: str = "tumbler", spacing_m: float = 0.13) -> tuple[Scene, list[str]]:
    """Three upside-down glasses in a row at +y (the top of the heightmap) and three upright ones at −y."""
    objects, poses = [], []
    for row, (y, pose) in enumerate(((spacing_m / 2 + 0.02, "upside_down"), (-spacing_m / 2 - 0.02, "upright"))):
        for col in range(3):
            mesh = make_glassware(kind, rng)
            T = _UPSIDE_DOWN.copy() if pose == "upside_down" else np.eye(4)
            lo, hi = world_box(mesh, T)
            T[:3, 3] = ((col - 1) * spacing_m, y, 0.0) - (lo + hi) / 2 * (1, 1, 0) - (0, 0, lo[2])
            objects.append(SceneObject(3 * row + col + 1, kind, mesh, T))
            poses.append(pose)
    return Scene(objects), poses


def _peaks(heatmap: np.ndarray, scene: Scene, spec: HeightmapSpec) -> list[float]:
    x, y = spec.pixel_centres_world()
    peaks = []
    for obj in scene.objects:
        lo, hi = world_box(obj.mesh, obj.T_world_obj)
        inside = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
        peaks.append(float(heatmap[inside].max()) if inside.any() else 0.0)
    return peaks


def run_d3(config, net, out: Path, progress: bool = True) -> dict:
    """Run the check into `out` (d3.json, d3.png, config.yaml); returns the results."""
    from tqdm import tqdm

    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.inference import predict_maps

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    configs.save_yaml(config, out / "config.yaml")
    rng = np.random.default_rng(config.seed)
    scene, poses = d3_scene(rng)
    spec = HeightmapSpec.from_config(config.heightmap)
    renderer = SceneRenderer(scene, sample_look(scene, config.render, rng), config.render)
    trainer = NeRFTrainer(config.nerf, device=config.device, seed=config.seed)
    K, t = intrinsics(config.trajectory), config.trajectory
    for T_planned in tqdm(capture_poses(t), desc="d3 capture", unit="frame", disable=not progress):
        T_recorded, T_true = view_poses(T_planned, t, rng)
        camera = Camera(K, T_true, t.width_px, t.height_px)
        trainer.add_frame(renderer.render(camera, int(rng.integers(2**31))).rgb, T_recorded, K)
        trainer.train(steps_per_frame(config))
    heightmaps = {"nerf": trainer.render_heightmap(spec.pixel_centres_world()), "gt": gt_heightmap(scene, spec)}
    heatmaps = {name: predict_maps(net, h, spec.metres_per_px, config.predict) for name, h in heightmaps.items()}
    result = {"paper": "upside-down ≤ 15 %, upright ≈ 80 % (Evo-NeRF D.3, on NeRF depth)", "peaks": {}}
    for name, heatmap in heatmaps.items():
        peaks = _peaks(heatmap, scene, spec)
        result["peaks"][name] = [
            {"object": o.object_id, "pose": p, "peak_confidence": round(v, 4)}
            for o, p, v in zip(scene.objects, poses, peaks, strict=True)
        ]
    configs.atomic_write(out / "d3.json", json.dumps(result, indent=1))
    _picture(out / "d3.png", heightmaps, heatmaps, result["peaks"], scene, spec)
    return result


def _picture(path, heightmaps, heatmaps, peaks, scene, spec) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(heightmaps), 2, figsize=(8, 4 * len(heightmaps)), squeeze=False)
    for row, name in enumerate(heightmaps):
        axes[row, 0].imshow(heightmaps[name], cmap="viridis", vmin=0)
        axes[row, 0].set_title(f"{name} heightmap (m)")
        axes[row, 1].imshow(heatmaps[name], cmap="magma", vmin=0, vmax=1)
        axes[row, 1].set_title("Rad-Net heatmap")
        for obj, entry in zip(scene.objects, peaks[name], strict=True):
            u, v = spec.world_to_pixel(*obj.T_world_obj[:2, 3])
            label = f"{'↓' if entry['pose'] == 'upside_down' else '↑'} {100 * entry['peak_confidence']:.0f}%"
            axes[row, 1].text(u, v, label, color="cyan", ha="center", va="center", fontsize=9)
        for ax in axes[row]:
            ax.axis("off")
    fig.suptitle("Evo-NeRF D.3: top row of glasses upside down (↓), bottom upright (↑); peak confidence each")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
