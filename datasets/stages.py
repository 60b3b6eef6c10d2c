"""NeRF heightmaps at the capture stages the decluttering loop plans on, many from one incremental fit.

Frames arrive along the trajectory as in `evonerf declutter`: each is added and followed by
`dataset.steps_per_frame` NeRF steps, and a heightmap is kept every `dataset.stage_every` frames and after the
last. Then one object is taken away, as a grasp would take it, the NeRF's cells over it are reset
(`removal_box`, `NeRFTrainer.reset_region`: the occupancy-masked reset) and the first `dataset.reset_frames`
frames of the changed table's next pass come in, with a heightmap at each of its stages.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from datasets.scene import Scene

__all__ = ["Stage", "stage_frames", "removed_scene", "staged_heightmaps"]

PASS_COMPOSED = 0
"""`Stage.pass_index` of the table as composed"""
PASS_AFTER_REMOVAL = 1
"""`Stage.pass_index` of the table after one object was taken away"""


@dataclass
class Stage:
    """One NeRF state the loop could plan on."""

    pass_index: int
    """PASS_COMPOSED or PASS_AFTER_REMOVAL: which table the heightmap shows"""
    frames: int
    """frames of this pass the NeRF had trained on"""
    frames_held: int
    """frames in all (an evolving NeRF's second pass keeps the first one's)"""
    steps: int
    """NeRF steps taken in all"""
    heightmap_m: np.ndarray
    """(H, W) float32 0.9-transmittance heights, NaN = no surface"""


def stage_frames(n_frames: int, every: int) -> list[int]:
    """Frame counts after which a heightmap is kept: every `every` frames and the last (`every` < 1: the last)."""
    stages = list(range(every, n_frames, every)) if every > 0 else []
    return stages + [n_frames] if n_frames > 0 else stages


def removed_scene(scene: Scene, object_id: int) -> Scene:
    """The scene without object `object_id`, the others where they stood (a clean grasp disturbs nothing)."""
    return Scene([o for o in scene.objects if o.object_id != object_id], scene.seed)


def _footprint_xy(scene: Scene, object_id: int) -> np.ndarray:
    obj = next(o for o in scene.objects if o.object_id == object_id)
    return obj.world_mesh().vertices[:, :2]


def staged_heightmaps(scene: Scene, look, config, render_rng: np.random.Generator, seed: int, removed_id: int | None):
    """Fit one NeRF incrementally along the capture and keep a heightmap at each stage.

    Args:
        scene: the composed scene.
        look: its sampled lights and materials (`datasets.render.sample_look`).
        config: a `datasets.generate.GeneratorConfig` (sections dataset, trajectory, render, nerf, heightmap,
            evolve, device).
        render_rng: draws the view noise and render seeds of both passes.
        seed: the NeRF's seed.
        removed_id: the object taken away before the second pass; None: no second pass.

    Returns:
        the stages in order, the first pass's views (for the record's preview), and the seconds spent
        rendering and fitting (`{"render": s, "nerf": s}`).
    """
    from datasets.capture import render_capture
    from evonerf.nerf.evolve import removal_box
    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.heightmap import HeightmapSpec

    d = config.dataset
    grid = HeightmapSpec.from_config(config.heightmap).pixel_centres_world()
    trajectory = dataclasses.replace(config.trajectory, n_views=d.n_views)
    trainer = NeRFTrainer(config.nerf, device=config.device, seed=seed)
    stages: list[Stage] = []
    seconds = {"render": 0.0, "nerf": 0.0}

    def capture(table: Scene, pass_index: int, n_frames: int | None):
        start = time.perf_counter()
        views, recorded = render_capture(table, look, trajectory, config.render, render_rng, False, n_frames)
        seconds["render"] += time.perf_counter() - start
        start = time.perf_counter()
        keep = set(stage_frames(len(views), d.stage_every))
        for frame, (view, T_world_cam) in enumerate(zip(views, recorded), start=1):
            trainer.add_frame(view.rgb, T_world_cam, view.camera.K)
            trainer.train(d.steps_per_frame)
            if frame in keep:
                heightmap = trainer.render_heightmap(grid)
                stages.append(Stage(pass_index, frame, trainer.n_frames, trainer.step, heightmap))
        seconds["nerf"] += time.perf_counter() - start
        return views

    views = capture(scene, PASS_COMPOSED, None)
    if removed_id is not None and d.reset_frames > 0:
        trainer.reset_region(*removal_box(_footprint_xy(scene, removed_id), config.evolve))
        capture(removed_scene(scene, removed_id), PASS_AFTER_REMOVAL, d.reset_frames)
    return stages, views, {k: round(v, 4) for k, v in seconds.items()}
