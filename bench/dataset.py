"""Dataset generation speed: seconds per stage of a scene and scenes per hour on this machine.

Generates `--scenes` scenes of the preset (cpu by default: the loop's 52 views and clock, a NeRF heightmap at each
of its checks and after a removal, `datasets.stages`) into a temporary
folder with `--workers` local processes, twice with one label cache: `cold` labels every library mesh
and pose the scenes need (a cache from `--label-cache` may already hold them), `warm` is the same scenes
again, where every label is read back — the rate of a long run once its library is labelled.
Usage: python -m bench.dataset [--scenes 2] [--depth-source gt] [--label-cache DIR] [-- --render.spp 16]
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import configs
from bench import config_overrides
from datasets import format as fmt
from datasets.generate import generate
from evonerf.config import Config


def _run(root: Path, scenes: int, config, workers: int) -> dict:
    start = time.perf_counter()
    stats = generate(root, scenes, config, workers=workers, progress=False)
    wall = time.perf_counter() - start
    ok = [e for e in fmt.latest_index(root).values() if e["status"] == "ok"]
    # NeRF heightmaps: a staged fit's every stage (datasets.stages), else one a scene with NeRF depth
    heightmaps = sum(e.get("stages") or (config.dataset.depth_source == "nerf") for e in ok)
    return {
        "seconds_per_stage": stats["seconds_per_stage"],
        "seconds_per_scene": round(sum(stats["seconds_per_stage"].values()), 3),
        "scenes_per_hour": round(3600 * stats["counts"]["ok"] / wall, 1),
        "nerf_heightmaps_per_hour": round(3600 * heightmaps / wall, 1),
        "failed": stats["counts"]["failed"],
        "wall_s": round(wall, 1),
        "labels": stats["labels"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--depth-source", choices=("nerf", "gt"), default="nerf")
    parser.add_argument("--label-cache", default="", help="label cache to use (default: a new, empty one)")
    parser.add_argument("overrides", nargs="*", help="after --: config options, e.g. --render.spp 16")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="evonerf_bench_dataset_") as root:
        cache = args.label_cache or str(Path(root) / "labels")
        overrides = {"dataset": {"depth_source": args.depth_source, "label_cache": cache}}
        overrides = configs.merge(config_overrides(args.overrides), overrides)
        config = configs.resolve(Config, args.preset, overrides)
        cold = _run(Path(root) / "cold", args.scenes, config, args.workers)
        warm = _run(Path(root) / "warm", args.scenes, config, args.workers)
    result = {"cold": cold, "warm": warm, "scenes": args.scenes, "workers": args.workers}
    print(json.dumps({**result, "preset": args.preset, "depth_source": args.depth_source, "overrides": args.overrides}))


if __name__ == "__main__":
    main()
