"""Dataset generation speed: seconds per stage of a scene and scenes per hour on this machine.

Generates `--scenes` scenes of the preset (cpu by default: 24 views, 1000 NeRF steps) into a
temporary folder with `--workers` local processes. Usage: python -m bench.dataset [--scenes 2]
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import configs
from datasets.generate import generate
from evonerf.config import Config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--depth-source", choices=("nerf", "gt"), default="nerf")
    args = parser.parse_args()
    config = configs.resolve(Config, args.preset, {"dataset": {"depth_source": args.depth_source}})
    with tempfile.TemporaryDirectory(prefix="evonerf_bench_dataset_") as root:
        start = time.perf_counter()
        stats = generate(root, args.scenes, config, workers=args.workers, progress=False)
        wall = time.perf_counter() - start
    print(
        json.dumps(
            {
                "seconds_per_stage": stats["seconds_per_stage"],
                "seconds_per_scene": round(sum(stats["seconds_per_stage"].values()), 2),
                "scenes_per_hour": round(3600 * stats["counts"]["ok"] / wall, 2),
                "scenes": args.scenes,
                "failed": stats["counts"]["failed"],
                "workers": args.workers,
                "wall_s": round(wall, 1),
                "labels": stats["labels"],
                "preset": args.preset,
                "depth_source": args.depth_source,
            }
        )
    )


if __name__ == "__main__":
    main()
