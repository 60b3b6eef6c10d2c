"""What the NeRF makes of glass at each capture stage of a staged dataset (`datasets.stages`), and at what rate.

For every stage (pass, frames of the pass) over the datasets' complete records: the median heightmap error over the
objects' footprints (`datasets.heightmap.footprint_error`, against the true heights of the table that stage shows)
and the share of floaters; per dataset, seconds a scene by stage of the generator and NeRF heightmaps per scene.
Two datasets made with one option apart (`--render.spp 16` against 64) compare what the option changes.

    .venv/bin/python -m bench.stages runs/datasets/staged_heldout [runs/datasets/other ...]

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def summarise(root: Path) -> dict:
    from datasets import format as fmt
    from datasets.heightmap import floater_fraction, footprint_error

    entries = [e for e in fmt.latest_index(root).values() if e["status"] == "ok" and e.get("stages")]
    errors, floaters = defaultdict(list), defaultdict(list)
    for entry in entries:
        with np.load(root / entry["file"]) as data:
            record = {k: data[k] for k in data.files}
        for i, stage in enumerate(json.loads(str(record["meta"]))["stages"]):
            truth = record["heightmap_gt_after" if stage["pass"] else "heightmap_gt"]
            key = f"pass{stage['pass']}_frames{stage['frames']:02d}"
            error = footprint_error(record["stages_heightmap_nerf"][i], truth)
            if error is not None:
                errors[key].append(error)
            floaters[key].append(floater_fraction(record["stages_heightmap_nerf"][i], truth))
    seconds = defaultdict(list)
    for entry in entries:
        for stage, s in entry["seconds"].items():
            seconds[stage].append(s)
    return {
        "scenes": len(entries),
        "heightmaps_per_scene": round(float(np.mean([e["stages"] for e in entries])), 2) if entries else 0,
        "seconds_per_scene": {k: round(float(np.mean(v)), 1) for k, v in seconds.items()},
        "by_stage": {
            key: {
                "footprint_error_cm_median": round(100 * float(np.median(errors[key])), 2) if errors[key] else None,
                "footprint_error_cm_by_scene": [round(100 * e, 2) for e in errors[key]],
                "floaters_median": round(float(np.median([f for f in floaters[key] if f is not None])), 4)
                if any(f is not None for f in floaters[key])
                else None,
            }
            for key in sorted(floaters)
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="+", type=Path, help="staged dataset folders")
    args = parser.parse_args()
    print(json.dumps({str(root): summarise(root) for root in args.datasets}, indent=1))


if __name__ == "__main__":
    main()
