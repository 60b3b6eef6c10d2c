"""Speed of grasp labelling: robust wrench resistance evaluations per second and one object's labels.

Prints one JSON object. `robust_evals_per_s` counts grasps scored with `n_robust_samples` (10)
perturbations each, batched as `label_object` runs them (`robust_evals_per_cpu_s`: the same per second
of this process's CPU time, the figure to read on a busy machine; the code is single-threaded);
`robust_evals_per_s_single` calls
`robust_wrench_resistance` one grasp at a time. `seconds_label_object` labels one procedural
object on 10 stable poses × 1000 grasps (the Evo-NeRF B numbers, the config defaults).

    .venv/bin/python -m bench.grasps [--kind wineglass] [--seed 0]

"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from datasets.grasps import GraspConfig, sample_antipodal
from datasets.labels import label_object, scene_grasps
from datasets.objects import make_glassware
from datasets.quality import robust_wrench_resistance, robust_wrench_resistance_batch
from datasets.scene import SceneConfig, compose_scene, stable_poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kind", default="wineglass")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = GraspConfig()
    rng = np.random.default_rng(args.seed)
    mesh = make_glassware(args.kind, rng)
    poses, _ = stable_poses(mesh, config.n_stable_poses)
    load_before = os.getloadavg()[0]

    start = time.perf_counter()
    grasps = sample_antipodal(mesh, 1000, rng, config, poses[0])
    seconds_sample = time.perf_counter() - start
    gravity = poses[0][:3, :3].T @ np.array([0.0, 0.0, -1.0])

    robust_wrench_resistance_batch(mesh, grasps[:20], rng, config, gravity)  # warm caches (embree scene)
    start, cpu_start = time.perf_counter(), time.process_time()
    quality = robust_wrench_resistance_batch(mesh, grasps, rng, config, gravity)
    seconds_batch, cpu_batch = time.perf_counter() - start, time.process_time() - cpu_start

    n_single = 100
    start = time.perf_counter()
    for i in range(n_single):
        robust_wrench_resistance(mesh, grasps.grasp(i), rng, config, gravity)
    seconds_single = time.perf_counter() - start

    start, cpu_start = time.perf_counter(), time.process_time()
    labels = label_object(mesh, rng, config)
    seconds_label, cpu_label = time.perf_counter() - start, time.process_time() - cpu_start

    scene = compose_scene(SceneConfig(), np.random.default_rng(args.seed), n_objects=3)
    scene_labels = [label_object(o.mesh, rng, config, pose_indices=[o.stable_pose]) for o in scene.objects]
    start = time.perf_counter()
    kept = scene_grasps(scene, scene_labels, config, top_down=True)
    seconds_scene_filter = time.perf_counter() - start

    print(
        json.dumps(
            {
                "kind": args.kind,
                "n_robust_samples": config.n_robust_samples,
                "robust_evals_per_s": round(len(grasps) / seconds_batch, 1),
                "robust_evals_per_cpu_s": round(len(grasps) / cpu_batch, 1),
                "robust_evals_per_s_single": round(n_single / seconds_single, 1),
                "seconds_sample_1000_grasps": round(seconds_sample, 3),
                "seconds_label_object": round(seconds_label, 2),
                "cpu_seconds_label_object": round(cpu_label, 2),
                "label_object_grasps": len(labels),
                "label_object_poses": len(labels.poses),
                "mean_quality": round(float(quality.mean()), 4),
                "seconds_scene_filter_3_objects": round(seconds_scene_filter, 3),
                "scene_grasps_kept_top_down": len(kept),
                "scene_grasps_candidates": sum(len(lab) for lab in scene_labels),
                "load_average_1min_before": round(load_before, 2),
                "load_average_1min_after": round(os.getloadavg()[0], 2),
                "cpu_count": os.cpu_count(),
            }
        )
    )


if __name__ == "__main__":
    main()
