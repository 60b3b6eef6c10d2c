"""Speed of the pybullet simulator: V-HACD per glassware kind (cold cache), world build, one grasp.

Prints one JSON object: seconds of wall time per decomposition and per grasp execution, and the
simulated seconds a grasp takes. Run: `.venv/bin/python -m bench.sim [--repeats N]`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time

import numpy as np
import trimesh

from datasets.objects import GLASS_KINDS, make_glassware
from datasets.scene import Scene, SceneObject
from evonerf.sim import SimConfig, World, convex_decomposition
from evonerf.sim.decomposition import read_parts
from radnet.heightmap import TopDownGrasp


def _box_scene() -> Scene:
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.08)).apply_translation((0.0, 0.0, 0.04))
    return Scene([SceneObject(1, "box", box, np.eye(4))])


def _rim_grasp(mesh: trimesh.Trimesh) -> TopDownGrasp:
    height = mesh.bounds[1, 2]
    rim = np.linalg.norm(mesh.vertices[mesh.vertices[:, 2] > height - 1e-6, :2], axis=1)
    return TopDownGrasp((rim.max() + rim.min()) / 2, 0.0, height - 0.012, 0.0, rim.max() - rim.min(), 1.0)


def _time_grasp(scene: Scene, grasp: TopDownGrasp, config: SimConfig, repeats: int) -> dict:
    build, execute, outcome = [], [], None
    for _ in range(repeats):
        start = time.perf_counter()
        world = World.from_scene(scene, config)
        build.append(time.perf_counter() - start)
        start = time.perf_counter()
        outcome = world.execute_grasp(grasp)
        execute.append(time.perf_counter() - start)
        world.close()
    return {
        "outcome": outcome.reason,
        "sim_seconds": round(outcome.sim_seconds, 4),
        "wall_seconds_median": round(float(np.median(execute)), 4),
        "build_wall_seconds_median": round(float(np.median(build)), 4),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5, help="grasp executions timed per case")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        config = SimConfig(cache_dir=cache)
        decompositions = {}
        for kind in GLASS_KINDS:
            mesh = make_glassware(kind, np.random.default_rng(0))
            start = time.perf_counter()
            path = convex_decomposition(
                mesh,
                cache,
                config.vhacd_resolution,
                config.vhacd_concavity,
                config.vhacd_max_vertices,
                config.shrinkwrap_spacing_m,
                kind,
            )
            decompositions[kind] = {
                "wall_seconds": round(time.perf_counter() - start, 3),
                "parts": len(read_parts(path)),
                "faces": len(mesh.faces),
            }
        tumbler = make_glassware("tumbler", np.random.default_rng(0))
        cases = {
            "box_centre": (_box_scene(), TopDownGrasp(0.0, 0.0, 0.06, 0.0, 0.04, 1.0)),
            "box_beside": (_box_scene(), TopDownGrasp(0.06, 0.0, 0.06, 0.0, 0.04, 1.0)),
            "tumbler_rim": (Scene([SceneObject(1, "tumbler", tumbler, np.eye(4))]), _rim_grasp(tumbler)),
        }
        grasps = {name: _time_grasp(scene, grasp, config, args.repeats) for name, (scene, grasp) in cases.items()}
    result = {
        "timestep_s": config.timestep_s,
        "vhacd_resolution": config.vhacd_resolution,
        "decomposition_cold_cache": decompositions,
        "grasp": grasps,
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpu_count": os.cpu_count(),
        "steps_per_sim_second": math.ceil(1 / config.timestep_s),
    }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
