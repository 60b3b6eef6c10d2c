"""`evonerf predict --checkpoint CKPT --heightmap FILE.npy --out DIR`: Rad-Net's grasps on one heightmap.

Writes `grasps.json` (world-frame top-down grasps, best first), `heatmap.npy` (the location net's success
probability), `predict.png` and `config.yaml` into DIR.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

import configs
from configs import InputError
from evonerf.config import Config

COMMAND = ("predict",)
GROUP_HELP = ""
HELP = "top-down grasps of one heightmap (.npy, metres, NaN = nothing seen) from a Rad-Net checkpoint"
SECTIONS = ("predict", "grasps", "heightmap")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", type=Path, required=True, help="Rad-Net checkpoint (.ckpt from evonerf train)")
    parser.add_argument("--heightmap", type=Path, required=True, help="(S, S) float32 heights above the table, .npy")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("-k", "--k", type=int, default=5, help="number of grasps (default 5)")


def _read_heightmap(path: Path) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"heightmap {path} does not exist")
    try:
        array = np.load(path, allow_pickle=False)
    except Exception as error:  # numpy raises several types for a file that is not .npy
        raise InputError(f"heightmap {path} is not a .npy array ({type(error).__name__}: {error})") from None
    if not np.issubdtype(array.dtype, np.floating):
        raise InputError(f"heightmap {path} has dtype {array.dtype}; expected float heights in metres")
    return array.astype(np.float32)


def run(args: argparse.Namespace, config: Config) -> None:
    import radnet
    from radnet.heightmap import HeightmapSpec
    from radnet.inference import predict, predict_maps
    from train.pictures import draw_grasps

    heightmap = _read_heightmap(args.heightmap)
    net = radnet.load(args.checkpoint).export()
    hc = config.heightmap
    grasps = predict(
        net,
        heightmap,
        hc.metres_per_px,
        k=args.k,
        config=config.predict,
        centre_xy=(hc.centre_x_m, hc.centre_y_m),
        gripper=config.grasps.gripper,
        fit=config.grasps.fit,
    )
    heatmap = predict_maps(net, heightmap, hc.metres_per_px, config.predict)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    configs.save_yaml(config, out / "config.yaml")
    records = [dataclasses.asdict(g) for g in grasps]
    configs.atomic_write(out / "grasps.json", json.dumps(records, indent=2) + "\n")
    np.save(out / "heatmap.npy", heatmap)
    spec = HeightmapSpec(heightmap.shape[0], hc.metres_per_px, (hc.centre_x_m, hc.centre_y_m))
    draw_grasps(out / "predict.png", heightmap, heatmap, grasps, spec, title=args.heightmap.name)
    best = records[0] if records else None
    print(json.dumps({"n_grasps": len(records), "best": best, "out": str(out)}))
