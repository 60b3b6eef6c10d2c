"""`evonerf train --data DATASET --out RUN`: fit Rad-Net (or, `--model sixdof`, the 6-DoF scorer) with Lightning.

The 6-DoF scorer trains on one or more dataset folders (`--data A B`): clouds of different capture
trajectories in one scorer. Rad-Net reads one folder.

Config layering: dataclass defaults, then `--preset` (cpu|paper: sizes the network), then the training
preset `configs/radnet.yaml` (Evo-NeRF C.3), then `--config FILE`, then `--section.field` options.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import configs
from configs import InputError
from evonerf.config import Config

COMMAND = ("train",)
GROUP_HELP = ""
HELP = "train Rad-Net (C8 location U-Net + C16/C2 rotation net), or the 6-DoF scorer, on a dataset folder"
SECTIONS = ("radnet", "train", "predict", "grasps", "heightmap", "sixdof")

PRESET_LAYERS = ("radnet",)
"""The training recipe configs/radnet.yaml (Evo-NeRF C.3), laid over --preset before --config and options."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        help="dataset folder (dataset.yaml, index.jsonl); --model sixdof takes several and trains on their union",
    )
    parser.add_argument("--out", type=Path, required=True, help="run folder for checkpoints, logs, metrics, pictures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--model",
        choices=("radnet", "sixdof"),
        default="radnet",
        help="radnet: top-down Rad-Net on heightmaps; sixdof: the 6-DoF scorer on the dataset's sixdof_* candidates",
    )
    parser.add_argument(
        "--evaluate",
        type=Path,
        metavar="CKPT",
        help="do not train: score this checkpoint on --data's train.val_split and write metrics.json and pictures",
    )


def run(args: argparse.Namespace, config: Config) -> None:
    if args.model == "radnet" and len(args.data) > 1:
        raise InputError("Rad-Net trains on one dataset folder; several --data folders are for --model sixdof")
    args.out.mkdir(parents=True, exist_ok=True)
    configs.save_yaml(config, args.out / "config.yaml")
    if args.model == "sixdof":
        from train import sixdof  # Lightning loads only when a training run starts

        if args.evaluate is not None:
            result = sixdof.evaluate(config, args.evaluate, args.data, args.out)
        else:
            result = sixdof.fit(config, args.data, args.out, progress=not args.no_progress)
        print(json.dumps({k: result.get(k) for k in ("checkpoint", "val_scenes", "val_candidates", "val")}))
        return
    data = args.data[0]
    from train.fit import evaluate, fit

    if args.evaluate is not None:
        result = evaluate(config, args.evaluate, data, args.out)
        print(
            json.dumps(
                {
                    "scenes": result["scenes"],
                    **{k: result["val"].get(k) for k in ("top1_quality", "top1_quality_random")},
                }
            )
        )
        return
    result = fit(config, data, args.out, preset=str(args.preset), progress=not args.no_progress)
    val = result["val"]
    print(
        json.dumps(
            {
                "best_checkpoint": str(args.out / result["best_checkpoint"]),
                "top1_quality": val.get("top1_quality"),
                "top1_quality_random": val.get("top1_quality_random"),
                "train_samples_per_s": round(result["train_samples_per_s"], 2),
            }
        )
    )
