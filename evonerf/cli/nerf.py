"""`evonerf nerf fit`: fit a NeRF to a captured-scene folder, render held-out views, depth and a heightmap."""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from pathlib import Path

import numpy as np

import configs
from configs import InputError
from evonerf.config import Config

COMMAND = ("nerf", "fit")
GROUP_HELP = "fit and render NeRFs"
HELP = (
    "fit a NeRF to a captured-scene folder (transforms.json + images); write the field, renders, depth, heightmap, "
    "metrics"
)
SECTIONS = ("nerf", "heightmap")

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scene_dir", type=Path, help="captured-scene folder (transforms.json, images/, optional depth/, masks/)"
    )
    parser.add_argument("--out", type=Path, required=True, help="run folder to write")
    parser.add_argument("--steps", type=int, help="training steps (default: nerf.steps)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _load_image(path: Path) -> np.ndarray:
    """RGB (H, W, 3) float32 in [0, 1] of an 8- or 16-bit image file."""
    import cv2

    if not path.is_file():
        raise InputError(f"{path}: image listed in transforms.json does not exist")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"{path}: not a readable image")
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, -1)
    image = cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2RGB)
    return image.astype(np.float32) / (65535.0 if image.dtype == np.uint16 else 255.0)


def _load_mask(path: Path) -> np.ndarray:
    """Object-id mask (H, W): each pixel's object id, 0 for the table and the background."""
    import cv2

    mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if mask is None:
        raise InputError(f"{path}: not a readable mask image")
    return mask if mask.ndim == 2 else mask[..., 0]


def _contrasts(capture, scene_dir: Path) -> dict[int, float]:
    """`object_contrast` over every view of the capture that has a mask."""
    from datasets.contrast import object_contrast

    frames = [f for f in capture.frames if f.mask_path and (scene_dir / f.mask_path).is_file()]
    images = [_load_image(_resolve(scene_dir, f.file_path, (".png", ".jpg"))) for f in frames]
    return object_contrast(images, [_load_mask(scene_dir / f.mask_path) for f in frames])


def _resolve(folder: Path, name: str, suffixes: tuple[str, ...]) -> Path:
    path = folder / name
    if path.suffix or path.is_file():
        return path
    for suffix in suffixes:  # the NeRF synthetic layout leaves the extension off
        if path.with_suffix(suffix).is_file():
            return path.with_suffix(suffix)
    return path


def median_error(errors: np.ndarray) -> float | None:
    """Median of absolute errors, a ray that found no surface (NaN) counting as infinitely wrong."""
    if errors.size == 0:
        return None
    return float(np.median(np.nan_to_num(errors, nan=np.inf)))


def camera_errors(capture, trained: list[int], refined: list[np.ndarray]) -> dict | None:
    """How far the training frames' cameras stand from where their images were really taken, as recorded and
    after extrinsic refinement (`refined`: each frame's T_world_cam): the median centre distance (m) and turn
    (degrees), and the length of their mean centre error, which every camera shares and no image tells from a
    moved scene (m). None unless the capture records the true poses (a simulated one)."""
    if not any("T_world_cam_true" in capture.frames[i].extra for i in trained):
        return None
    true = np.stack([capture.true_camera(i).T_world_cam for i in trained])

    def figures(poses: np.ndarray) -> dict:
        offsets = poses[:, :3, 3] - true[:, :3, 3]
        cos = (np.einsum("fij,fij->f", poses[:, :3, :3], true[:, :3, :3]) - 1) / 2  # trace(Rᵀ R_true) = 1 + 2 cos
        return {
            "centre_m": float(np.median(np.linalg.norm(offsets, axis=1))),
            "turn_deg": float(np.median(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))),
            "common_m": float(np.linalg.norm(offsets.mean(0))),
        }

    recorded = np.stack([capture.camera(i).T_world_cam for i in trained])
    return {"recorded": figures(recorded), "refined": figures(np.stack(refined))}


def _picture(path: Path, panels: list[tuple[str, np.ndarray]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 3))
    for ax, (title, image) in zip(np.atleast_1d(axes), panels, strict=False):
        shown = ax.imshow(image, cmap=None if image.ndim == 3 else "viridis")
        if image.ndim == 2:  # metres: a colour bar says how many
            fig.colorbar(shown, ax=ax, fraction=0.046, pad=0.04)
        ax.set_title(title)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _ground_truth(folder: Path):
    """The `Scene` of a simulated capture (its `scene.json`), or None: no such file, or another tool's."""
    from datasets.scene import Scene, has_scene

    if has_scene(folder):
        return Scene.load(folder)
    if (folder / "scene.json").is_file():
        log.info("%s is not an evonerf scene: fitting without ground truth", folder / "scene.json")
    return None


