"""`evonerf dataset show`: a picture of one scene of a dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from evonerf.config import Config

COMMAND = ("dataset", "show")
GROUP_HELP = "generate and inspect synthetic glass datasets"
HELP = "draw a scene's capture views, NeRF vs ground-truth heightmaps, their difference and the grasp labels"
SECTIONS: tuple[str, ...] = ()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder")
    parser.add_argument("--scene", type=int, default=0, help="scene index")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write")


def run(args: argparse.Namespace, config: Config) -> None:
    from datasets.show import show_scene

    print(f"wrote {show_scene(args.dataset, args.scene, args.out)}")
