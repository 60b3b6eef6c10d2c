"""6-DoF detector speed on CPU: a scene's cloud, its candidates, the scorer's inference and training throughput.

Prints one JSON object: for one composed 3-object scene (seed `--seed`) seen by the cpu preset's 24 capture
views, `true_depth_s`, `fuse_s`, `candidates_s` (`sample_candidates`, collision check included), `candidates`,
`context_s`, `score_ms` (the scorer on every candidate), `plan_s` (the whole `SixDofPlanner.plan`) and
`train_candidates_per_s` (a training step at `sixdof.batch_size`, forward + backward + Adam) for the preset's
architecture and, beside it, for `--hidden` / `--points` alternatives.
Usage: .venv/bin/python -m bench.sixdof [--preset cpu|paper] [--seed N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np
import torch

import configs
from datasets.scene import compose_scene
from datasets.trajectory import capture_poses, intrinsics
from evonerf.camera import Camera
from evonerf.config import Config
from evonerf.planners.sixdof import SixDofPlanner
from evonerf.pointcloud import fuse_depths
from evonerf.rgbd import true_depth
from sixdof.candidates import context_points, sample_candidates
from sixdof.network import SixDofNet


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def train_candidates_per_s(config, steps: int = 5) -> float:
    """Candidates per second of a training step on random context points."""
    torch.manual_seed(0)
    net = SixDofNet(config).train()
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr)
    context = torch.randn(config.batch_size, config.n_context_points, 6)
    widths, target = torch.rand(config.batch_size) * 0.05, torch.rand(config.batch_size)

    def step():
        optimiser.zero_grad()
        torch.nn.functional.binary_cross_entropy_with_logits(net(context, widths), target).backward()
        optimiser.step()

    step()
    _, seconds = _timed(lambda: [step() for _ in range(steps)])
    return steps * config.batch_size / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hidden", default="64,128,256", help="comma-separated per-point widths to compare")
    parser.add_argument("--points", type=int, default=256, help="context points of the alternative")
    args = parser.parse_args()
    config = configs.resolve(Config, args.preset)
    t = config.trajectory
    rng = np.random.default_rng(args.seed)
    scene = compose_scene(config.scene, rng, n_objects=3)
    cameras = [Camera(intrinsics(t), T, t.width_px, t.height_px) for T in capture_poses(t)]
    depths, true_depth_s = _timed(lambda: [true_depth(scene, c) for c in cameras])
    cloud, fuse_s = _timed(lambda: fuse_depths(depths, cameras, config.cloud))
    candidates, candidates_s = _timed(lambda: sample_candidates(cloud, config.grasps.gripper, config.sixdof, rng))
    context, context_s = _timed(lambda: context_points(cloud, candidates, config.sixdof, rng))
    net = SixDofNet(config.sixdof).eval()
    with torch.no_grad():
        _, score_s = _timed(lambda: net(torch.from_numpy(context), torch.from_numpy(candidates.widths).float()))
    planner = SixDofPlanner(net, config.sixdof, config.grasps.gripper, args.seed)
    _, plan_s = _timed(lambda: planner.plan(cloud))
    alternative = dataclasses.replace(
        config.sixdof, hidden=tuple(int(w) for w in args.hidden.split(",")), n_context_points=args.points
    )
    result = {
        "preset": args.preset,
        "views": len(cameras),
        "cloud_points": len(cloud),
        "true_depth_s": round(true_depth_s, 3),
        "fuse_s": round(fuse_s, 3),
        "candidates": len(candidates),
        "candidates_s": round(candidates_s, 3),
        "context_s": round(context_s, 3),
        "score_ms": round(score_s * 1000, 1),
        "plan_s": round(plan_s, 3),
        "train_candidates_per_s": round(train_candidates_per_s(config.sixdof), 1),
        "alternative": {"hidden": alternative.hidden, "n_context_points": alternative.n_context_points},
        "alternative_train_candidates_per_s": round(train_candidates_per_s(alternative), 1),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
