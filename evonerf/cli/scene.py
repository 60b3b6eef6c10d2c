"""`evonerf scene render`: a photoreal glass scene with ground truth, in the captured-scene format."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import configs
from evonerf.config import Config

COMMAND = ("scene", "render")
GROUP_HELP = "render synthetic glass scenes"
HELP = "compose a glass scene and render it along the capture trajectory (RGB, depth, masks, transforms.json)"
SECTIONS = ("scene", "trajectory", "render")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="scene folder to write")
    parser.add_argument("--objects", type=int, help="number of objects (default: uniform in scene.n-objects-min..max)")
    parser.add_argument("--views", type=int, help="number of views (sets trajectory.n-views or trajectory.arc-views)")
    parser.add_argument(
        "--objects-dir",
        type=Path,
        help="a folder of OBJ/STL/PLY meshes (metres) to use instead of procedural glassware",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace, config: Config) -> None:
    from datasets.capture import capture_scene
    from datasets.objects import load_objects_dir

    if args.views is not None:
        if args.views < 2:
            raise configs.InputError(f"--views must be at least 2, got {args.views}")
        field = "n_views" if config.trajectory.kind == "evonerf" else "arc_views"
        setattr(config.trajectory, field, args.views)
    meshes = load_objects_dir(args.objects_dir) if args.objects_dir else None
    configs.save_yaml(config, args.out / "config.yaml")
    scene, views = capture_scene(
        args.out,
        config.seed,
        config.scene,
        config.trajectory,
        config.render,
        n_objects=args.objects,
        meshes=meshes,
        progress=not args.no_progress,
    )
    kinds = [o.kind for o in scene.objects]
    summary = {"objects": kinds, "views": len(views), "folder": str(args.out)}
    configs.atomic_write(args.out / "metrics.json", json.dumps(summary, indent=1))
    print(f"rendered {len(views)} views of {len(kinds)} objects ({', '.join(kinds)}) into {args.out}")
    print(f"  pictures: {args.out / 'contact_sheet.png'}; frames: {args.out / 'transforms.json'}")
