"""`evonerf declutter`: clear simulated tables with Evo-NeRF and its baselines; records, tables, charts, pictures."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
from pathlib import Path

from evonerf.config import Config

COMMAND = ("declutter",)
GROUP_HELP = ""
HELP = "sequential decluttering in simulation: evolving NeRF + Rad-Net against its baselines (resumable)"
SECTIONS = (
    "declutter",
    "scene",
    "trajectory",
    "render",
    "sim",
    "grasps",
    "nerf",
    "heightmap",
    "predict",
    "planner",
    "rgbd",
    "cloud",
    "sixdof",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        help="run folder to write (an existing one resumes, with the same options or more --scenes)",
    )
    parser.add_argument(
        "--methods",
        help="comma-separated: evonerf,scratch,analytic,oracle,label,rgbd,sixdof,sixdof_gt,sixdof_rgbd",
    )
    parser.add_argument("--captures", help="comma-separated capture modes: early,full")
    parser.add_argument("--scenes", type=int, help="number of scenes (declutter.n-scenes)")
    parser.add_argument("--objects", type=int, help="objects per scene (declutter.n-objects)")
    parser.add_argument(
        "--protocol", choices=("evonerf", "vgn"), help="evonerf: one attempt per object; vgn: until clear or 2 failures"
    )
    parser.add_argument(
        "--scene-type", choices=("packed", "pile"), help="packed (stable poses, apart) or pile (dropped)"
    )
    parser.add_argument(
        "--objects-dir", type=Path, help="a folder of OBJ/STL/PLY meshes (metres) instead of procedural glassware"
    )
    parser.add_argument("--checkpoint", type=Path, help="Rad-Net checkpoint (default: the one shipped with radnet)")
    parser.add_argument(
        "--d3", action="store_true", help="run Evo-NeRF D.3's check instead: 3 upright and 3 upside-down glasses"
    )
    parser.add_argument(
        "--service",
        help="run the evonerf method through a service: its URL, or 'local' to start one on a free loopback port",
    )
    parser.add_argument("--token", help="the service's token, if it has one")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def load_radnet(path: Path | None, device: str = "cpu"):
    """The Rad-Net of `path`, or the shipped checkpoint (`radnet.load()` names it when it is missing)."""
    import radnet

    return radnet.load(path, map_location=device)


@contextlib.contextmanager
def _service(args: argparse.Namespace):
    """The client of --service (a local one started and stopped around the run), or None."""
    if args.service is None:
        yield None
        return
    from evonerf.client import Client
    from evonerf.declutter.remote import LocalService

    logging.getLogger("httpx").setLevel(logging.WARNING)  # not a line a request
    if args.service != "local":
        client = Client(args.service, args.token)
        client.health()  # an unreachable service fails before the first round
        yield client
        return
    with LocalService(args.out / "service", args.checkpoint, args.preset) as local:
        yield Client(local.url)


def _apply_arguments(args: argparse.Namespace, config: Config) -> None:
    c = config.declutter
    if args.methods is not None:
        c.methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if args.captures is not None:
        c.captures = tuple(m.strip() for m in args.captures.split(",") if m.strip())
    for name, field in (
        ("scenes", "n_scenes"),
        ("objects", "n_objects"),
        ("protocol", "protocol"),
        ("scene_type", "scene_type"),
    ):
        if getattr(args, name) is not None:
            setattr(c, field, getattr(args, name))


def run(args: argparse.Namespace, config: Config) -> None:
    import torch

    from datasets.objects import load_objects_dir
    from evonerf.declutter.config import METHODS
    from evonerf.declutter.run import plan_rounds, run_declutter

    torch.set_num_threads(max(torch.get_num_threads(), 1))
    _apply_arguments(args, config)
    meshes = load_objects_dir(args.objects_dir) if args.objects_dir is not None else None
    if args.d3:
        from evonerf.declutter.d3 import run_d3

        result = run_d3(config, load_radnet(args.checkpoint, config.device), args.out, progress=not args.no_progress)
        print(json.dumps(result["peaks"], indent=1))
        print(f"picture: {args.out / 'd3.png'}; results: {args.out / 'd3.json'}")
        return
    plan_rounds(config)  # bad methods or counts fail before the checkpoint loads
    net = load_radnet(args.checkpoint, config.device)
    with _service(args) as client:
        summary = run_declutter(config, net, args.out, meshes, args.preset, not args.no_progress, client)
    print((args.out / "summary.md").read_text())
    print("Cells are successes / grasps executed (Table 1) and objects cleared (Table 2). The methods:")
    for method in summary:
        print(f"  {method}: {METHODS[method]}")
    if "label" in summary and len(summary) > 1:
        print("  (label is the upper bound: how far below it a method lies is what perception and Rad-Net cost.)")
    for method, m in summary.items():
        print(
            f"{method}: success {m['success_rate'] if m['success_rate'] is None else round(m['success_rate'], 3)}, "
            f"cleared {round(m['cleared_rate'], 3)}, {m['grasps']} grasps executed, {m['no_grasp']} attempts without "
            f"a grasp, coverage {round(m['coverage'], 3)}"
            + (f" (6-DoF {round(m['coverage_sixdof'], 3)})" if "coverage_sixdof" in m else "")
            + f", {m['mean_frames_captured']} frames/grasp"
        )
    print(f"records: {args.out / 'grasps.jsonl'}, {args.out / 'rounds.jsonl'}; metrics: {args.out / 'metrics.json'}")
    print(f"pictures: {args.out / 'rates.png'} and {args.out / 'grasps'}/*.png")
