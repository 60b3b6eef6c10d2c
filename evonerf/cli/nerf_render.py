"""`evonerf nerf render FIT --cameras DIR --out OUT`: render a fitted NeRF again, at the cameras of any capture."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from evonerf.cli.nerf import _picture
from evonerf.config import Config

COMMAND = ("nerf", "render")
GROUP_HELP = "fit and render NeRFs"
HELP = "render the field an `evonerf nerf fit` run saved at every camera of a transforms.json, and its heightmap"
SECTIONS = ("heightmap",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fit", type=Path, help="an `evonerf nerf fit` run folder (or its field.pt)")
    parser.add_argument(
        "--cameras", type=Path, required=True, help="folder whose transforms.json gives the cameras to render"
    )
    parser.add_argument("--out", type=Path, required=True, help="folder to write rgb_*.png, depth_*.npy, view_*.png")


def run(args: argparse.Namespace, config: Config) -> None:
    import cv2

    from evonerf.camera import Camera, read_capture
    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.heightmap import HeightmapSpec

    trainer = NeRFTrainer.load_field(args.fit / "field.pt" if args.fit.is_dir() else args.fit, device=config.device)
    capture = read_capture(args.cameras)
    args.out.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(capture.frames):
        out = trainer.render(Camera(capture.K, frame.T_world_cam, capture.width, capture.height))
        rgb8 = (out["rgb"].clip(0, 1) * 255).round().astype(np.uint8)
        cv2.imwrite(str(args.out / f"rgb_{i:03d}.png"), cv2.cvtColor(rgb8, cv2.COLOR_RGB2BGR))
        np.save(args.out / f"depth_{i:03d}.npy", out["depth"])
        _picture(args.out / f"view_{i:03d}.png", [("rendered", out["rgb"].clip(0, 1)), ("depth (m)", out["depth"])])
    heightmap = trainer.render_heightmap(HeightmapSpec.from_config(config.heightmap).pixel_centres_world())
    np.save(args.out / "heightmap.npy", heightmap)
    _picture(args.out / "heightmap.png", [("heightmap (m above table)", heightmap)])
    print(f"rendered {len(capture.frames)} views of a field trained {trainer.step} steps")
    print(f"pictures: {args.out}/view_*.png, {args.out / 'heightmap.png'}")
