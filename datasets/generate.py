"""`evonerf dataset generate`: the synthetic glass dataset, one independent seeded scene at a time.

Per scene (Evo-NeRF B): compose 1–3 objects (from the mesh library's meshes of the scene's split), recall
or make their grasp labels (`datasets.library`), render the capture views with pose noise,
fit a NeRF for 1000 steps, render its top-down heightmap at transmittance 0.9 beside the ray-cast
ground truth, project the labels, write the record. With `dataset.stage_every` (the cpu preset) the NeRF is fitted
as the decluttering loop fits it, frame by frame, and a heightmap is kept at each of its checks and after an object
is taken away (`datasets.stages`): many training heightmaps from one fit. Scenes run in parallel on local processes or
on a Ray cluster; `index.jsonl` makes a killed run resumable.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import logging
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from tqdm import tqdm

import configs
from configs import InputError
from datasets import format as fmt
from datasets.grasps import GraspConfig
from datasets.render import RenderConfig
from datasets.scene import SceneConfig
from datasets.trajectory import TrajectoryConfig
from evonerf.nerf import flush_denormals
from evonerf.nerf.config import EvolveConfig, NeRFConfig
from evonerf.pointcloud import CloudConfig
from radnet.heightmap import HeightmapConfig
from sixdof.config import SixDofConfig

__all__ = ["DatasetConfig", "GeneratorConfig", "scene_seed", "scene_split", "generate_scene", "generate", "STAGES"]

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1
"""Linux prctl option: the signal a process gets when its parent dies"""

STAGES = ("compose", "labels", "render", "nerf", "sixdof", "write")
PREVIEW_VIEWS = 4
"""Capture views kept in each record (uint8 RGB) so `evonerf dataset show` can draw what the NeRF saw."""


@dataclass
class DatasetConfig:
    """How the Rad-Net dataset is generated."""

    n_views: int = 52
    """capture views rendered per scene — 52 recorded views, Evo-NeRF B (which rendered fewer); with `stage_every`,
    the frames of the staged capture (the loop's trajectory has 52)"""
    nerf_steps: int = 1000
    """NeRF training steps per scene — 1000, Evo-NeRF B"""
    depth_source: Literal["nerf", "gt"] = "nerf"
    """nerf: NeRF heightmaps beside ground truth; gt: ground truth only (fast, for ablations)"""
    test_fraction: float = 237 / 8667
    """share of scenes held out as the test split — 237 of 8667, Evo-NeRF B"""
    threads_per_scene: int = 1
    """torch threads a scene uses; results are identical for the same value on any backend (our choice)"""
    meshes_per_kind: int = 16
    """procedural meshes per kind in the mesh library scenes draw from, each labelled once per stable pose
    (Dex-Net's way) — our choice; 0: a new mesh for every object, labelled afresh"""
    test_meshes_per_kind: int = 2
    """library meshes per kind only test scenes place, so validation sees unseen objects — our choice"""
    library_seed: int = 0
    """seed of the mesh library and its labels, apart from the dataset seed so datasets share a label cache"""
    label_cache: str = ""
    """folder of cached library labels, shareable between datasets (keyed by mesh and config);
    empty: DATASET/labels"""
    stage_every: int = 0
    """0: the NeRF trains `nerf_steps` on all the views at once and one heightmap is kept (Evo-NeRF B); N >= 1:
    the frames arrive as in the decluttering loop, `steps_per_frame` steps after each, and a heightmap is kept
    every N frames and after the last (`datasets.stages`) — the loop checks every `declutter.early_stop_every`"""
    steps_per_frame: int = 19
    """NeRF steps after each frame when `stage_every` >= 1 — 19, the loop's clock: declutter.frame_interval_s /
    declutter.nerf_step_s = 0.5 / 0.026 s"""
    reset_frames: int = 24
    """when `stage_every` >= 1: one object is then taken away, the NeRF reset over it, and this many frames (at
    most `n_views`) of the changed table's next pass come in, a heightmap every `stage_every` — 24, our choice:
    the loop's next pass may stop from its 8th frame; 0: no second pass"""
    sixdof: bool = False
    """also sample 6-DoF candidates on each scene's ground-truth cloud and label them on the true meshes
    (`sixdof_*` arrays, what `evonerf train --model sixdof` reads) — off: Rad-Net needs none"""


@dataclass
class GeneratorConfig:
    """The sections of the root config (`evonerf.config.Config`) that dataset generation reads, by the same
    names: what `dataset.yaml` records and what travels to each worker, with no import of the root config."""

    seed: int = 0
    """the dataset seed"""
    device: str = "cpu"
    """torch device of the NeRF stage"""
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    grasps: GraspConfig = field(default_factory=GraspConfig)
    heightmap: HeightmapConfig = field(default_factory=HeightmapConfig)
    nerf: NeRFConfig = field(default_factory=NeRFConfig)
    evolve: EvolveConfig = field(default_factory=EvolveConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    sixdof: SixDofConfig = field(default_factory=SixDofConfig)

    @classmethod
    def of(cls, config) -> "GeneratorConfig":
        """The generator's sections of a root config (or of any object with those attributes)."""
        return cls(**{f.name: getattr(config, f.name) for f in dataclasses.fields(cls)})


def scene_seed(dataset_seed: int, index: int) -> int:
    """The seed of scene `index`: independent of every other scene, of the backend and of worker count."""
    return int(np.random.SeedSequence([dataset_seed, index]).generate_state(1)[0])


def scene_split(dataset_seed: int, index: int, test_fraction: float) -> str:
    """`test` or `train`, fixed by the dataset seed and scene index alone, so splits never mix."""
    draw = np.random.default_rng(np.random.SeedSequence([dataset_seed, index, 1])).random()
    return "test" if draw < test_fraction else "train"


@contextmanager
def _timed(seconds: dict[str, float], stage: str) -> Iterator[None]:
    """Record the seconds a stage takes into `seconds[stage]`."""
    start = time.perf_counter()
    try:
        yield
    finally:
        seconds[stage] = round(time.perf_counter() - start, 4)


def _nerf_heightmap(views, clean_poses, config, seed: int) -> np.ndarray:
    """Fit a NeRF on the views (recorded clean poses, refined while training) and render its heightmap."""
    from evonerf.nerf.trainer import NeRFTrainer
    from radnet.heightmap import HeightmapSpec

    trainer = NeRFTrainer(config.nerf, device=config.device, seed=seed)
    for view, T_world_cam in zip(views, clean_poses):
        trainer.add_frame(view.rgb, T_world_cam, view.camera.K)
    trainer.train(config.dataset.nerf_steps, progress=False)
    return trainer.render_heightmap(HeightmapSpec.from_config(config.heightmap).pixel_centres_world())


@functools.lru_cache(maxsize=2)
def _library(kinds: tuple[str, ...], meshes_per_kind: int, test_meshes_per_kind: int, seed: int):
    """The mesh library, made once per worker process."""
    from datasets.library import MeshLibrary

    return MeshLibrary(kinds, meshes_per_kind, test_meshes_per_kind, seed)


def _new_label_store(config, cache_dir: Path | None):
    from datasets.library import TopDownLabels

    return TopDownLabels(config.grasps, config.heightmap.metres_per_px, config.dataset.library_seed, cache_dir)


_STORES: dict[str, object] = {}
"""label stores of this worker process by (config, cache folder), so a worker reads each cached label once"""


def _label_store(config, cache_dir: Path | None):
    key = repr((config.grasps, config.heightmap.metres_per_px, config.dataset.library_seed, cache_dir))
    if key not in _STORES:
        _STORES[key] = _new_label_store(config, cache_dir)
    return _STORES[key]


def _sixdof_arrays(scene, config, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """6-DoF candidates on the scene's ground-truth cloud (the capture views' true depth), labelled on its meshes."""
    from datasets.trajectory import capture_poses, intrinsics, view_poses
    from evonerf.camera import Camera
    from evonerf.pointcloud import fuse_depths
    from evonerf.rgbd import true_depth
    from sixdof.candidates import context_points, sample_candidates
    from sixdof.labels import label_candidates

    t = dataclasses.replace(config.trajectory, n_views=config.dataset.n_views)
    K = intrinsics(t)
    cameras = [Camera(K, view_poses(T, t, rng)[0], t.width_px, t.height_px) for T in capture_poses(t)]
    cloud = fuse_depths([true_depth(scene, c) for c in cameras], cameras, config.cloud)
    candidates = sample_candidates(cloud, config.grasps.gripper, config.sixdof, rng)
    quality, object_ids = label_candidates(scene, candidates, config.grasps, rng)
    return {
        "sixdof_context": context_points(cloud, candidates, config.sixdof, rng).astype(np.float16),
        "sixdof_T_world_grasp": candidates.T_world_grasp.astype(np.float32),
        "sixdof_widths": candidates.widths.astype(np.float32),
        "sixdof_quality": quality.astype(np.float32),
        "sixdof_object_ids": object_ids.astype(np.int32),
    }


def generate_scene(root: str | Path, index: int, config_data: dict, objects_dir: str | None = None) -> dict:
    """Make and write scene `index` of the dataset at `root`; returns its `index.jsonl` line.

    A scene that fails returns a line with `"status": "failed"` and the error instead of raising, so
    one bad scene never stops a long run. Arguments are plain data so the call travels to any worker.
    """
    import numba
    import torch

    from datasets.capture import render_capture
    from datasets.heightmap import gt_heightmap
    from datasets.labels import label_scene
    from datasets.objects import load_objects_dir
    from datasets.render import sample_look
    from datasets.scene import compose_scene, resting_side
    from radnet.heightmap import HeightmapSpec

    config = configs.from_dict(GeneratorConfig, config_data)
    # This thread's float mode before any pool starts: Ray may have imported this module on another thread.
    flush_denormals()
    # Fix both thread pools: parallel float sums depend on how work is split, and Ray pins its own.
    torch.set_num_threads(config.dataset.threads_per_scene)
    numba.set_num_threads(min(config.dataset.threads_per_scene, numba.config.NUMBA_NUM_THREADS))
    seed = scene_seed(config.seed, index)
    # Each stage draws from its own stream, so skipping one (depth_source: gt) leaves the others unchanged.
    # labels: the store's seed
    compose_seq, _, render_seq, nerf_seq, sixdof_seq = np.random.SeedSequence(seed).spawn(5)
    entry = {
        "id": fmt.scene_id(index),
        "split": scene_split(config.seed, index, config.dataset.test_fraction),
        "file": fmt.scene_file(index),
        "seed": seed,
    }
    seconds: dict[str, float] = {}
    try:
        with _timed(seconds, "compose"):
            meshes, cache_dir = None, None
            if objects_dir:
                meshes = load_objects_dir(objects_dir)
            elif config.dataset.meshes_per_kind > 0:
                d = config.dataset
                library = _library(tuple(config.scene.kinds), d.meshes_per_kind, d.test_meshes_per_kind, d.library_seed)
                meshes = library.split(entry["split"])
                cache_dir = Path(d.label_cache) if d.label_cache else Path(root) / "labels"
            compose_rng = np.random.default_rng(compose_seq)
            scene = compose_scene(config.scene, compose_rng, meshes=meshes)
            look = sample_look(scene, config.render, compose_rng)
        spec = HeightmapSpec.from_config(config.heightmap)
        with _timed(seconds, "labels"):
            # fresh procedural meshes are never seen again: their labels are not worth keeping
            store = _label_store(config, cache_dir) if meshes is not None else _new_label_store(config, None)
            grasps, quality, label_objects = label_scene(scene, store, spec)
        arrays: dict[str, np.ndarray] = {}
        stages = None  # the facts of each kept NeRF state of a staged fit
        if config.dataset.depth_source == "nerf" and config.dataset.stage_every > 0:
            arrays, stages = _staged_arrays(scene, look, config, store, spec, render_seq, nerf_seq, seconds)
        elif config.dataset.depth_source == "nerf":
            trajectory = dataclasses.replace(config.trajectory, n_views=config.dataset.n_views)
            with _timed(seconds, "render"):
                views, clean = render_capture(
                    scene, look, trajectory, config.render, np.random.default_rng(render_seq), progress=False
                )
            with _timed(seconds, "nerf"):
                arrays["heightmap_nerf"] = _nerf_heightmap(views, clean, config, int(nerf_seq.generate_state(1)[0]))
            arrays["preview_rgb"] = _preview(views)
        if config.dataset.sixdof:
            with _timed(seconds, "sixdof"):
                arrays.update(_sixdof_arrays(scene, config, np.random.default_rng(sixdof_seq)))
        with _timed(seconds, "write"):  # the ground-truth heightmap, then the record
            arrays["heightmap_gt"] = gt_heightmap(scene, spec, config.nerf.depth_max_height_m)
            arrays.update(
                grasps=grasps.astype(np.float32), quality=quality.astype(np.float32), object_ids=label_objects
            )
            meta = {
                "seed": seed,
                "metres_per_px": spec.metres_per_px,
                "size_px": spec.size_px,
                "centre_xy": list(spec.centre_xy),
                "depth_source": config.dataset.depth_source,
                "stages": stages,
                "objects": [
                    {
                        "object_id": o.object_id,
                        "kind": o.kind,
                        "mesh": o.mesh.metadata.get("library_mesh"),
                        "stable_pose": o.stable_pose,
                        "T_world_obj": np.asarray(o.T_world_obj).tolist(),
                    }
                    for o in scene.objects
                ],
                "camera": {
                    "trajectory": config.trajectory.kind,
                    "n_views": config.dataset.n_views,
                    "width_px": config.trajectory.width_px,
                    "height_px": config.trajectory.height_px,
                },
            }
            fmt.write_scene(root, index, arrays, meta)
        entry.update(
            status="ok",
            n_objects=len(scene.objects),
            kinds=[o.kind for o in scene.objects],
            objects=[
                {
                    "kind": o.kind,
                    "resting": resting_side(o.T_world_obj),
                    "covered": bool(np.any(quality[label_objects == o.object_id] >= config.grasps.min_quality)),
                }
                for o in scene.objects
            ],
            stages=len(stages or ()),
            n_grasps=int(len(quality)),
            mean_quality=round(float(quality.mean()), 4) if len(quality) else 0.0,
        )
    except Exception as error:  # recorded in the index with its cause, never silently dropped
        log.debug("scene %d failed:\n%s", index, traceback.format_exc())
        entry.update(status="failed", error=f"{type(error).__name__}: {error}")
    entry["seconds"] = seconds
    return entry


def _staged_arrays(scene, look, config, store, spec, render_seq, nerf_seq, seconds: dict) -> tuple[dict, list]:
    """The record's arrays of an incremental fit (`datasets.stages`) — each stage's heightmap, and the table after
    one object was taken away with its own ground truth and labels — and each stage's facts for `meta`."""
    from datasets.heightmap import gt_heightmap
    from datasets.labels import label_scene
    from datasets.stages import PASS_COMPOSED, removed_scene, staged_heightmaps

    removal_seq, fit_seq = nerf_seq.spawn(2)
    removed = scene.objects[int(np.random.default_rng(removal_seq).integers(len(scene.objects)))].object_id
    if len(scene.objects) == 1:
        removed = None  # the loop plans on no bare table: its last object gone, the round is over
    stages, views, fit_seconds = staged_heightmaps(
        scene, look, config, np.random.default_rng(render_seq), int(fit_seq.generate_state(1)[0]), removed
    )
    seconds.update(fit_seconds)
    composed = [s for s in stages if s.pass_index == PASS_COMPOSED]
    arrays = {
        "heightmap_nerf": composed[-1].heightmap_m,
        "stages_heightmap_nerf": np.stack([s.heightmap_m for s in stages]),
        "stages_pass": np.array([s.pass_index for s in stages], dtype=np.int8),
        "preview_rgb": _preview(views),
    }
    facts = [{"pass": s.pass_index, "frames": s.frames, "frames_held": s.frames_held, "steps": s.steps} for s in stages]
    if removed is not None and len(composed) < len(stages):
        after = removed_scene(scene, removed)
        grasps, quality, object_ids = label_scene(after, store, spec)
        arrays.update(
            heightmap_gt_after=gt_heightmap(after, spec, config.nerf.depth_max_height_m),
            grasps_after=grasps.astype(np.float32),
            quality_after=quality.astype(np.float32),
            object_ids_after=object_ids,
            removed_object_id=np.int32(removed),
        )
    return arrays, facts


def _preview(views) -> np.ndarray:
    """(PREVIEW_VIEWS, H, W, 3) uint8 of capture views spread over the trajectory."""
    picks = np.linspace(0, len(views) - 1, min(PREVIEW_VIEWS, len(views))).round().astype(int)
    return np.stack([np.rint(views[i].rgb * 255).astype(np.uint8) for i in picks])


Job = tuple[str, int, dict, str | None]


def _run_local(jobs: list[Job], workers: int) -> Iterator[dict]:
    if workers <= 1:
        for job in jobs:
            yield generate_scene(*job)
        return
    # spawn, not fork: forked torch/numba thread pools can deadlock in the child. On Ctrl-C or a kill the scenes
    # not recorded in the index are dropped (a resume redoes them; every file is written atomically).
    pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_worker_init)
    try:
        for future in as_completed([pool.submit(generate_scene, *job) for job in jobs]):
            yield future.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _worker_init() -> None:
    """Workers ignore Ctrl-C (the parent takes it) and, on Linux, die with the parent however it ends: otherwise
    a killed run's workers went on with the scenes queued to them, writing files the index never records."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _run_ray(jobs: list[Job], address: str | None, threads: int) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray needs Ray: pip install 'evonerf[ray]'") from None
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    remote = ray.remote(num_cpus=threads)(generate_scene)
    pending = [remote.remote(*job) for job in jobs]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


def _statistics(entries: dict[str, dict]) -> dict:
    ok = [e for e in entries.values() if e["status"] == "ok"]
    seconds = {
        s: round(float(np.mean([e["seconds"][s] for e in ok if s in e["seconds"]])), 3)
        for s in STAGES
        if any(s in e["seconds"] for e in ok)
    }
    return {
        "counts": {"ok": len(ok), "failed": sum(e["status"] == "failed" for e in entries.values())},
        "splits": {split: sum(e["split"] == split for e in ok) for split in ("train", "test")},
        "seconds_per_stage": seconds,
        "labels": {
            "grasps_per_scene": round(float(np.mean([e["n_grasps"] for e in ok])), 2) if ok else 0.0,
            "mean_quality": round(float(np.mean([e["mean_quality"] for e in ok])), 4) if ok else 0.0,
            "objects_per_scene": round(float(np.mean([e["n_objects"] for e in ok])), 3) if ok else 0.0,
        },
        "coverage": _coverage([o for e in ok for o in e.get("objects", [])]),
    }


def _coverage(objects: list[dict]) -> dict:
    """Objects with a top-down label that holds / objects, by kind and by resting pose."""

    def share(group: list[dict]) -> dict:
        return {"covered": sum(o["covered"] for o in group), "objects": len(group)}

    return {
        "all": share(objects),
        "by_kind": {k: share([o for o in objects if o["kind"] == k]) for k in sorted({o["kind"] for o in objects})},
        "by_resting": {
            r: share([o for o in objects if o["resting"] == r]) for r in sorted({o["resting"] for o in objects})
        },
    }


def _normalised(config_data) -> dict | None:
    """A `dataset.yaml`'s config as this code writes it: fields added since it was made take their defaults."""
    try:
        return configs.to_dict(configs.from_dict(GeneratorConfig, config_data or {}))
    except configs.ConfigError:  # a field this code does not know: made by other code
        return None


def _check(d: DatasetConfig) -> None:
    """Refuse a dataset config that no scene could be made with, before any scene starts."""
    if d.n_views < 1:
        raise InputError(f"dataset.n_views must be at least 1, got {d.n_views}")
    if d.stage_every < 0:
        raise InputError(f"dataset.stage_every must be 0 (one heightmap) or a frame count, got {d.stage_every}")
    if d.stage_every and d.steps_per_frame < 1:
        raise InputError(f"dataset.steps_per_frame must be at least 1, got {d.steps_per_frame}")
    if d.stage_every and d.reset_frames < 0:
        raise InputError(f"dataset.reset_frames must be at least 0, got {d.reset_frames}")


def generate(
    root: str | Path,
    n_scenes: int,
    config,
    workers: int = 1,
    backend: Literal["local", "ray"] = "local",
    address: str | None = None,
    retry_failed: bool = False,
    objects_dir: str | Path | None = None,
    progress: bool = True,
    on_entry: Callable[[dict], None] | None = None,
) -> dict:
    """Generate (or resume) a dataset of `n_scenes` scenes at `root`; returns the statistics.

    `config` is a `GeneratorConfig` or any config with its sections (the root `evonerf.config.Config`).
    Scenes already complete in `index.jsonl` are skipped, unfinished ones are redone, failed ones are
    retried only with `retry_failed`. Resuming with a different config is refused.
    """
    root = Path(root)
    if n_scenes < 1:
        raise InputError(f"--scenes must be at least 1, got {n_scenes}")
    config = GeneratorConfig.of(config)
    _check(config.dataset)
    config_data = configs.to_dict(config)
    info_path = root / "dataset.yaml"
    if info_path.is_file():
        previous = yaml.safe_load(info_path.read_text()) or {}
        if _normalised(previous.get("config")) != config_data:
            raise InputError(
                f"{root} holds a dataset made with another config; resume with the same options or use a new --out"
            )
    (root / "scenes").mkdir(parents=True, exist_ok=True)
    configs.save_yaml(config, root / "config.yaml")
    info = {"version": fmt.FORMAT_VERSION, "scenes_requested": n_scenes, "config": config_data}
    configs.atomic_write(info_path, yaml.safe_dump(info, sort_keys=False))

    latest = fmt.latest_index(root)
    todo = []
    for i in range(n_scenes):
        status = latest.get(fmt.scene_id(i), {}).get("status")
        done = status == "ok" and (root / fmt.scene_file(i)).is_file()
        if not done and (status != "failed" or retry_failed):
            todo.append(i)
    jobs = [(str(root), i, config_data, str(objects_dir) if objects_dir else None) for i in todo]
    log.info("%s: %d of %d scenes to make", root, len(jobs), n_scenes)
    runner = (
        _run_ray(jobs, address, config.dataset.threads_per_scene) if backend == "ray" else _run_local(jobs, workers)
    )
    with tqdm(total=n_scenes, initial=n_scenes - len(jobs), desc="scenes", unit="scene", disable=not progress) as bar:
        for entry in runner:
            fmt.append_index(root, entry)
            if on_entry is not None:
                on_entry(entry)
            if entry["status"] == "failed":
                log.warning("scene %s failed: %s", entry["id"], entry["error"])
            bar.update(1)
    entries = fmt.compact_index(root)
    stats = _statistics(entries)
    info.update(stats)
    configs.atomic_write(info_path, yaml.safe_dump(info, sort_keys=False))
    return stats
