"""Grasps planned on saved NeRF fits, executed in the simulator: the loop's grasp step without its NeRF training.

For each fit folder (`bench.depth` writes them: `WORK/fits/TAG/NAME`, its scene in `WORK/scenes/NAME`),
the heightmap is rendered again from the saved `field.pt` under today's rules, and two planners plan on it
with the fit's config: `radnet`, the shipped Rad-Net (or `--checkpoint`), and `labels`, the scene's best
ground-truth labels fitted to the same heightmap at whatever height the fit finds — the locations and angles
a perfect Rad-Net would pick, the bound a net trained on NeRF depth can reach. Each planner's `--k` best
grasps are executed in a fresh simulator holding the scene's objects (pre-grasp, approach, close, lift).
Both planners on the scene's ground-truth heightmap are the control. With a checkpoint that has a geometry head, a
third, `labels_net_height`, takes the labels' locations and angles at the pad height and width the net predicts.
`--dataset DIR` reads a staged dataset's test split instead (`datasets.stages`: each record's last NeRF state of each
pass, the meshes rebuilt from the library), with no NeRF to fit again. What each grasp's open jaws span is
read off both heightmaps: `on_fog` where no true surface stands there (the NeRF's alone),
`glass_read_low` where the true surface stands more than `LOW_M` above the NeRF's, `on_glass` otherwise.
Prints one JSON object: per planner and heightmap, grasps executed and lifted and the simulator's reasons
by span class; per fit, every grasp. About 2 s a grasp on 2 cores, and the labels of objects not yet in
`--label-cache`.

    .venv/bin/python -m bench.nerf_grasps --work runs/depth --tags default [--k 3] [--checkpoint CKPT] \
        [-- --grasps.fit.clearance-m 0.01]
    .venv/bin/python -m bench.nerf_grasps --dataset runs/datasets/staged_heldout [--checkpoint CKPT]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

from bench import config_overrides

LOW_M = 0.02
"""a true surface this far above the NeRF's in the jaws' span is glass the NeRF reads low (seen through), metres"""


SPANS = ("on_glass", "glass_read_low", "on_fog")
"""what the open jaws span, by the two heightmaps (see the module's text)"""


def _span(grasp, spec, height: np.ndarray) -> float:
    """The highest point of `height` (NaN: table) on the open jaws' line through the grasp centre, metres."""
    reach = grasp.width / 2 + 0.01
    s = np.linspace(-reach, reach, 41)
    u, v = spec.world_to_pixel(grasp.x + s * np.cos(grasp.theta), grasp.y + s * np.sin(grasp.theta))
    h, w = height.shape
    u, v = np.clip(np.round(u).astype(int), 0, w - 1), np.clip(np.round(v).astype(int), 0, h - 1)
    return float(np.nan_to_num(height[v, u], nan=0.0).max())


def _execute(scene, grasps, heightmap, truth, spec, config) -> list[dict]:
    from datasets.heightmap import FOOTPRINT_M
    from evonerf.sim import World

    rows = []
    for grasp in grasps:
        with World.from_scene(scene, config.sim, config.grasps.gripper) as world:
            outcome = world.execute_grasp(grasp)
        true_m, read_m = _span(grasp, spec, truth), _span(grasp, spec, heightmap)
        span = "on_fog" if true_m <= FOOTPRINT_M else "glass_read_low" if true_m - read_m > LOW_M else "on_glass"
        rows.append(
            dict(
                confidence=round(grasp.confidence, 3),
                z_m=round(grasp.z, 4),
                width_m=round(grasp.width, 4),
                reason=outcome.reason,
                collided_with=outcome.collided_with,
                collision_z_m=outcome.collision_z_m,
                span=span,
                span_true_m=round(true_m, 4),
                span_read_m=round(read_m, 4),
            )
        )
    return rows


def _fit(fit: Path, scene_dir: Path, k: int, overrides: dict, net, store) -> dict:
    import torch

    import configs
    from datasets.heightmap import gt_heightmap
    from datasets.scene import Scene
    from evonerf.config import Config
    from evonerf.nerf.config import NeRFConfig
    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.heightmap import HeightmapSpec

    config = configs.resolve(Config, fit / "config.yaml", overrides)
    spec = HeightmapSpec.from_config(config.heightmap)
    trainer = NeRFTrainer.load_field(fit / "field.pt")
    trainer.config = configs.from_dict(
        NeRFConfig, configs.merge(configs.to_dict(trainer.config), overrides.get("nerf", {}))
    )
    scene = Scene.load(scene_dir)
    truth = gt_heightmap(scene, spec, config.nerf.depth_max_height_m)
    planners = _planners(net, store, scene, k, config)
    with torch.no_grad():
        heightmaps = {"nerf": trainer.render_heightmap(spec.pixel_centres_world()), "gt": truth}
        return {
            f"{name}_{source}": _execute(scene, planner.plan(h, spec)[0][:k], h, truth, spec, config)
            for name, planner in planners.items()
            for source, h in heightmaps.items()
        }


def _planners(net, store, scene, k: int, config) -> dict:
    from evonerf.planners.label import LabelPlanner
    from evonerf.planners.learned import RadNetPlanner

    planners = {
        "radnet": RadNetPlanner.from_config(net, config),
        "labels": LabelPlanner(store, lambda: scene, k, config.grasps.min_quality, fit_tolerance_m=None),
    }
    if net.has_geometry:  # the labels' locations and angles at the height the net chooses
        planners["labels_net_height"] = LabelPlanner(store, lambda: scene, k, config.grasps.min_quality, height_net=net)
    return planners


def _dataset_stages(root: Path, k: int, overrides: dict, net, label_cache: Path) -> dict:
    """Each held-out record's last NeRF state of each pass (all its frames), planned on and executed."""
    import configs
    from configs import InputError
    from datasets.generate import GeneratorConfig
    from datasets.library import MeshLibrary, TopDownLabels
    from datasets.stages import removed_scene
    from evonerf.config import Config
    from radnet.heightmap import HeightmapSpec
    from train.dataset import PASS_AFTER_REMOVAL, read_index

    info = configs.from_dict(GeneratorConfig, configs.load_preset(root / "dataset.yaml")["config"])
    config = configs.resolve(Config, "cpu", configs.merge({"grasps": configs.to_dict(info.grasps)}, overrides))
    d = info.dataset
    library = MeshLibrary(tuple(info.scene.kinds), d.meshes_per_kind, d.test_meshes_per_kind, d.library_seed)
    spec = HeightmapSpec.from_config(info.heightmap)
    store = TopDownLabels(info.grasps, spec.metres_per_px, d.library_seed, label_cache)  # the dataset's own labels
    rows = {}
    entries = [e for e in read_index(root, "test") if e.stages]
    if not entries:
        raise InputError(f"{root}: no held-out record of a staged fit (made with --dataset.stage-every)")
    for entry in entries:
        with np.load(root / entry.file) as data:
            record = {key: data[key] for key in data.files}
        meta = json.loads(str(record["meta"]))
        scene = library.scene(meta["objects"])
        passes = record["stages_pass"].tolist()
        for i, pass_index in enumerate(passes):
            if i + 1 < len(passes) and passes[i + 1] == pass_index:
                continue  # not the last of its pass
            after = pass_index == PASS_AFTER_REMOVAL
            table = removed_scene(scene, int(record["removed_object_id"])) if after else scene
            if not table.objects:
                continue
            truth = record["heightmap_gt_after" if after else "heightmap_gt"]
            heightmaps = {"nerf": record["stages_heightmap_nerf"][i], "gt": truth}
            rows[f"{entry.id}/stage{i}"] = {
                f"{name}_{source}": _execute(table, planner.plan(h, spec)[0][:k], h, truth, spec, config)
                for name, planner in _planners(net, store, table, k, config).items()
                for source, h in heightmaps.items()
            }
    return rows


def main() -> None:
    import configs
    import radnet
    from datasets.library import TopDownLabels
    from evonerf.config import Config

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("runs/depth"), help="bench.depth's folder of scenes and fits")
    parser.add_argument("--tags", nargs="+", default=["default"], help="bench.depth tags whose fits to read")
    parser.add_argument("--k", type=int, default=3, help="best grasps executed per heightmap")
    parser.add_argument("--checkpoint", type=Path, default=None, help="Rad-Net checkpoint (default: the shipped one)")
    parser.add_argument("--label-cache", type=Path, default=Path("runs/labels"), help="where labels are kept")
    parser.add_argument("overrides", nargs="*", help="after --: config options, e.g. --grasps.fit.clearance-m 0.01")
    parser.add_argument(
        "--dataset", type=Path, default=None, help="a staged dataset's test split instead of bench.depth's fits"
    )
    args = parser.parse_args()
    overrides = config_overrides(args.overrides)
    net = radnet.load(args.checkpoint)
    config = configs.resolve(Config, "cpu", overrides)
    if args.dataset is not None:
        rows = _dataset_stages(args.dataset, args.k, overrides, net, args.label_cache)
    else:
        store = TopDownLabels(config.grasps, config.heightmap.metres_per_px, config.seed, args.label_cache)
        fits = [fit for tag in args.tags for fit in sorted((args.work / "fits" / tag).glob("*/field.pt"))]
        if not fits:
            parser.error(f"no fits (field.pt) under {args.work}/fits/{{{','.join(args.tags)}}}/")
        scenes = args.work / "scenes"
        rows = {str(f.parent): _fit(f.parent, scenes / f.parent.name, args.k, overrides, net, store) for f in fits}
    if not rows:
        parser.error("nothing to plan on: no fits, or no held-out record with an object")
    summary = {}
    for source in next(iter(rows.values())):
        grasps = [g for fit in rows.values() for g in fit[source]]
        spans = {span: Counter(g["reason"] for g in grasps if g["span"] == span) for span in SPANS}
        summary[source] = dict(
            executed=len(grasps),
            lifted=sum(g["reason"] == "success" for g in grasps),
            fits_planning_nothing=sum(not fit[source] for fit in rows.values()),
            reasons=dict(Counter(g["reason"] for g in grasps)),
            spans={span: dict(reasons) for span, reasons in spans.items()},
        )
    print(json.dumps({"k": args.k, "overrides": args.overrides, "summary": summary, "fits": rows}, indent=1))


if __name__ == "__main__":
    main()
