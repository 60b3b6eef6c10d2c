"""A captured scene made in simulation: compose, render along the trajectory, write the folder.

The folder is the captured-scene format of DESIGN.md: `transforms.json` with the recorded
poses (what the robot believes), images rendered from the true poses (recorded plus the arm's pose
error, kept in each frame's `T_world_cam_true`), `depth/`, `masks/`, `scene.json` and `contact_sheet.png`.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

import cv2
import numpy as np
import trimesh
from tqdm import tqdm

from configs import atomic_write
from datasets.render import RenderConfig, SceneRenderer, View, sample_look
from datasets.scene import Scene, SceneConfig, compose_scene
from datasets.trajectory import TrajectoryConfig, capture_poses, intrinsics, view_poses
from evonerf.camera import OPENGL_FROM_OPENCV, Camera, Capture, Frame, write_capture

__all__ = ["capture_scene", "render_capture", "write_views", "contact_sheet"]

log = logging.getLogger(__name__)


def _png(path: Path, image: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path}")
    atomic_write(path, data.tobytes())


def write_views(folder: Path, views: list[View], clean_poses: list[np.ndarray]) -> Capture:
    """Write images, depth and masks of `views` and a `transforms.json` holding the clean poses."""
    folder = Path(folder)
    for sub in ("images", "depth", "masks"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    frames = []
    for i, (view, T_clean) in enumerate(zip(views, clean_poses)):
        name = f"{i:04d}"
        rgb8 = np.rint(np.clip(view.rgb, 0, 1) * 255).astype(np.uint8)
        _png(folder / "images" / f"{name}.png", cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR))
        _png(folder / "masks" / f"{name}.png", view.mask)
        buffer = io.BytesIO()
        np.save(buffer, view.depth.astype(np.float32))
        atomic_write(folder / "depth" / f"{name}.npy", buffer.getvalue())
        true_pose_gl = (view.camera.T_world_cam @ OPENGL_FROM_OPENCV).tolist()
        frames.append(
            Frame(
                f"images/{name}.png",
                T_clean,
                f"depth/{name}.npy",
                f"masks/{name}.png",
                {"T_world_cam_true": true_pose_gl},
            )
        )
    camera = views[0].camera
    capture = Capture(camera.K, camera.width, camera.height, frames)
    write_capture(folder, capture)
    return capture


def contact_sheet(views: list[View], path: Path, max_views: int = 6) -> None:
    """A picture of a few views: RGB, depth and masks in three rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = np.linspace(0, len(views) - 1, min(max_views, len(views))).round().astype(int)
    fig, axes = plt.subplots(3, len(picks), figsize=(2.6 * len(picks), 5.2), squeeze=False)
    depths = np.concatenate([views[i].depth.ravel() for i in picks])
    vmax = float(np.nanpercentile(depths, 99)) if np.isfinite(depths).any() else 1.0
    for col, i in enumerate(picks):
        view = views[i]
        axes[0, col].imshow(view.rgb)
        axes[0, col].set_title(f"view {i}", fontsize=9)
        axes[1, col].imshow(view.depth, cmap="viridis", vmin=0, vmax=vmax)
        axes[2, col].imshow(np.ma.masked_equal(view.mask, 0), cmap="tab10", vmin=0, vmax=9, interpolation="nearest")
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0, 0].set_ylabel("RGB")
    axes[1, 0].set_ylabel(f"z-depth (0–{vmax:.2f} m)")
    axes[2, 0].set_ylabel("object id")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def render_capture(
    scene: Scene,
    look,
    trajectory: TrajectoryConfig,
    render: RenderConfig,
    rng: np.random.Generator,
    progress: bool = True,
    n_frames: int | None = None,
) -> tuple[list[View], list[np.ndarray]]:
    """Render `scene` along the trajectory (its first `n_frames` views; None: all of them); returns the views (at
    their true poses) and the recorded poses."""
    K = intrinsics(trajectory)
    planned = capture_poses(trajectory)[:n_frames]
    recorded, true = zip(*(view_poses(T, trajectory, rng) for T in planned), strict=True)
    cameras = [Camera(K, T, trajectory.width_px, trajectory.height_px) for T in true]
    render_seed = int(rng.integers(2**31))
    renderer = SceneRenderer(scene, look, render)
    views = [
        renderer.render(camera, render_seed + i)
        for i, camera in enumerate(tqdm(cameras, desc="render", unit="view", disable=not progress, leave=False))
    ]
    return views, list(recorded)


def capture_scene(
    out: Path,
    seed: int,
    scene_config: SceneConfig,
    trajectory: TrajectoryConfig,
    render: RenderConfig,
    n_objects: int | None = None,
    meshes: dict[str, trimesh.Trimesh] | None = None,
    progress: bool = True,
) -> tuple[Scene, list[View]]:
    """Compose a scene from `seed`, render it along the trajectory with pose noise and write the folder."""
    rng = np.random.default_rng(seed)
    scene = compose_scene(scene_config, rng, meshes=meshes, n_objects=n_objects)
    scene.seed = seed
    look = sample_look(scene, render, rng)
    views, recorded = render_capture(scene, look, trajectory, render, rng, progress)
    out = Path(out)
    write_views(out, views, recorded)
    scene.save(out, extra={"look": look.to_json()})
    contact_sheet(views, out / "contact_sheet.png")
    return scene, views
