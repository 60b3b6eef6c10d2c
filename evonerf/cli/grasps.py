"""`evonerf dataset grasps`: label one object with antipodal grasps and robust wrench resistance."""

from __future__ import annotations

import argparse
import io
import json
import time
from pathlib import Path

import numpy as np

import configs
from configs import InputError
from evonerf.config import Config

COMMAND = ("dataset", "grasps")
GROUP_HELP = "generate and inspect synthetic glass datasets"
HELP = "sample grasps on an object's stable poses and score them (grasps.npz, metrics.json, grasps.png)"
SECTIONS = ("grasps",)

MAX_POSES_SHOWN = 3
"""Stable poses drawn in the picture, most probable first."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from datasets.objects import GLASSWARE_KINDS

    parser.add_argument("--out", type=Path, required=True, help="run folder to write")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--kind",
        default="wineglass",
        choices=GLASSWARE_KINDS,
        help="procedural object kind, sampled with --seed (default wineglass)",
    )
    source.add_argument("--mesh", type=Path, help="an OBJ/STL/PLY mesh in metres instead of a procedural kind")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _picture(path: Path, mesh, labels) -> None:
    """Top and side views of the object on its most probable labelled poses, grasps coloured by quality."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    poses = labels.poses[:MAX_POSES_SHOWN]
    rows = max(len(poses), 1)
    fig, axes = plt.subplots(rows, 2, figsize=(10, 4.5 * rows), squeeze=False, layout="constrained")
    cmap = plt.get_cmap("viridis")
    for row, pose in enumerate(poses):
        tri = mesh.triangles @ pose.T_table_obj[:3, :3].T + pose.T_table_obj[:3, 3]
        grasps = pose.grasps.transformed(pose.T_table_obj)
        order = np.argsort(pose.quality, kind="stable")
        half = np.maximum(grasps.widths, 0.008)[order, None] / 2  # tiny pinches still show their axis
        ends = np.stack(
            [grasps.centers[order] - grasps.axes[order] * half, grasps.centers[order] + grasps.axes[order] * half],
            axis=1,
        )
        colours = cmap(pose.quality[order])
        for col, (i, j, name) in enumerate([(0, 1, "top view (x, y)"), (0, 2, "side view (x, z)")]):
            ax = axes[row, col]
            ax.add_collection(PolyCollection(tri[:, :, [i, j]], facecolor="0.85", edgecolor="none", alpha=0.25))
            ax.add_collection(LineCollection(ends[:, :, [i, j]], colors=colours, linewidths=1.2))
            ax.scatter(
                grasps.centers[order, i],
                grasps.centers[order, j],
                c=pose.quality[order],
                cmap=cmap,
                vmin=0,
                vmax=1,
                s=6,
                zorder=3,
            )
            ax.autoscale()
            ax.set_aspect("equal")
            ax.set_xlabel(f"{'xyz'[i]} (m)")
            ax.set_ylabel(f"{'xyz'[j]} (m)")
            ax.set_title(
                f"stable pose {pose.pose_index} (p = {pose.probability:.2f}), {len(grasps)} grasps: {name}", fontsize=9
            )
    if not poses:
        axes[0, 0].set_title("no stable pose has a reachable grasp")
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 1))
    fig.colorbar(mappable, ax=axes.ravel().tolist(), label="robust wrench resistance", shrink=0.8)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    configs.atomic_write(path, buffer.getvalue())


def run(args: argparse.Namespace, config: Config) -> None:
    from datasets.labels import label_object
    from datasets.objects import load_mesh, make_glassware
    from datasets.scene import resting_side, stable_poses

    rng = np.random.default_rng(config.seed)
    if args.mesh is not None:
        mesh, name = load_mesh(args.mesh), args.mesh.stem
    else:
        mesh, name = make_glassware(args.kind, rng), args.kind
    args.out.mkdir(parents=True, exist_ok=True)
    configs.save_yaml(config, args.out / "config.yaml")
    start = time.perf_counter()
    labels = label_object(mesh, rng, config.grasps, progress=not args.no_progress)
    seconds = time.perf_counter() - start
    if len(labels) == 0:
        n_poses = len(stable_poses(mesh, config.grasps.n_stable_poses)[0])
        raise InputError(
            f"{name}: none of its {n_poses} stable poses has a grasp the gripper reaches "
            f"(stroke {1000 * config.grasps.gripper.max_width_m:.0f} mm, extents "
            f"{' x '.join(f'{1000 * e:.0f}' for e in mesh.extents)} mm); try a wider gripper (--config panda)"
        )
    # Coverage: which stable poses have a vertical grasp, labelled as the planners execute it, that holds.
    top = label_object(mesh, rng, config.grasps, top_down_metres_per_px=config.heightmap.metres_per_px)
    top_by_pose = {p.pose_index: p.quality for p in top.poses}
    transforms, probabilities = stable_poses(mesh, config.grasps.n_stable_poses)
    top_down = [
        {
            "pose_index": i,
            "probability": round(float(probabilities[i]), 4),
            "resting": resting_side(T),
            "n_grasps": int(len(top_by_pose.get(i, []))),
            "n_holding": int(np.sum(top_by_pose.get(i, np.zeros(0)) >= config.grasps.min_quality)),
        }
        for i, T in enumerate(transforms)
    ]
    arrays = labels.arrays()
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    configs.atomic_write(args.out / "grasps.npz", buffer.getvalue())
    quality = arrays["quality"]
    metrics = {
        "object": name,
        "mass_kg": round(labels.mass_kg, 5),
        "n_grasps": int(len(quality)),
        "n_poses_labelled": len(labels.poses),
        "mean_quality": round(float(quality.mean()), 4) if len(quality) else 0.0,
        "fraction_quality_ge_0.5": round(float((quality >= 0.5).mean()), 4) if len(quality) else 0.0,
        "seconds": round(seconds, 2),
        "poses": [
            {
                "pose_index": p.pose_index,
                "probability": round(p.probability, 4),
                "n_grasps": len(p.grasps),
                "mean_quality": round(float(p.quality.mean()), 4),
            }
            for p in labels.poses
        ],
        "top_down": {
            "poses_covered": sum(p["n_holding"] > 0 for p in top_down),
            "poses": len(top_down),
            "probability_covered": round(sum(p["probability"] for p in top_down if p["n_holding"] > 0), 4),
            "by_pose": top_down,
        },
    }
    configs.atomic_write(args.out / "metrics.json", json.dumps(metrics, indent=1))
    _picture(args.out / "grasps.png", mesh, labels)
    print(
        f"{name}: {metrics['n_grasps']} grasps on {metrics['n_poses_labelled']} stable poses in {seconds:.1f} s, "
        f"mean quality {metrics['mean_quality']:.3f}"
    )
    covered = metrics["top_down"]
    sides = ", ".join(
        f"{side.replace('_', ' ')} {sum(p['n_holding'] > 0 for p in top_down if p['resting'] == side)}/"
        f"{sum(p['resting'] == side for p in top_down)}"
        for side in ("upright", "side", "upside_down")
    )
    print(
        f"  top-down: {covered['poses_covered']} of {covered['poses']} stable poses have a vertical grasp that holds "
        f"(quality >= {config.grasps.min_quality}; {sides}), {covered['probability_covered']:.0%} of the resting "
        "probability"
    )
    print(f"  {args.out / 'grasps.npz'}, {args.out / 'grasps.png'}")
