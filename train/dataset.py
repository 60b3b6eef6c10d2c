"""Reading a Rad-Net dataset folder (DESIGN.md, "A Rad-Net dataset") with clear errors.

`index.jsonl` is the source of truth (written by `datasets.format`): the latest line of an id wins, only
`"status": "ok"` scenes are complete (the others are counted and logged, never used), and a torn last line
(a job killed while appending) is ignored. Each scene file is checked for the arrays and shapes of the format.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from configs import InputError

__all__ = ["COMPLETE_STATUS", "SceneEntry", "SceneData", "read_index", "load_scene"]

log = logging.getLogger(__name__)

COMPLETE_STATUS = "ok"
"""`status` of an index line whose scene file is complete."""
PASS_AFTER_REMOVAL = 1
"""`stages_pass` of a NeRF state of the table after one object was taken away: its labels are the `*_after`
arrays (DESIGN.md's format; `datasets.stages` writes it)"""


@dataclass(frozen=True)
class SceneEntry:
    """One line of `index.jsonl`."""

    id: str
    split: str
    file: str
    status: str
    n_objects: int = 0
    kinds: tuple[str, ...] = ()
    stages: int = 0
    """NeRF states the scene file holds (`stages_*` arrays of a staged fit, `datasets.stages`); 0: none"""
    stage: int | None = None
    """the one of them this entry stands for (`read_index(..., stages=True)`); None: the scene's own heightmap"""


@dataclass
class SceneData:
    """The arrays of one scene file."""

    heightmap_m: np.ndarray
    """(H, W) float32 heights in metres, NaN = no surface"""
    grasps: np.ndarray
    """(K, 5) float32: u_px, v_px, theta_rad, z_m, width_m"""
    quality: np.ndarray
    """(K,) float32 in [0, 1]"""
    meta: dict[str, Any] = field(default_factory=dict)


def read_index(root: str | Path, split: str | None = None, stages: bool = False) -> list[SceneEntry]:
    """The complete scenes of a dataset, optionally of one split, in index order.

    With `stages`, a scene of a staged fit gives one entry per NeRF state it holds (`SceneEntry.stage`), so each
    is a sample of its own; a scene without stages gives one entry.

    Raises:
        InputError: no `dataset.yaml` / `index.jsonl`, a malformed line, or no complete scene (in `split`).
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"dataset folder {root} does not exist")
    for name in ("dataset.yaml", "index.jsonl"):
        if not (root / name).is_file():
            raise InputError(f"dataset {root} has no {name}; is it a Rad-Net dataset folder?")
    try:
        yaml.safe_load((root / "dataset.yaml").read_text())
    except yaml.YAMLError as error:
        raise InputError(f"{root / 'dataset.yaml'} is not valid YAML ({error})") from None
    lines = (root / "index.jsonl").read_text().splitlines()
    latest: dict[str, tuple[int, dict]] = {}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as error:
            if number == len(lines):  # a job killed while appending; the scene is not complete
                log.warning("%s: ignoring a torn last line %d", root / "index.jsonl", number)
                continue
            raise InputError(f"{root / 'index.jsonl'} line {number} is not JSON ({error})") from None
        if not isinstance(row, dict) or "id" not in row:
            raise InputError(f"{root / 'index.jsonl'} line {number} is not a scene record (no 'id')")
        latest[str(row["id"])] = (number, row)  # later lines for an id supersede earlier ones
    entries, skipped = [], 0
    for number, row in latest.values():
        if row.get("status") != COMPLETE_STATUS:
            skipped += 1
            continue
        try:
            entry = SceneEntry(
                id=str(row["id"]),
                split=str(row["split"]),
                file=str(row["file"]),
                status=str(row["status"]),
                n_objects=int(row.get("n_objects", 0)),
                kinds=tuple(row.get("kinds", ())),
                stages=int(row.get("stages", 0)),
            )
        except (KeyError, TypeError, ValueError) as error:
            raise InputError(f"{root / 'index.jsonl'} line {number} lacks a scene field ({error})") from None
        if split is None or entry.split == split:
            if stages and entry.stages:
                entries += [dataclasses.replace(entry, stage=i) for i in range(entry.stages)]
            else:
                entries.append(entry)
    if skipped:
        log.info("%s: %d index lines are not complete scenes (status != %r) and are not used", root, skipped, "ok")
    if not entries:
        where = f" in split '{split}'" if split is not None else ""
        hint = (
            " (validate on its train split with --train.val-split train, or on another dataset with --train.val-data)"
            if split == "test"
            else ""
        )
        raise InputError(f"dataset {root} has no complete scenes{where}{hint}")
    return entries


def load_scene(root: str | Path, entry: SceneEntry, heightmap_key: str = "heightmap_nerf") -> SceneData:
    """The arrays of one scene, checked against the format.

    Raises:
        InputError: the file is missing or unreadable, or an array is absent or of the wrong shape.
    """
    path = Path(root) / entry.file
    if not path.is_file():
        raise InputError(f"scene file {path} (scene {entry.id}) does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as error:  # zipfile / numpy raise several types for a damaged file
        raise InputError(f"scene file {path} cannot be read ({type(error).__name__}: {error})") from None
    if heightmap_key.endswith("_after"):  # no labels of its own: read through the stages, which pair them
        raise InputError(f"{heightmap_key} is the table after a removal; train on it with stages_heightmap_nerf")
    for key in (heightmap_key, "grasps", "quality"):
        if key not in arrays:
            hint = ""
            if key.startswith(("heightmap", "stages_")):
                others = sorted(k for k in arrays if k.startswith(("heightmap", "stages_heightmap")))
                hint = f" (it has {', '.join(others)}: choose one with --train.heightmap-key)" if others else ""
            raise InputError(f"scene file {path} has no array '{key}'{hint}")
    heightmap = arrays[heightmap_key].astype(np.float32)
    labels = ""  # the labels of the table the heightmap shows: as composed, or after the staged fit's removal
    if entry.stage is not None:
        if heightmap.ndim != 3 or not 0 <= entry.stage < len(heightmap) or "stages_pass" not in arrays:
            raise InputError(f"scene file {path}: {heightmap_key} holds no stage {entry.stage} (a staged fit's arrays)")
        if int(arrays["stages_pass"][entry.stage]) == PASS_AFTER_REMOVAL:
            labels = "_after"
        heightmap = heightmap[entry.stage]
    elif heightmap.ndim == 3:
        raise InputError(f"scene file {path}: {heightmap_key} is a stack of stages: read_index(stages=True) reads it")
    for key in ("grasps", "quality"):
        if key + labels not in arrays:
            raise InputError(f"scene file {path} has no array '{key + labels}'")
    grasps = arrays["grasps" + labels].astype(np.float32)
    if grasps.size == 0:
        grasps = grasps.reshape(0, 5)
    quality = arrays["quality" + labels].astype(np.float32)
    if heightmap.ndim != 2:
        raise InputError(f"scene file {path}: {heightmap_key} has shape {heightmap.shape}, expected (H, W)")
    if grasps.ndim != 2 or grasps.shape[1] != 5:
        raise InputError(f"scene file {path}: grasps has shape {grasps.shape}, expected (K, 5)")
    if quality.shape != (grasps.shape[0],):
        raise InputError(f"scene file {path}: quality has shape {quality.shape}, expected ({grasps.shape[0]},)")
    meta: dict[str, Any] = {}
    if "meta" in arrays:
        try:
            meta = json.loads(str(arrays["meta"]))
        except json.JSONDecodeError as error:
            raise InputError(f"scene file {path}: meta is not a JSON string ({error})") from None
    return SceneData(heightmap, grasps, np.clip(quality, 0.0, 1.0), meta)
