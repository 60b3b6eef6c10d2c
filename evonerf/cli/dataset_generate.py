"""`evonerf dataset generate`: the synthetic glass dataset Rad-Net trains on, resumable."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import configs
from evonerf.config import Config

COMMAND = ("dataset", "generate")
GROUP_HELP = "generate and inspect synthetic glass datasets"
HELP = "generate scenes with NeRF and ground-truth heightmaps and grasp labels (rerun the same command to resume)"
SECTIONS = ("dataset", "scene", "grasps", "trajectory", "render", "nerf", "heightmap", "cloud", "sixdof")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenes", type=int, required=True, help="number of scenes in the dataset")
    parser.add_argument("--out", type=Path, required=True, help="dataset folder (created, or resumed if it exists)")
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="local worker processes, each running one scene (default: one per CPU core)",
    )
    parser.add_argument(
        "--backend", choices=("local", "ray"), default="local", help="run scenes on local processes or on Ray"
    )
    parser.add_argument("--address", help="Ray cluster address (default: start a local Ray instance)")
    parser.add_argument(
        "--objects-dir", type=Path, help="a folder of OBJ/STL/PLY meshes (metres) instead of procedural glassware"
    )
    parser.add_argument(
        "--depth-source", choices=("nerf", "gt"), help="gt: ground-truth heightmaps only (sets dataset.depth-source)"
    )
    parser.add_argument("--retry-failed", action="store_true", help="redo scenes recorded as failed")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace, config: Config) -> None:
    from datasets.generate import generate

    if args.depth_source:
        config.dataset.depth_source = args.depth_source
    if args.workers < 1:
        raise configs.InputError(f"--workers must be at least 1, got {args.workers}")
    stats = generate(
        args.out,
        args.scenes,
        config,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        retry_failed=args.retry_failed,
        objects_dir=args.objects_dir,
        progress=not args.no_progress,
    )
    configs.atomic_write(args.out / "metrics.json", json.dumps(stats, indent=1))
    counts = stats["counts"]
    print(
        f"{counts['ok']} scenes complete ({stats['splits']['train']} train, {stats['splits']['test']} test), "
        f"{counts['failed']} failed, in {args.out}"
    )
    print(f"  seconds per stage: {stats['seconds_per_stage']}")
    print(f"  look at one: evonerf dataset show {args.out} --scene 0 --out {args.out / 'scene_0.png'}")
