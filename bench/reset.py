"""A reset on the loop's own table: how soon a removed object's ghost goes, and whether a neighbour stays; one JSON.

Declutter scene 0 of `--seed` (the table `evonerf declutter --seed S --objects N` clears first) is captured along
the full trajectory as an evolving NeRF's first pass is (a frame, then the clock's steps). Object `--remove` is then
taken off the table and its box reset (`reset_boxes`: its footprint and the margin); with `--keep`, a box over an
object that stays is reset too — a neighbour the removal box reaches into, at its worst. A second pass then captures
`--frames` frames, and at every `--every` of them the heightmap is scored: over the removed object's footprint (the
truth is the table there) the fraction of pixels over 1 cm high and the 90th percentile height, and the kept
object's median signed error over its footprint. One second pass runs for each `nerf.reset_frame_weight` in
`--weights`, from the same first pass (kept in `--state`, so a later run skips it).

    python -m bench.reset --seed 1 --remove 2 --keep 1 [--frames 16] [--weights 1 4 16] [--state runs/reset_s1.pt]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

import configs
from datasets.heightmap import FOOTPRINT_M, footprint_error, gt_heightmap, mesh_heightmap
from datasets.trajectory import capture_poses, intrinsics, view_poses
from evonerf.camera import Camera
from evonerf.config import Config
from evonerf.declutter.loop import _seed, reset_boxes, scene_seed, steps_per_frame
from evonerf.declutter.methods import NeRFPerception
from evonerf.declutter.table import SimTable
from evonerf.nerf.evolve import removal_box
from radnet.heightmap import HeightmapSpec

GHOST_M = 0.01
"""a pixel of the removed object's footprint reading higher than this is a ghost, metres"""


def _capture(perception, table, config, attempt: int, n_frames: int, seed: int, at_frames=(), score=None) -> None:
    """One pass as the loop's: a frame, then `steps_per_frame` steps; `score(k)` after the frames in `at_frames`."""
    rng = np.random.default_rng(_seed(seed, 0, "pass", attempt))
    K, t = intrinsics(config.trajectory), config.trajectory
    perception.begin_pass()
    for k, T_planned in enumerate(capture_poses(t)[:n_frames], 1):
        T_recorded, T_true = view_poses(T_planned, t, rng)
        perception.observe(table, Camera(K, T_true, t.width_px, t.height_px), T_recorded, int(rng.integers(2**31)))
        perception.train(steps_per_frame(config))
        if k in at_frames:
            score(k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1, help="the declutter run's seed (its scene 0)")
    parser.add_argument("--objects", type=int, default=3, help="objects on the table (`declutter --objects`)")
    parser.add_argument("--remove", type=int, required=True, help="object id taken off after the first pass")
    parser.add_argument("--keep", type=int, help="object id that stays, under a reset box of its own")
    parser.add_argument("--frames", type=int, default=16, help="frames of the second pass")
    parser.add_argument("--every", type=int, default=8, help="score the heightmap after every this many frames")
    parser.add_argument("--weights", type=float, nargs="+", default=[1.0, 4.0], help="nerf.reset_frame_weight values")
    parser.add_argument("--state", type=Path, help="the first pass's trainer state: read if there, else written")
    args = parser.parse_args()
    torch.set_num_threads(max(torch.get_num_threads(), 1))
    config = configs.resolve(Config, "cpu", {"seed": args.seed})
    spec = HeightmapSpec.from_config(config.heightmap)
    d = config.declutter
    table = SimTable(
        scene_seed(args.seed, 0), args.objects, config.scene, config.render, config.sim, config.grasps.gripper, d
    )
    objects = {o.object_id: o for o in table.scene().objects}
    for name, object_id in (("--remove", args.remove), ("--keep", args.keep)):
        if object_id is not None and object_id not in objects:
            parser.error(f"{name} {object_id}: the table holds {[(i, o.kind) for i, o in objects.items()]}")
    method_seed = _seed(args.seed, 0, "evonerf")
    first = NeRFPerception(config, spec, method_seed, evolving=True)
    if args.state is not None and args.state.is_file():
        first.begin_pass()
        first.trainer.load_state_dict(torch.load(args.state, weights_only=True))
    else:
        _capture(first, table, config, 0, len(capture_poses(config.trajectory)), args.seed)
        if args.state is not None:
            torch.save(first.trainer.state_dict(), args.state)
    state = first.trainer.state_dict()
    footprint = mesh_heightmap(objects[args.remove].world_mesh(), spec) > FOOTPRINT_M
    kept = None if args.keep is None else mesh_heightmap(objects[args.keep].world_mesh(), spec) > FOOTPRINT_M
    before = table.boxes()
    table.world.remove(args.remove)
    boxes = reset_boxes(before, table.boxes(), config, None)
    if args.keep is not None:
        boxes.append(removal_box(before[args.keep][:, :2], config.evolve))
    truth = gt_heightmap(table.scene(), spec)
    rows = []
    for weight in args.weights:
        variant = dataclasses.replace(config, nerf=dataclasses.replace(config.nerf, reset_frame_weight=weight))
        perception = NeRFPerception(variant, spec, method_seed, evolving=True)
        perception.begin_pass()
        # the weight acts only after the reset: the first pass is the same under any of them
        perception.trainer.load_state_dict(state | {"nerf": configs.to_dict(variant.nerf)})
        perception.after_grasp(None, True, boxes)

        def score(frames: int, perception=perception, weight=weight) -> None:
            heightmap = perception.heightmap(table)
            left = np.nan_to_num(heightmap, nan=0.0)[footprint]
            row = {
                "reset_frame_weight": weight,
                "frames": frames,
                "ghost_fraction": round(float(np.mean(left > GHOST_M)), 4),
                "ghost_p90_m": round(float(np.percentile(left, 90)), 4),
                "heightmap_error_m": round(footprint_error(heightmap, truth), 4),
            }
            if kept is not None:
                row["kept_error_m"] = round(float(np.median((np.nan_to_num(heightmap, nan=0.0) - truth)[kept])), 4)
            rows.append(row)

        _capture(
            perception, table, variant, 1, args.frames, args.seed, range(args.every, args.frames + 1, args.every), score
        )
    table.close()
    removed = objects[args.remove].kind
    kept_kind = None if args.keep is None else objects[args.keep].kind
    print(json.dumps({"seed": args.seed, "removed": removed, "kept": kept_kind, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
