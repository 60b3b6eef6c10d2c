"""The evolving NeRF after a grasp: steps to recover with the reset, without it, and from scratch; one JSON object.

A rendered 3-object scene (Mitsuba, opaque `tape_dispenser` objects: rendered glass still trains to
fog on a CPU budget, see README) is captured along the cpu preset's trajectory and a NeRF trained on
it. Object 1 is then removed, `--new-views` new views are rendered, and three NeRFs go on training
until their top-down heightmap has recovered:

- reset: `reset_region` on `removal_box` of the removed object plus every box `detect_changes` finds,
  then the new frames;
- noreset: the new frames only;
- scratch: a fresh NeRF on the new frames.

Recovered means: the mean absolute heightmap error (NaN read as the table) against the new scene's
ground truth is at most the threshold both over the changed region (the removed object's footprint)
and over the rest. The threshold is max(`--threshold-m`, 1.25 × the converged NeRF's own error on the
old scene), so "recovered" means "as good as before the grasp". Images train at the true (noisy)
poses the views were rendered from, so pose refinement does not confound the comparison.

`--compare` also fits the old scene from scratch with the depth-rank loss (prior: `sim_distorted_gt`,
see evonerf/nerf/depth_prior.py) and reports object depth RMSE and steps/s beside the default.

    python -m bench.evolve --out runs/bench_evolve [--converge-steps 1000] [--max-steps 1000] [--compare]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import torch


def _clone(trainer):
    """A deep copy of a trainer (torch generators do not deep-copy; the state does)."""
    generator, trainer.generator = trainer.generator, None
    try:
        twin = copy.deepcopy(trainer)
    finally:
        trainer.generator = generator
    twin.generator = torch.Generator(device=trainer.device).set_state(generator.get_state())
    return twin


def _errors(heights: np.ndarray, gt: np.ndarray, changed: np.ndarray) -> tuple[float, float]:
    err = np.abs(np.nan_to_num(heights, nan=0.0) - gt)
    return float(err[changed].mean()), float(err[~changed].mean())


def _recover(trainer, spec, gt, changed, threshold, max_steps, every, progress):
    """Train in bursts of `every` until both errors are under `threshold`; the steps taken (None: never)."""
    curve = [(0, *_errors(trainer.render_heightmap(spec), gt, changed))]
    steps = None
    while curve[-1][0] < max_steps:
        trainer.train(every, progress=progress)
        curve.append((curve[-1][0] + every, *_errors(trainer.render_heightmap(spec), gt, changed)))
        if max(curve[-1][1:]) <= threshold:
            steps = curve[-1][0]
            break
    return steps, curve


def _object_depth_rmse(trainer, views) -> float:
    errs = []
    for view in views:
        on_object = view.mask > 0
        errs.append((trainer.render_depth(view.camera) - view.depth)[on_object])
    e = np.concatenate(errs)
    return float(np.sqrt(np.nanmean(e**2)))


def _pictures(out: Path, spec, panels: list[tuple[str, np.ndarray]], curves: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    extent = None
    fig, axes = plt.subplots(2, (len(panels) + 1) // 2, figsize=(3.2 * ((len(panels) + 1) // 2), 6.4), squeeze=False)
    for ax, (title, image) in zip(axes.ravel(), panels, strict=False):
        diff = title.startswith("|")
        shown = ax.imshow(image, cmap="magma" if diff else "viridis", vmin=0, vmax=0.08, extent=extent)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    fig.colorbar(shown, ax=axes.ravel().tolist(), shrink=0.6, label="height / error, m")
    fig.savefig(out / "evolve_heightmaps.png", dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, curve in curves.items():
        c = np.asarray(curve)
        ax.plot(c[:, 0], c[:, 1], label=f"{name}: changed region")
        ax.plot(c[:, 0], c[:, 2], "--", label=f"{name}: rest", color=ax.lines[-1].get_color())
    ax.set_xlabel("training steps after the grasp")
    ax.set_ylabel("heightmap mean |error|, m")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "evolve_recovery.png", dpi=100)
    plt.close(fig)


def main() -> None:
    import configs
    from datasets.heightmap import gt_heightmap
    from datasets.render import SceneRenderer, sample_look
    from datasets.scene import Scene, compose_scene
    from datasets.trajectory import capture_poses, intrinsics, perturb_pose
    from evonerf.camera import Camera
    from evonerf.config import Config
    from evonerf.nerf.depth_prior import SIM_PRIOR_NAME, distorted_gt_depth
    from evonerf.nerf.evolve import detect_changes, removal_box
    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.heightmap import HeightmapSpec

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the pictures and result.json")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--views", type=int, default=24, help="views of the first capture")
    parser.add_argument("--new-views", type=int, default=12, help="views captured after the grasp")
    parser.add_argument("--converge-steps", type=int, default=1000)
    parser.add_argument("--max-steps", type=int, default=1000, help="most steps after the grasp (scratch: twice)")
    parser.add_argument("--check-every", type=int, default=50)
    parser.add_argument("--threshold-m", type=float, default=0.01)
    parser.add_argument("--transmittance", type=float, help="read depth here instead of nerf.depth_transmittance")
    parser.add_argument("--heightmap-px", type=int, help="coarser heightmap (same area) for faster checks")
    parser.add_argument("--compare", action="store_true", help="also fit with the depth-rank loss")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    config = configs.resolve(Config, "cpu")
    if args.transmittance is not None:
        config.nerf = dataclasses.replace(config.nerf, depth_transmittance=args.transmittance)
    if args.heightmap_px is not None:
        side = config.heightmap.size_px * config.heightmap.metres_per_px
        config.heightmap = dataclasses.replace(
            config.heightmap, size_px=args.heightmap_px, metres_per_px=side / args.heightmap_px
        )
    rng = np.random.default_rng(args.seed)
    scene = compose_scene(dataclasses.replace(config.scene, kinds=("tape_dispenser",)), rng, n_objects=3)
    look = sample_look(scene, config.render, rng)
    spec = HeightmapSpec.from_config(config.heightmap)
    K = intrinsics(config.trajectory)
    w, h = config.trajectory.width_px, config.trajectory.height_px

    def capture(scene_now: Scene, n: int, offset: int):
        poses = capture_poses(dataclasses.replace(config.trajectory, n_views=n))
        renderer = SceneRenderer(scene_now, look, config.render)
        cams = [Camera(K, perturb_pose(T, config.trajectory, rng), w, h) for T in poses]
        return [renderer.render(c, args.seed * 1000 + offset + i) for i, c in enumerate(cams)]

    start = time.perf_counter()
    old_views = capture(scene, args.views, 0)
    removed = scene.objects[0]
    new_scene = Scene(scene.objects[1:], scene.seed)
    new_views = capture(new_scene, args.new_views, 500)
    render_s = time.perf_counter() - start
    gt_old, gt_new = gt_heightmap(scene, spec), gt_heightmap(new_scene, spec)
    changed = np.abs(gt_old - gt_new) > 1e-4

    trainer = NeRFTrainer(config.nerf, seed=args.seed)
    for view in old_views:
        trainer.add_frame(view.rgb, view.camera.T_world_cam, view.camera.K)
    t0 = time.perf_counter()
    trainer.train(args.converge_steps, progress=args.progress)
    steps_per_s = args.converge_steps / (time.perf_counter() - t0)
    before = trainer.render_heightmap(spec)
    converged_error = float(np.abs(np.nan_to_num(before, nan=0.0) - gt_old).mean())
    threshold = max(args.threshold_m, 1.25 * converged_error)

    result: dict = {
        "scene": "rendered (Mitsuba), 3 tape_dispenser objects, object 1 removed",
        "preset": "cpu",
        "depth_transmittance": config.nerf.depth_transmittance,
        "heightmap_px": config.heightmap.size_px,
        "views_before": args.views,
        "views_after": args.new_views,
        "converge_steps": args.converge_steps,
        "converged_heightmap_mae_m": converged_error,
        "recovery_threshold_m": threshold,
        "recovery_rule": "mean |heightmap error| (NaN = table) ≤ threshold on the changed region and on the rest",
        "steps_per_s": steps_per_s,
        "render_s": render_s,
    }
    images = [v.rgb for v in new_views]
    cameras = [v.camera for v in new_views]
    finals, curves = {}, {}
    for name in ("reset", "noreset", "scratch"):
        if name == "scratch":
            run = NeRFTrainer(config.nerf, seed=args.seed + 1)
        else:
            run = _clone(trainer)
        if name == "reset":
            boxes = [removal_box(removed.world_mesh().vertices[:, :2], config.evolve)]
            changes = detect_changes(run, images, cameras, spec, config.evolve)
            boxes += changes.boxes
            for box in boxes:
                run.reset_region(*box)
            result["reset_boxes"] = len(boxes)
            result["detected_change_boxes"] = len(changes.boxes)
            result["detected_changed_fraction_of_true_change"] = float(changes.changed_xy[changed].mean())
            result["detected_changed_cells_outside_true_change"] = int((changes.changed_xy & ~changed).sum())
        for view in new_views:
            run.add_frame(view.rgb, view.camera.T_world_cam, view.camera.K)
        limit = 2 * args.max_steps if name == "scratch" else args.max_steps
        steps, curve = _recover(run, spec, gt_new, changed, threshold, limit, args.check_every, args.progress)
        result[f"steps_to_recover_{name}"] = steps
        result[f"final_error_changed_m_{name}"], result[f"final_error_rest_m_{name}"] = curve[-1][1:]
        finals[name] = run.render_heightmap(spec)
        curves[name] = curve
    result["curves"] = {k: [list(map(float, c)) for c in v] for k, v in curves.items()}

    panels = [("ground truth before", gt_old), ("NeRF before (converged)", before), ("ground truth after", gt_new)]
    for name in ("reset", "noreset", "scratch"):
        panels.append((f"NeRF after, {name}", finals[name]))
        panels.append((f"|{name} − truth after|", np.abs(np.nan_to_num(finals[name], nan=0.0) - gt_new)))
    _pictures(args.out, spec, panels, curves)

    if args.compare:
        held = old_views[::8]
        variants = {"default": config.nerf, "depth_rank": dataclasses.replace(config.nerf, depth_rank_weight=1.0)}
        result["depth_prior"] = SIM_PRIOR_NAME
        prior_rng = np.random.default_rng(args.seed + 7)
        for name, nerf_config in variants.items():
            fit = NeRFTrainer(nerf_config, seed=args.seed)
            for i, view in enumerate(old_views):
                if i % 8:
                    prior = distorted_gt_depth(view.depth, prior_rng) if name == "depth_rank" else None
                    fit.add_frame(view.rgb, view.camera.T_world_cam, view.camera.K, relative_depth=prior)
            t0 = time.perf_counter()
            fit.train(args.converge_steps, progress=args.progress)
            result[f"compare_{name}_steps_per_s"] = args.converge_steps / (time.perf_counter() - t0)
            result[f"compare_{name}_object_depth_rmse_m"] = _object_depth_rmse(fit, held)
    (args.out / "result.json").write_text(json.dumps(result, indent=1))
    print(json.dumps({k: v for k, v in result.items() if k != "curves"}))


if __name__ == "__main__":
    main()
