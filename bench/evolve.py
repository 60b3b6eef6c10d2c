"""The evolving NeRF after a grasp: steps to recover with the reset, without it, and from scratch; one JSON object.

A rendered 3-object scene (Mitsuba, opaque `tape_dispenser` objects: rendered glass still trains to
fog on a CPU budget, see README) is captured along the cpu preset's trajectory and a NeRF trained on
it. Object 1 is then removed, `--new-views` new views are rendered, and three NeRFs go on training
until their top-down heightmap has recovered:

- reset: `reset_region` on `removal_box` of the removed object plus every box `detect_changes` finds,
  then the new frames;
- noreset: the new frames only;
- scratch: a fresh NeRF on the new frames.

Every variant trains the whole horizon (`--max-steps`; scratch twice that), and its steps to recover
are those after which it stays recovered to the end, so a ghost that fades and returns is caught.
Recovered means: the mean absolute heightmap error (NaN read as the table) against the new scene's
ground truth is at most the threshold over each of three regions: the changed region (the removed
object's footprint), the objects that stay, and the rest of the table. The threshold is
max(`--threshold-m`, 1.25 × the converged NeRF's worst region error on the old scene), so
"recovered" means "as good as before the grasp". Images train at the true (noisy) poses the views
were rendered from, so pose refinement does not confound the comparison.

The `compare` part fits the old scene from scratch (every 8th view held out) with the default
NeRF, with the depth-rank loss (prior: `sim_distorted_gt`, see evonerf/nerf/depth_prior.py) and
with the proposal sampler (at the preset's sparsity weight and at 0.03), and reports object depth
RMSE and median absolute error on the held-out views, and steps/s.

    python -m bench.evolve --out runs/bench_evolve [--parts recovery,compare] [--converge-steps 1000]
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


REGIONS = ("changed", "staying", "table")
"""Where recovery is scored: the removed object's footprint, the objects that stay, the rest of the table."""


def _regions(gt_old: np.ndarray, gt_new: np.ndarray) -> list[np.ndarray]:
    changed = np.abs(gt_old - gt_new) > 1e-4
    staying = (gt_new > 1e-3) & ~changed
    return [changed, staying, ~changed & ~staying]


def _errors(heights: np.ndarray, gt: np.ndarray, regions: list[np.ndarray]) -> tuple[float, ...]:
    """Mean |height error| (NaN read as the table) over each region of `REGIONS`."""
    err = np.abs(np.nan_to_num(heights, nan=0.0) - gt)
    return tuple(float(err[region].mean()) for region in regions)


def _recover(trainer, spec, gt, regions, threshold, max_steps, every, progress):
    """Train `max_steps` in bursts of `every`, scoring the heightmap after each burst.

    Returns the steps after which every region's error stayed under `threshold` to the end (None: it
    never settled there; a ghost that fades and comes back counts from its last return), and the curve.
    """
    curve = [(0, *_errors(trainer.render_heightmap(spec.pixel_centres_world()), gt, regions))]
    while curve[-1][0] < max_steps:
        trainer.train(every, progress=progress)
        curve.append(
            (curve[-1][0] + every, *_errors(trainer.render_heightmap(spec.pixel_centres_world()), gt, regions))
        )
    steps = None
    for step, *errors in reversed(curve):
        if max(errors) > threshold:
            break
        steps = step
    return steps, curve


def _object_depth_errors(trainer, views) -> tuple[float, float]:
    """RMSE and median of |rendered − true| z-depth over the objects' pixels of `views` (NaN renders skipped)."""
    errs = np.concatenate([(trainer.render_depth(v.camera) - v.depth)[v.mask > 0] for v in views])
    return float(np.sqrt(np.nanmean(errs**2))), float(np.nanmedian(np.abs(errs)))


