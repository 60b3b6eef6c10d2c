"""NeRF depth accuracy on rendered glass: `evonerf nerf fit` on capture folders; prints one JSON object.

For each folder (rendered first with `evonerf scene render` when `--seeds` names scenes that are not
there yet): the median |0.9-transmittance depth error| on object and on table pixels of the held-out
views, the heightmap's median error over the objects' footprints, the fraction of the bare table
where it finds a surface (floaters), the fit's time, and whether the shipped Rad-Net's best grasp on
that heightmap is centred on an object (`radnet_on_object`; over all folders, the share of them). Each
object's own footprint and crest errors (`heightmap_objects`) are summed up by kind and how it rests
(`by_object`: the objects' count, the medians of their median signed errors and of their contrast in the views,
`datasets.contrast`), so a figure says which glasses it stands on and what the field could see them by.
Options after `--` go to `evonerf nerf fit` and `evonerf scene render` as they are
(`--nerf.tv-weight 0`, `--render.spp 64`), so each row of a comparison is one command.

    .venv/bin/python -m bench.depth --seeds 101 102 103 104 105 --work runs/depth [-- --nerf.steps 1000]
    .venv/bin/python -m bench.depth --captures runs/s3 runs/s4
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import sys
from pathlib import Path

FIGURES = (
    "depth_median_error_objects_m",
    "depth_median_error_table_m",
    "heightmap_median_error_footprints_m",
    "heightmap_floater_fraction",
    "psnr",
    "train_s",
)


def _cli(argv: list[str]) -> None:
    from evonerf.cli import main
    from evonerf.sim.decomposition import redirect_c_stdout

    # stdout carries the JSON alone: Python's prints and native loggers' (Mitsuba's) go to stderr
    with redirect_c_stdout(2), contextlib.redirect_stdout(sys.stderr):
        code = main(argv)
    if code != 0:
        raise SystemExit(f"failed: evonerf {' '.join(argv)}")


def _radnet_on_object(run: Path, folder: Path) -> float | None:
    """1.0 if the shipped Rad-Net's best grasp on a fit's heightmap (with the fit's config) is centred within a
    pixel of a true footprint, 0.0 if it lies off them or none is planned; None without the scene's meshes."""
    import numpy as np

    import configs
    import radnet
    from datasets.heightmap import FOOTPRINT_M, gt_heightmap
    from datasets.scene import Scene
    from evonerf.config import Config
    from evonerf.planners.learned import RadNetPlanner
    from radnet.heightmap import HeightmapSpec

    if not (folder / "scene.json").is_file():
        return None
    config = configs.resolve(Config, run / "config.yaml")
    spec = HeightmapSpec.from_config(config.heightmap)
    grasps, _ = RadNetPlanner.from_config(radnet.load(), config).plan(np.load(run / "heightmap.npy"), spec)
    if not grasps:
        return 0.0
    u, v = (int(round(float(a[0]))) for a in spec.world_to_pixel(np.array([grasps[0].x]), np.array([grasps[0].y])))
    footprint = gt_heightmap(Scene.load(folder), spec, config.nerf.depth_max_height_m) > FOOTPRINT_M
    return float(footprint[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2].any())


def _median_of(records: list[dict], figure: str) -> float | None:
    """Median of a figure over the records that have it (fits before `contrast` was measured lack it)."""
    values = [r[figure] for r in records if r.get(figure) is not None]
    return statistics.median(values) if values else None


def _split(overrides: list[str], prefixes: tuple[str, ...]) -> list[str]:
    """The `--section.name value` pairs whose section the command reads."""
    picked = []
    for flag, value in zip(overrides[::2], overrides[1::2], strict=True):
        if flag.lstrip("-").split(".")[0] in prefixes:
            picked += [flag, value]
    return picked


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="*", default=[], help="scene seeds to render (if absent) and fit")
    parser.add_argument("--captures", type=Path, nargs="*", default=[], help="capture folders to fit as they are")
    parser.add_argument("--work", type=Path, default=Path("runs/depth"), help="folder of the scenes and fits")
    parser.add_argument("--tag", default="default", help="name of this configuration's fit folders")
    parser.add_argument("--objects", type=int, default=3, help="objects per rendered scene")
    parser.add_argument("--views", type=int, default=24, help="views per rendered scene (the dataset's 24)")
    parser.add_argument("--steps", type=int, default=1000, help="NeRF steps per fit")
    parser.add_argument("overrides", nargs="*", help="after --: config options, e.g. --nerf.tv-weight 0")
    args = parser.parse_args()
    # `--seed` goes to the fit alone: a scene's seed is its name
    scene_options = _split(args.overrides, ("scene", "render", "trajectory"))
    fit_options = _split(args.overrides, ("nerf", "heightmap", "device", "seed"))
    folders = list(args.captures)
    for seed in args.seeds:
        folder = args.work / "scenes" / f"seed{seed}"
        if not (folder / "transforms.json").is_file():
            argv = ["scene", "render", "--out", str(folder), "--seed", str(seed), "--objects", str(args.objects)]
            _cli(argv + ["--views", str(args.views), "--no-progress", *scene_options])
        folders.append(folder)
    if not folders:
        parser.error("name --seeds or --captures")
    rows, objects = {}, {}
    for folder in folders:
        run = args.work / "fits" / args.tag / folder.name
        _cli(["nerf", "fit", str(folder), "--out", str(run), "--steps", str(args.steps), "--no-progress", *fit_options])
        metrics = json.loads((run / "metrics.json").read_text())
        rows[str(folder)] = {k: metrics.get(k) for k in FIGURES} | {"radnet_on_object": _radnet_on_object(run, folder)}
        rows[str(folder)]["heightmap_objects"] = metrics.get("heightmap_objects")
        rows[str(folder)]["camera_errors"] = metrics.get("camera_errors")
        for o in metrics.get("heightmap_objects") or []:
            objects.setdefault(f"{o['kind']} {o['resting']}", []).append(o)
    known = {k: [r[k] for r in rows.values() if r[k] is not None] for k in FIGURES}
    median = {k: statistics.median(values) if values else None for k, values in known.items()}
    aims = [r["radnet_on_object"] for r in rows.values() if r["radnet_on_object"] is not None]
    summary = {"tag": args.tag, "steps": args.steps, "overrides": args.overrides, "median": median}
    summary["radnet_on_object"] = sum(aims) / len(aims) if aims else None  # the share of scenes
    summary["by_object"] = {
        k: {"objects": len(group)} | {f: _median_of(group, f) for f in ("median_error_m", "crest_error_m", "contrast")}
        for k, group in sorted(objects.items())
    }
    print(json.dumps(summary | {"scenes": rows}, indent=1))


if __name__ == "__main__":
    main()
