"""A decluttering run: every method × capture mode × scene, written as records that a killed run resumes from.

A run resumes with the same config, or with more scenes (`--scenes`): scene k is the same table in any run.

The run folder holds `config.yaml`, `grasps.jsonl` (one line per attempt), `rounds.jsonl` (one line per round,
written after its grasps, so a round without its line is redone), `metrics.json`, `summary.md`, `rates.png`
and `grasps/*.png`.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import yaml

import configs
from configs import InputError
from evonerf.declutter.config import CAPTURES, METHODS
from evonerf.declutter.loop import run_round
from evonerf.declutter.report import bar_chart, metrics, tables_markdown

__all__ = ["plan_rounds", "run_declutter", "read_records"]

log = logging.getLogger(__name__)


def plan_rounds(config) -> list[tuple[str, str, int]]:
    """(method, capture, scene) of every round, scene by scene; methods that take no frames run once ("none")."""
    c = config.declutter
    for name in c.methods:
        if name not in METHODS:
            raise InputError(f"declutter.methods: unknown method '{name}'; methods: {', '.join(METHODS)}")
    for capture in c.captures:
        if capture not in CAPTURES:
            raise InputError(f"declutter.captures: unknown capture '{capture}'; captures: {', '.join(CAPTURES)}")
    if not c.methods or not c.captures:
        raise InputError("declutter.methods and declutter.captures must not be empty")
    if c.n_scenes < 1 or c.n_objects < 1:
        raise InputError(f"need at least 1 scene and 1 object, got {c.n_scenes} scenes of {c.n_objects} objects")
    rounds = []
    for scene in range(c.n_scenes):
        for method in c.methods:
            for capture in ("none",) if method in ("oracle", "label") else c.captures:
                rounds.append((method, capture, scene))
    return rounds


def _read_jsonl(path: Path) -> list[dict]:
    """Records of a JSONL file; a torn last line (a killed write) is dropped."""
    if not path.is_file():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            log.warning("%s: dropping a torn line", path)
    return records


def read_records(out: Path) -> tuple[list[dict], list[dict]]:
    """(grasps, rounds) of the complete rounds of a run folder."""
    rounds = _read_jsonl(out / "rounds.jsonl")
    done = {(r["method"], r["capture"], r["scene"]) for r in rounds}
    grasps = [g for g in _read_jsonl(out / "grasps.jsonl") if (g["method"], g["capture"], g["scene"]) in done]
    return grasps, rounds


def _append(path: Path, records: list[dict]) -> None:
    with open(path, "a") as f:
        f.write("".join(json.dumps(r) + "\n" for r in records))
        f.flush()
        os.fsync(f.fileno())


def _check_resumable(saved: dict, resolved: dict, out: Path) -> None:
    """Refuse to resume `out` with another config; more scenes are allowed, since scene k's seed depends on k alone."""
    resolved = yaml.safe_load(yaml.safe_dump(resolved))
    had, asked = saved["declutter"]["n_scenes"], resolved["declutter"]["n_scenes"]
    if asked < had:
        raise InputError(f"{out} holds a run of {had} scenes; resume it with --scenes {had} or more")
    saved["declutter"]["n_scenes"] = asked
    if saved != resolved:
        raise InputError(
            f"{out} holds a run with a different config; resume it with the same options (more --scenes may be"
            " asked for) or use a new --out"
        )


def run_declutter(
    config, net, out: Path, meshes=None, preset: str = "cpu", progress: bool = True, service=None
) -> dict:
    """Run (or resume) every round of `config.declutter` into `out`; returns the metrics.

    `service` (an `evonerf.client.Client`) runs the `evonerf` method in the service it talks to.

    Raises:
        InputError: `out` holds a run made with a different config (other than fewer scenes), or the config is not
            runnable.
    """
    from tqdm import tqdm

    out = Path(out)
    planned = plan_rounds(config)
    out.mkdir(parents=True, exist_ok=True)
    resolved = configs.to_dict(config)
    if (out / "config.yaml").is_file():
        _check_resumable(yaml.safe_load((out / "config.yaml").read_text()), resolved, out)
    configs.save_yaml(config, out / "config.yaml")
    grasps, rounds = read_records(out)
    configs.atomic_write(out / "grasps.jsonl", "".join(json.dumps(g) + "\n" for g in grasps))
    configs.atomic_write(out / "rounds.jsonl", "".join(json.dumps(r) + "\n" for r in rounds))
    done = {(r["method"], r["capture"], r["scene"]) for r in rounds}
    todo = [key for key in planned if key not in done]
    pictures = out / "grasps" if config.declutter.pictures else None
    from datasets.library import TopDownLabels

    labels = TopDownLabels(config.grasps, config.heightmap.metres_per_px, config.seed)  # each object labelled once
    if not todo:
        log.info("%s already holds all %d rounds: nothing was run (use a new --out to run again)", out, len(planned))
    bar = tqdm(todo, desc="declutter", unit="round", disable=not progress)
    for method, capture, scene in bar:
        new_grasps, new_round = run_round(config, net, method, capture, scene, meshes, pictures, bar, labels, service)
        _append(out / "grasps.jsonl", new_grasps)
        _append(out / "rounds.jsonl", [new_round])
        grasps += new_grasps
        rounds.append(new_round)
    order = {key: i for i, key in enumerate(planned)}
    rounds.sort(key=lambda r: order.get((r["method"], r["capture"], r["scene"]), len(order)))
    summary = metrics(grasps, rounds)
    configs.atomic_write(out / "metrics.json", json.dumps(summary, indent=1))
    configs.atomic_write(out / "summary.md", tables_markdown(grasps, rounds, preset))
    bar_chart(summary, out / "rates.png")
    return summary
