"""Writing a Rad-Net dataset folder (DESIGN.md, "A Rad-Net dataset"); `train.dataset` reads it.

`index.jsonl` is the source of truth: one JSON line a scene, appended (and flushed to disk) only after
the scene file is in place, so a killed job leaves every listed "ok" scene whole. A scene that failed
is listed with `"status": "failed"` and its error. Later lines for an id supersede earlier ones.

A scene of a staged fit (`dataset.stage_every` >= 1, `datasets.stages`) adds: `stages_heightmap_nerf` (S, H, W)
float32, one heightmap per NeRF state kept; `stages_pass` (S,) int8, 0 = the table as composed, 1 = after one object
was taken away; `removed_object_id`, and that table's `heightmap_gt_after`, `grasps_after`, `quality_after`,
`object_ids_after`; `meta["stages"]` gives each state's pass, frames, frames_held and NeRF steps, and the index line
its count (`stages`). `heightmap_nerf` is then the composed table's state after all its frames.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from configs import atomic_write

__all__ = [
    "FORMAT_VERSION",
    "INDEX",
    "scene_id",
    "scene_file",
    "write_scene",
    "append_index",
    "latest_index",
    "compact_index",
]

FORMAT_VERSION = 1
"""Bumped whenever a field changes meaning (DESIGN.md)."""
INDEX = "index.jsonl"


def scene_id(index: int) -> str:
    return f"{index:06d}"


def scene_file(index: int) -> str:
    """Path of scene `index`'s record, relative to the dataset folder."""
    return f"scenes/{scene_id(index)}.npz"


def write_scene(root: Path, index: int, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> str:
    """Write one scene record atomically; returns its relative path.

    Args:
        arrays: at least heightmap_nerf (H, W), heightmap_gt (H, W), grasps (K, 5), quality (K,).
        meta: JSON-serialisable facts about the scene (seed, metres per pixel, objects, camera).
    """
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays, meta=np.array(json.dumps(meta, sort_keys=True)))
    relative = scene_file(index)
    atomic_write(Path(root) / relative, buffer.getvalue())
    return relative


def append_index(root: Path, entry: dict[str, Any]) -> None:
    """Append one line to `index.jsonl` and push it to disk before returning.

    A torn last line (a job killed mid-write) is ended first, so the new line stands on its own.
    """
    path = Path(root) / INDEX
    torn = False
    if path.is_file() and path.stat().st_size:
        with open(path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            torn = f.read(1) != b"\n"
    with open(path, "a") as f:
        f.write(("\n" if torn else "") + json.dumps(entry, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def latest_index(root: Path) -> dict[str, dict[str, Any]]:
    """The latest line per scene id; a torn last line (a job killed mid-write) is ignored."""
    path = Path(root) / INDEX
    latest: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return latest
    for line in path.read_text().splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        latest[str(entry["id"])] = entry
    return latest


def compact_index(root: Path) -> dict[str, dict[str, Any]]:
    """Rewrite `index.jsonl` with one line per scene, in id order; returns those lines."""
    latest = dict(sorted(latest_index(root).items()))
    atomic_write(Path(root) / INDEX, "".join(json.dumps(e, sort_keys=True) + "\n" for e in latest.values()))
    return latest
