"""One decluttering round: capture and NeRF training interleaved on a simulated clock, early stop, grasp, reset.

A round is one method clearing one scene in one capture mode. Each attempt is a capture pass along the
trajectory: a frame arrives every `frame_interval_s` of simulated time and the NeRF trains
`frame_interval_s / nerf_step_s` steps before the next; every `early_stop_every` frames Rad-Net reads the
0.9-transmittance heightmap and, in early mode, capture stops once it is confident enough. Then the method's
planner grasps, the simulator executes, and the regions where the table changed are reset in the evolving NeRF.
Each round records which objects have a top-down label that holds (coverage), so a failure on an object no grasp
can take is told apart from a planner's.
"""

from __future__ import annotations

import logging
import math
import time
import zlib
from pathlib import Path

import numpy as np

from configs import InputError
from datasets.heightmap import floater_fraction, footprint_error, gt_heightmap, object_errors
from datasets.library import TopDownLabels
from datasets.scene import resting_side
from datasets.trajectory import capture_poses, intrinsics, view_poses
from evonerf.camera import Camera
from evonerf.declutter.methods import build_method
from evonerf.declutter.table import SimTable
from evonerf.nerf.evolve import removal_box
from evonerf.planners.label import coverage
from radnet.heightmap import HeightmapSpec
from sixdof.candidates import SixDofGrasp

__all__ = ["run_round", "scene_seed", "steps_per_frame", "reset_boxes", "pick_grasp"]

log = logging.getLogger(__name__)


def scene_seed(seed: int, scene: int) -> int:
    """The seed of scene `scene` of a run: the same table for every method and capture mode."""
    return int(np.random.SeedSequence([seed, scene]).generate_state(1)[0])


def _seed(*parts: int | str) -> int:
    words = [zlib.crc32(p.encode()) if isinstance(p, str) else int(p) for p in parts]
    return int(np.random.SeedSequence(words).generate_state(1)[0] % 2**31)


def steps_per_frame(config) -> int:
    """NeRF steps between two frames: as many as the simulated step time allows."""
    c = config.declutter
    if not (c.nerf_step_s > 0 and c.frame_interval_s > 0):
        raise InputError("declutter.nerf_step_s and declutter.frame_interval_s must be positive")
    return int(math.floor(c.frame_interval_s / c.nerf_step_s + 1e-9))


def reset_boxes(before: dict[int, np.ndarray], after: dict[int, np.ndarray], config, grasp=None):
    """World boxes (box_min, box_max) to reset after an attempt, each from `evonerf.nerf.evolve.removal_box`.

    An object that left the table gets the box of its footprint widened by the executed grasp's open jaws; one
    that moved more than `declutter.moved_tolerance_m` gets a box where it was and one where it is now.

    Args:
        before, after: `{object_id: (2, 3) world bounds}` of the objects on the table (`SimTable.boxes`).
        config: the root config (sections evolve and declutter).
        grasp: the executed `TopDownGrasp`, or None.
    """
    boxes = []
    jaws = np.zeros((0, 2)) if grasp is None else grasp.open_jaws_xy()
    for object_id, box in before.items():
        now = after.get(object_id)
        if now is None:
            boxes.append(removal_box(np.concatenate([box[:, :2], jaws]), config.evolve))
        elif np.abs(now - box).max() > config.declutter.moved_tolerance_m:
            boxes += [removal_box(b[:, :2], config.evolve) for b in (box, now)]
    return boxes


def pick_grasp(grasps: list, failed: list, exclusion_m: float):
    """The best of the planned `grasps` whose centre is not within `exclusion_m` of a grasp in `failed` (grasps
    that failed on this same table); the best planned one if all are; None if none was planned."""
    for grasp in grasps:
        if all(math.hypot(grasp.x - f.x, grasp.y - f.y) > exclusion_m for f in failed):
            return grasp
    return grasps[0] if grasps else None


def _rounded(record: dict) -> dict:
    """A record's floats to the micrometre, as every figure in the loop's records."""
    return {k: round(v, 6) if isinstance(v, float) else v for k, v in record.items()}


def _grasp_json(grasp) -> dict:
    record = {k: round(float(getattr(grasp, k)), 6) for k in ("x", "y", "z", "theta", "width")}
    if isinstance(grasp, SixDofGrasp):
        record["T_world_grasp"] = np.round(grasp.T_world_grasp, 6).tolist()
    return record