def _pictures(out: Path, panels: list[tuple[str, np.ndarray]], curves: dict, threshold: float) -> None:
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
    fig, axes = plt.subplots(1, len(REGIONS), figsize=(4 * len(REGIONS), 3.6), sharey=True)
    for k, (ax, region) in enumerate(zip(axes, REGIONS, strict=True)):
        for name, curve in curves.items():
            c = np.asarray(curve)
            ax.plot(c[:, 0], c[:, 1 + k], label=name)
        ax.axhline(threshold, color="grey", ls=":", label="threshold")
        ax.set_title(region, fontsize=10)
        ax.set_xlabel("training steps after the grasp")
    axes[0].set_ylabel("heightmap mean |error|, m")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "evolve_recovery.png", dpi=100)
    plt.close(fig)


def _setup(args):
    """The cpu config (with the CLI's changes), the scene before and after the grasp, and their captures."""
    import configs
    from datasets.render import SceneRenderer, sample_look
    from datasets.scene import Scene, compose_scene
    from datasets.trajectory import capture_poses, intrinsics, view_poses
    from evonerf.camera import Camera
    from evonerf.config import Config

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
    K = intrinsics(config.trajectory)
    w, h = config.trajectory.width_px, config.trajectory.height_px

    def capture(scene_now: Scene, n: int, offset: int):
        poses = capture_poses(dataclasses.replace(config.trajectory, n_views=n))
        renderer = SceneRenderer(scene_now, look, config.render)
        # the NeRF is handed the true poses: this bench measures the reset, not extrinsic refinement
        cams = [Camera(K, view_poses(T, config.trajectory, rng)[1], w, h) for T in poses]
        return [renderer.render(c, args.seed * 1000 + offset + i) for i, c in enumerate(cams)]

    new_scene = Scene(scene.objects[1:], scene.seed)
    return config, scene, new_scene, capture(scene, args.views, 0), capture(new_scene, args.new_views, 500)


def _recovery(args, config, scene, new_scene, old_views, new_views) -> dict:
    """Steps to recover after the grasp with the reset, without it and from scratch; writes the pictures."""
    from datasets.heightmap import gt_heightmap
    from evonerf.nerf.evolve import detect_changes, removal_box
    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.heightmap import HeightmapSpec

    spec = HeightmapSpec.from_config(config.heightmap)
    gt_old, gt_new = gt_heightmap(scene, spec), gt_heightmap(new_scene, spec)
    regions = _regions(gt_old, gt_new)
    trainer = NeRFTrainer(config.nerf, seed=args.seed)
    for view in old_views:
        trainer.add_frame(view.rgb, view.camera.T_world_cam, view.camera.K)
    t0 = time.perf_counter()
    trainer.train(args.converge_steps, progress=args.progress)
    steps_per_s = args.converge_steps / (time.perf_counter() - t0)
    before = trainer.render_heightmap(spec.pixel_centres_world())
    converged_errors = _errors(before, gt_old, regions)
    threshold = max(args.threshold_m, 1.25 * max(converged_errors))
    result: dict = {
        "depth_transmittance": config.nerf.depth_transmittance,
        "heightmap_px": config.heightmap.size_px,
        "converge_steps": args.converge_steps,
        "converged_heightmap_mae_m": dict(zip(REGIONS, converged_errors, strict=True)),
        "recovery_threshold_m": threshold,
        "recovery_rule": "from this step to the end of the horizon, mean |heightmap error| (NaN = table) ≤ "
        "threshold on each of: the removed object's footprint, the objects that stay, the rest of the table; "
        "threshold = max(--threshold-m, 1.25 × the converged NeRF's worst region error before the grasp)",
        "steps_per_s": steps_per_s,
    }
    images = [v.rgb for v in new_views]
    cameras = [v.camera for v in new_views]
    finals, curves = {}, {}
    for name in ("reset", "noreset", "scratch"):
        run = NeRFTrainer(config.nerf, seed=args.seed + 1) if name == "scratch" else _clone(trainer)
        if name == "reset":
            boxes = [removal_box(scene.objects[0].world_mesh().vertices[:, :2], config.evolve)]
            changes = detect_changes(run, images, cameras, spec.pixel_centres_world(), config.evolve)
            boxes += changes.boxes
            for box in boxes:
                run.reset_region(*box)
            result["reset_boxes"] = len(boxes)
            result["detected_change_boxes"] = len(changes.boxes)
            result["detected_changed_fraction_of_true_change"] = float(changes.changed_xy[regions[0]].mean())
            result["detected_changed_cells_outside_true_change"] = int((changes.changed_xy & ~regions[0]).sum())
        for view in new_views:
            run.add_frame(view.rgb, view.camera.T_world_cam, view.camera.K)
        limit = 2 * args.max_steps if name == "scratch" else args.max_steps
        steps, curve = _recover(run, spec, gt_new, regions, threshold, limit, args.check_every, args.progress)
        result[f"steps_to_recover_{name}"] = steps
        result[f"final_error_m_{name}"] = dict(zip(REGIONS, curve[-1][1:], strict=True))
        finals[name] = run.render_heightmap(spec.pixel_centres_world())
        curves[name] = curve
    result["curves"] = {k: [list(map(float, c)) for c in v] for k, v in curves.items()}
    panels = [("ground truth before", gt_old), ("NeRF before (converged)", before), ("ground truth after", gt_new)]
    for name in ("reset", "noreset", "scratch"):
        panels.append((f"NeRF after, {name}", finals[name]))
        panels.append((f"|{name} − truth after|", np.abs(np.nan_to_num(finals[name], nan=0.0) - gt_new)))
    _pictures(args.out, panels, curves, threshold)
    return result