def run(args: argparse.Namespace, config: Config) -> None:
    import torch

    from evonerf.camera import read_capture
    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.heightmap import HeightmapSpec

    torch.set_num_threads(max(torch.get_num_threads(), 1))
    capture = read_capture(args.scene_dir)
    scene = _ground_truth(args.scene_dir)  # read before training: a broken one stops here, not after the fit
    steps = config.nerf.steps if args.steps is None else args.steps
    if steps < 0:
        raise InputError(f"--steps must be at least 0, got {steps}")
    args.out.mkdir(parents=True, exist_ok=True)
    configs.save_yaml(config, args.out / "config.yaml")
    every = config.nerf.holdout_every
    n = len(capture.frames)
    held = [i for i in range(n) if every > 0 and n > 1 and i % every == every // 2]
    trained = [i for i in range(n) if i not in held]
    trainer = NeRFTrainer(config.nerf, device=config.device, seed=config.seed)
    for i in trained:
        frame = capture.frames[i]
        trainer.add_frame(
            _load_image(_resolve(args.scene_dir, frame.file_path, (".png", ".jpg"))), frame.T_world_cam, capture.K
        )
    start = time.perf_counter()
    trainer.train(steps, progress=not args.no_progress)
    train_s = time.perf_counter() - start

    sq_err, object_err, table_err = [], [], []
    for i in held or [0]:
        frame, camera = capture.frames[i], capture.true_camera(i)  # where its depth and mask were rendered
        image = _load_image(_resolve(args.scene_dir, frame.file_path, (".png", ".jpg")))
        out = trainer.render(camera)
        sq_err.append(((out["rgb"] - image[..., :3]) ** 2).ravel())
        panels = [("rendered", out["rgb"].clip(0, 1)), ("captured", image[..., :3]), ("depth (m)", out["depth"])]
        np.save(args.out / f"depth_{i:03d}.npy", out["depth"])
        if frame.depth_path and (args.scene_dir / frame.depth_path).is_file():
            gt = np.load(args.scene_dir / frame.depth_path)
            err = np.abs(out["depth"] - gt)
            on_object = np.zeros(gt.shape, bool)
            if frame.mask_path and (args.scene_dir / frame.mask_path).is_file():
                on_object = _load_mask(args.scene_dir / frame.mask_path) > 0
            object_err.append(err[np.isfinite(gt) & on_object])
            table_err.append(err[np.isfinite(gt) & ~on_object])
            panels.append(("|depth error| (m)", err))
        _picture(args.out / f"view_{i:03d}.png", panels)
        import cv2

        rgb8 = (out["rgb"].clip(0, 1) * 255).round().astype(np.uint8)
        cv2.imwrite(str(args.out / f"rgb_{i:03d}.png"), cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR))
    trainer.save_field(args.out / "field.pt")  # `evonerf nerf render` renders it again at any camera
    spec = HeightmapSpec.from_config(config.heightmap)
    heightmap = trainer.render_heightmap(spec.pixel_centres_world())
    np.save(args.out / "heightmap.npy", heightmap)
    panels = [("heightmap (m above table)", heightmap)]
    heightmap_err = floaters = objects = None
    if scene is not None:  # a simulated capture: its meshes give the true heights
        from datasets.heightmap import floater_fraction, footprint_error, gt_heightmap, object_errors

        truth = gt_heightmap(scene, spec, config.nerf.depth_max_height_m)
        heightmap_err = footprint_error(heightmap, truth)
        floaters = floater_fraction(heightmap, truth)
        objects = object_errors(heightmap, scene, spec, config.nerf.depth_max_height_m)
        contrast = _contrasts(capture, args.scene_dir)  # which glasses the field could see
        for o in objects:
            o["contrast"] = contrast.get(o["object_id"])
        panels += [("true heights (m)", truth), ("|error| (m)", np.abs(np.nan_to_num(heightmap, nan=0.0) - truth))]
    _picture(args.out / "heightmap.png", panels)

    mse = float(np.concatenate(sq_err).mean())
    metrics = {
        "psnr": -10.0 * math.log10(max(mse, 1e-10)),
        "depth_median_error_objects_m": median_error(np.concatenate(object_err)) if object_err else None,
        "depth_median_error_table_m": median_error(np.concatenate(table_err)) if table_err else None,
        "heightmap_median_error_footprints_m": heightmap_err,
        "heightmap_floater_fraction": floaters,
        "heightmap_objects": objects,
        "camera_errors": camera_errors(capture, trained, [trainer.refined_pose(k) for k in range(len(trained))]),
        "depth_transmittance": config.nerf.depth_transmittance,
        "train_s": train_s,
        "steps": steps,
        "points_per_s": trainer.points_trained / max(trainer.train_seconds, 1e-9),
        "train_frames": trainer.n_frames,
        "heldout_frames": held,
        "preset": args.preset,
    }
    configs.atomic_write(args.out / "metrics.json", json.dumps(metrics, indent=1))

    def metres(value):
        return f"{100 * value:.1f} cm" if value is not None else "n/a"

    print(
        f"fitted {steps} steps in {train_s:.0f} s on {trainer.n_frames} frames; "
        f"held-out PSNR {metrics['psnr']:.1f} dB; "
        f"median |depth error| objects {metres(metrics['depth_median_error_objects_m'])}, "
        f"table {metres(metrics['depth_median_error_table_m'])}; "
        f"heightmap over footprints {metres(heightmap_err)}"
        + (f", floaters over {100 * floaters:.0f} % of the table" if floaters is not None else "")
    )
    if objects:  # which glasses the footprint figure stands on
        print(
            "heightmap by object (median signed error over its footprint / its crest; its contrast in the views): "
            + ", ".join(
                f"{o['kind']} {o['resting']} {100 * o['median_error_m']:+.1f} / {100 * o['crest_error_m']:+.1f} cm"
                + (f"; {o['contrast']:.2f}" if o["contrast"] is not None else "")
                for o in objects
            )
        )
    if metrics["camera_errors"]:  # a simulated capture: how much of its pose error refinement took out
        print(
            "cameras off where their images were taken (median centre / turn; their mean centre error): "
            + ", ".join(
                f"{name} {1000 * e['centre_m']:.1f} mm / {e['turn_deg']:.2f}°; {1000 * e['common_m']:.1f} mm"
                for name, e in metrics["camera_errors"].items()
            )
        )
    print(f"pictures: {args.out / 'heightmap.png'}, {args.out}/view_*.png; numbers: {args.out / 'metrics.json'}")
    print(f"field: {args.out / 'field.pt'} (evonerf nerf render {args.out} --cameras DIR --out OUT)")