def run_round(
    config,
    net,
    method_name: str,
    capture: str,
    scene: int,
    meshes=None,
    picture_dir: Path | None = None,
    progress=None,
    labels=None,
    service=None,
) -> tuple[list[dict], dict]:
    """Run one round; returns its grasp records (one per attempt) and its round record.

    Args:
        config: the root config (sections declutter, scene, trajectory, render, sim, grasps, nerf, heightmap,
            predict, planner, rgbd, evolve).
        net: the Rad-Net planning (and judging the early stop).
        method_name: one of `evonerf.declutter.METHODS`.
        capture: "early" or "full" ("none" for a method that takes no frames).
        scene: index of the scene in the run (its seed is `scene_seed(config.seed, scene)`).
        meshes: user meshes by name instead of procedural glassware.
        picture_dir: where the per-grasp pictures go (None: no pictures).
        progress: a tqdm bar to post the round's state to, or None.
        labels: the `TopDownLabels` store for coverage and the `label` method; None makes one for this round.
        service: an `evonerf.client.Client`: the `evonerf` method runs in the service it talks to.
    """
    c = config.declutter
    key = {"method": method_name, "capture": capture, "scene": scene}
    spec = HeightmapSpec.from_config(config.heightmap)
    labels = labels or TopDownLabels(config.grasps, spec.metres_per_px, config.seed)
    n_steps = steps_per_frame(config)
    table = SimTable(
        scene_seed(config.seed, scene),
        c.n_objects,
        config.scene,
        config.render,
        config.sim,
        config.grasps.gripper,
        c,
        meshes,
    )
    seed = _seed(config.seed, scene, method_name)
    if service is not None and method_name == "evonerf":
        from evonerf.declutter.remote import service_method

        method = service_method(service, config, seed)
    else:
        method = build_method(method_name, config, net, seed, table, labels)
    K = intrinsics(config.trajectory)
    clean_poses = capture_poses(config.trajectory) if method.perception.takes_frames else []
    kinds = [table.kind(i) for i in sorted(table.world.bodies)]
    covered = coverage(labels, table.scene(), config.grasps.min_quality)
    objects = [
        dict(object_id=o.object_id, kind=o.kind, resting=resting_side(o.T_world_obj), covered=covered[o.object_id])
        for o in table.scene().objects
    ]
    if method.reads == "cloud":  # which objects a 6-DoF grasp can take, beside the top-down coverage
        from evonerf.planners.sixdof import sixdof_coverage

        cameras = [Camera(K, T, config.trajectory.width_px, config.trajectory.height_px) for T in clean_poses]
        covered_sixdof = sixdof_coverage(table.scene(), cameras, config, np.random.default_rng(seed))
        for o in objects:
            o["covered_sixdof"] = covered_sixdof[o["object_id"]]
    records: list[dict] = []
    failures_in_row = 0
    failed_here: list = []  # failed grasps since the table last changed
    end = "cleared"
    try:
        while table.world.bodies:
            if c.protocol == "evonerf" and len(records) >= table.n_objects:
                end = "attempts_used"
                break
            if c.protocol == "vgn" and failures_in_row >= c.max_failures:
                end = "failures"
                break
            attempt = len(records)
            record = dict(key, attempt=attempt)
            rng = np.random.default_rng(_seed(config.seed, scene, "pass", attempt))
            perception = method.perception
            compute_s, frames, trace = 0.0, 0, []
            start = time.perf_counter()
            perception.begin_pass()
            steps_before = perception.steps
            compute_s += time.perf_counter() - start
            for T_planned in clean_poses:
                T_recorded, T_true = view_poses(T_planned, config.trajectory, rng)
                camera = Camera(K, T_true, config.trajectory.width_px, config.trajectory.height_px)
                perception.observe(table, camera, T_recorded, int(rng.integers(2**31)))
                frames += 1
                start = time.perf_counter()
                perception.train(n_steps)
                check = (
                    frames % c.early_stop_every == 0
                    and frames >= c.early_stop_min_frames
                    and perception.frames_held >= c.early_stop_min_views
                )
                confident = False
                if check and frames < len(clean_poses):
                    grasps, _ = method.judge.plan(perception.heightmap(table), spec)
                    confidence = float(grasps[0].confidence) if grasps else 0.0
                    trace.append([frames, round(confidence, 6)])
                    confident = confidence >= c.early_stop_confidence
                compute_s += time.perf_counter() - start
                if progress is not None:
                    progress.set_postfix_str(f"{method_name}/{capture} scene {scene} grasp {attempt} frame {frames}")
                if capture == "early" and confident:
                    break
            start = time.perf_counter()
            perception.train(max(0, c.min_pass_steps - (perception.steps - steps_before)))
            heightmap = perception.heightmap(table)
            if method.reads == "cloud":
                grasps, _ = method.planner.plan(perception.cloud(table))
            else:
                grasps, _ = method.planner.plan(heightmap, spec)
            compute_s += time.perf_counter() - start
            now = table.scene()
            truth = gt_heightmap(now, spec)
            heightmap_error, floaters = footprint_error(heightmap, truth), floater_fraction(heightmap, truth)
            record.update(
                heightmap_error_m=None if heightmap_error is None else round(heightmap_error, 6),
                heightmap_floaters=None if floaters is None else round(floaters, 4),
                heightmap_objects=[_rounded(o) for o in object_errors(heightmap, now, spec)],
                frames_captured=frames,
                early_stopped=frames < len(clean_poses),
                nerf_steps=perception.steps - steps_before,
                capture_s=round(frames * c.frame_interval_s, 6),
                confidence_trace=trace,
            )
            before = table.boxes()
            grasp = pick_grasp(grasps, failed_here, c.retry_exclusion_m)
            if grasp is not None:
                outcome = table.world.execute_grasp(grasp)
                object_id = (
                    outcome.object_id if outcome.object_id is not None else table.nearest_object(grasp.x, grasp.y)
                )
                record.update(
                    object_id=object_id,
                    object_kind=table.kind(object_id) if object_id is not None else None,
                    object_covered=covered.get(object_id) if object_id is not None else None,
                    grasp=_grasp_json(grasp),
                    confidence=round(float(grasp.confidence), 6),
                    success=bool(outcome.success),
                    reason=outcome.reason,
                )
                if outcome.collided_with is not None:
                    record.update(collided_with=outcome.collided_with, collision_z_m=outcome.collision_z_m)
            else:
                record.update(
                    object_id=None, object_kind=None, object_covered=None, grasp=None, confidence=0.0, success=False
                )
                record["reason"] = "no_grasp"
            changed = reset_boxes(before, table.boxes(), config, grasp)
            perception.after_grasp(grasp, record["success"], changed)
            failed_here = [] if changed else failed_here + ([grasp] if grasp is not None else [])
            record["compute_s"] = round(compute_s, 3)
            failures_in_row = 0 if record["success"] else failures_in_row + 1
            if picture_dir is not None:
                from evonerf.declutter.report import grasp_picture

                name = f"{method_name}_{capture}_scene{scene:03d}_grasp{attempt:02d}.png"
                grasp_picture(picture_dir / name, heightmap, method.judge.heatmap(heightmap, spec), spec, grasp, record)
                record["picture"] = f"{picture_dir.name}/{name}"
            records.append(record)
            log.debug("round %s attempt %d: %s", key, attempt, record["reason"])
            if grasp is None and not method.perception.takes_frames:  # the same table gives the same empty plan
                end = "no_grasp"
                break
    finally:
        table.close()
        if hasattr(method.perception, "close"):
            method.perception.close()
    successes = sum(r["success"] for r in records)
    round_record = dict(
        key,
        n_objects=table.n_objects,
        kinds=kinds,
        objects=objects,
        covered=sum(covered.values()),
        **({"covered_sixdof": sum(o["covered_sixdof"] for o in objects)} if method.reads == "cloud" else {}),
        attempts=len(records),
        successes=successes,
        cleared=successes,
        cleared_all=successes == table.n_objects,
        end=end,
        frames_captured=sum(r["frames_captured"] for r in records),
        nerf_steps=sum(r["nerf_steps"] for r in records),
        capture_s=round(sum(r["capture_s"] for r in records), 6),
        compute_s=round(sum(r["compute_s"] for r in records), 3),
    )
    return records, round_record