def _compare(args, config, old_views) -> dict:
    """Object depth RMSE on held-out views and steps/s: the default, the depth-rank loss, the proposal sampler."""
    from evonerf.nerf.depth_prior import SIM_PRIOR_NAME, distorted_gt_depth
    from evonerf.nerf.trainer import NeRFTrainer

    variants = {
        "default": config.nerf,
        "depth_rank": dataclasses.replace(config.nerf, depth_rank_weight=1.0),
        "proposal": dataclasses.replace(config.nerf, sampler="proposal"),
        # without the grid's skipping of thin cells, fog stays at the preset's sparsity (tiny sphere scene, measured)
        "proposal_sparsity_0.03": dataclasses.replace(config.nerf, sampler="proposal", sparsity_weight=0.03),
    }
    result: dict = {"compare_steps": args.converge_steps, "depth_prior": SIM_PRIOR_NAME}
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
        rmse, median = _object_depth_errors(fit, old_views[::8])
        result[f"compare_{name}_object_depth_rmse_m"] = rmse
        result[f"compare_{name}_object_depth_median_abs_m"] = median
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the pictures and result.json")
    parser.add_argument("--parts", default="recovery", help="comma-separated: recovery, compare")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--views", type=int, default=24, help="views of the first capture")
    parser.add_argument("--new-views", type=int, default=12, help="views captured after the grasp")
    parser.add_argument("--converge-steps", type=int, default=1000, help="steps before the grasp, and of each fit")
    parser.add_argument("--max-steps", type=int, default=1000, help="most steps after the grasp (scratch: twice)")
    parser.add_argument("--check-every", type=int, default=50)
    parser.add_argument("--threshold-m", type=float, default=0.01)
    parser.add_argument("--transmittance", type=float, help="read depth here instead of nerf.depth_transmittance")
    parser.add_argument("--heightmap-px", type=int, help="coarser heightmap (same area) for faster checks")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    if not parts <= {"recovery", "compare"}:
        parser.error(f"--parts takes recovery and/or compare, got {args.parts}")
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    config, scene, new_scene, old_views, new_views = _setup(args)
    result: dict = {
        "scene": "rendered (Mitsuba), 3 tape_dispenser objects, object 1 removed",
        "preset": "cpu",
        "views_before": args.views,
        "views_after": args.new_views,
        "render_s": time.perf_counter() - start,
    }
    if "recovery" in parts:
        result |= _recovery(args, config, scene, new_scene, old_views, new_views)
    if "compare" in parts:
        result |= _compare(args, config, old_views)
    (args.out / "result.json").write_text(json.dumps(result, indent=1))
    print(json.dumps({k: v for k, v in result.items() if k != "curves"}))


if __name__ == "__main__":
    main()
