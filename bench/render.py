"""Rendering speed: seconds per view at the cpu preset and seconds to compose a 3-object scene.

Usage: python -m bench.render [--views 10] [--variant scalar_rgb|llvm_ad_rgb|auto]
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import numpy as np

import configs
from datasets.render import SceneRenderer, sample_look
from datasets.scene import compose_scene
from datasets.trajectory import capture_poses, intrinsics
from evonerf.camera import Camera
from evonerf.config import Config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=10)
    parser.add_argument("--variant", default=None, help="Mitsuba variant (default: the preset's)")
    parser.add_argument("--preset", default="cpu")
    args = parser.parse_args()
    config = configs.resolve(Config, args.preset)
    if args.variant:
        config.render.variant = args.variant

    compose_times = []
    for seed in range(5):
        start = time.perf_counter()
        scene = compose_scene(config.scene, np.random.default_rng(seed), n_objects=3)
        compose_times.append(time.perf_counter() - start)

    rng = np.random.default_rng(0)
    scene = compose_scene(config.scene, rng, n_objects=3)
    look = sample_look(scene, config.render, rng)
    K = intrinsics(config.trajectory)
    t = config.trajectory
    poses = capture_poses(t)
    cameras = [
        Camera(K, poses[i], t.width_px, t.height_px) for i in np.linspace(0, len(poses) - 1, args.views).astype(int)
    ]
    start = time.perf_counter()
    renderer = SceneRenderer(scene, look, config.render)
    load_s = time.perf_counter() - start
    renderer.render(cameras[0], 0)  # warm-up (LLVM compiles its kernels on the first call)
    start = time.perf_counter()
    for i, camera in enumerate(cameras):
        renderer.render(camera, i)
    per_view = (time.perf_counter() - start) / len(cameras)
    print(
        json.dumps(
            {
                "seconds_per_view": round(per_view, 4),
                "seconds_compose_3_objects": round(float(np.median(compose_times)), 4),
                "seconds_load_scene": round(load_s, 4),
                "variant": renderer.variant,
                "width_px": t.width_px,
                "height_px": t.height_px,
                "spp": config.render.spp,
                "preset": args.preset,
                "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
