"""Do the 6-DoF labels agree with the simulator? Labelled candidates of composed scenes executed in pybullet.

For each scene seed: the true-depth cloud of the capture views, `sample_candidates`, `label_candidates`; then up
to `--per-group` candidates of each label group are executed in a fresh `World` (pre-grasp, approach, close,
lift): `good` (quality ≥ 0.9), `low` (0 < quality < 0.5), `touching` (quality 0: the open hand touches a mesh),
`no_hold` (quality 0: clear, but no perturbation resists gravity). Prints one JSON object: per group, grasps
executed and lifted, and the simulator's reasons.
Usage: .venv/bin/python -m bench.sixdof_agreement [--seeds 0 1 2 3 4 5 6 7] [--per-group 4]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict

import numpy as np

import configs
from datasets.gripper import Gripper
from datasets.scene import compose_scene
from datasets.trajectory import capture_poses, intrinsics
from evonerf.camera import Camera
from evonerf.config import Config
from evonerf.pointcloud import fuse_depths
from evonerf.rgbd import true_depth
from evonerf.sim import World
from sixdof.candidates import sample_candidates
from sixdof.labels import label_candidates


def _touching(scene, candidates, config) -> np.ndarray:
    hand = Gripper(config.grasps.gripper)
    obstacles, bounds = scene.obstacles()
    opening = hand.opening(candidates.widths)
    return hand.collides(
        candidates.T_world_grasp, opening, obstacles, bounds, config.grasps.gripper.approach_distance_m
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    parser.add_argument("--per-group", type=int, default=4)
    parser.add_argument("--preset", default="cpu")
    args = parser.parse_args()
    config = configs.resolve(Config, args.preset)
    t = config.trajectory
    results: dict = defaultdict(lambda: {"executed": 0, "lifted": 0, "reasons": Counter()})
    for seed in args.seeds:
        rng = np.random.default_rng(seed)
        scene = compose_scene(config.scene, rng, n_objects=3)
        cameras = [Camera(intrinsics(t), T, t.width_px, t.height_px) for T in capture_poses(t)]
        cloud = fuse_depths([true_depth(scene, c) for c in cameras], cameras, config.cloud)
        candidates = sample_candidates(cloud, config.grasps.gripper, config.sixdof, rng)
        quality, _ = label_candidates(scene, candidates, config.grasps, rng)
        touching = _touching(scene, candidates, config)
        groups = {
            "good": quality >= 0.9,
            "low": (quality > 0) & (quality < 0.5),
            "touching": (quality == 0) & touching,
            "no_hold": (quality == 0) & ~touching,
        }
        for name, member in groups.items():
            index = np.nonzero(member)[0]
            for i in rng.choice(index, size=min(args.per_group, len(index)), replace=False):
                with World.from_scene(scene, config.sim, config.grasps.gripper) as world:
                    outcome = world.execute_grasp(candidates.grasp(int(i), float(quality[i])))
                cell = results[name]
                cell["executed"] += 1
                cell["lifted"] += bool(outcome.success)
                cell["reasons"][outcome.reason] += 1
    print(json.dumps({"seeds": args.seeds, **{k: {**v, "reasons": dict(v["reasons"])} for k, v in results.items()}}))


if __name__ == "__main__":
    main()
