"""RGBGrasp's results table from decluttering runs: success rate (SR) and declutter rate (DR) per method and scene type.

Reads each run folder's records and `config.yaml` (its `declutter.scene_type`), sums the runs of the same scene
type (e.g. two seeds), and prints the table in RGBGrasp's form (Liu et al. 2023, after VGN: SR = successful grasps /
grasps executed, DR = objects removed / objects on the tables; an attempt where the planner found no grasp is not a
grasp, and is counted in the JSON as `no_grasp`) as Markdown, then one JSON line with the counts behind every cell.
Usage: .venv/bin/python -m bench.declutter_table RUN [RUN ...]
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import yaml

from configs import InputError
from evonerf.declutter.run import read_records


def _counts(runs: list[Path]) -> dict:
    cells: dict = defaultdict(
        lambda: {"successes": 0, "executed": 0, "no_grasp": 0, "removed": 0, "objects": 0, "seeds": set()}
    )
    for run in runs:
        config = yaml.safe_load((run / "config.yaml").read_text())
        scene_type = config["declutter"]["scene_type"]
        grasps, rounds = read_records(run)
        for g in grasps:
            cell = cells[(g["method"], scene_type)]
            cell["executed" if g["grasp"] is not None else "no_grasp"] += 1
            cell["successes"] += bool(g["success"])
        for r in rounds:
            cell = cells[(r["method"], scene_type)]
            cell["removed"] += r["cleared"]
            cell["objects"] += r["n_objects"]
            cell["seeds"].add(config["seed"])
    return cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="decluttering run folders")
    args = parser.parse_args()
    missing = [str(r) for r in args.runs if not (r / "config.yaml").is_file()]
    if missing:
        raise SystemExit(f"not decluttering run folders (no config.yaml): {', '.join(missing)}")
    try:
        cells = _counts(args.runs)
    except InputError as error:
        raise SystemExit(str(error)) from None
    types = [t for t in ("pile", "packed") if any(k[1] == t for k in cells)]
    methods = list(dict.fromkeys(m for m, _ in cells))
    print("| method | " + " | ".join(f"{t} SR | {t} DR" for t in types) + " |")
    print("|---" * (1 + 2 * len(types)) + "|")
    for method in methods:
        row = []
        for t in types:
            c = cells.get((method, t))
            row += (
                [
                    f"{100 * c['successes'] / c['executed']:.1f}" if c["executed"] else "–",
                    f"{100 * c['removed'] / c['objects']:.1f}",
                ]
                if c
                else ["–", "–"]
            )
        print(f"| `{method}` | " + " | ".join(row) + " |")
    plain = {f"{m}/{t}": {**c, "seeds": sorted(c["seeds"])} for (m, t), c in cells.items()}
    print(json.dumps(plain))


if __name__ == "__main__":
    main()
