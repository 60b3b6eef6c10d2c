"""NeRF engine speed and accuracy on this machine; prints one JSON object.

Field speed: encoding + tiny MLP, forward + backward + Adam on 2^18 points, ours (numba kernels and
fused Adam) timed in the same process as the plain-PyTorch yardstick `../shared/bench/naive_hashgrid.py`
(skipped if absent). Training speed: `--steps` steps of the cpu preset on an analytic 52-view 160×90
scene (a textured sphere on a checkered table, see tests/evonerf/nerf_scenes.py).

    .venv/bin/python -m bench.nerf [--device cuda] [--steps 1000] [--skip-training]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
YARDSTICK = ROOT.parent / "shared" / "bench" / "naive_hashgrid.py"


def _yardstick():
    if not YARDSTICK.is_file():
        return None
    spec = importlib.util.spec_from_file_location("naive_hashgrid", YARDSTICK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def field_mpts(device: str, n: int, steps: int = 6) -> float:
    """Million points/s of our encoding + 32→16→16 MLP with FusedAdam, buffers reused between steps."""
    from evonerf.nerf.encoding import HashEncoding
    from evonerf.nerf.optim import FusedAdam

    torch.manual_seed(0)
    enc = HashEncoding().to(device)
    mlp = nn.Sequential(nn.Linear(32, 16), nn.ReLU(), nn.Linear(16, 16)).to(device)
    opt = FusedAdam(list(enc.parameters()) + list(mlp.parameters()), lr=0.02, eps=1e-15)
    x = torch.rand(n, 3, device=device)
    times = []
    for _ in range(steps):
        if device == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        loss = mlp(enc(x)).square().mean()
        loss.backward()
        opt.step()
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return n / float(np.median(times[1:])) / 1e6


def training(device: str, steps: int) -> dict:
    import configs
    from evonerf.camera import Camera, look_at
    from evonerf.config import Config
    from evonerf.nerf.trainer import NeRFTrainer

    sys.path.insert(0, str(ROOT / "tests" / "evonerf"))
    from nerf_scenes import SPHERE_CENTRE, render_view

    config = configs.resolve(Config, "cpu")
    f = 0.5 * 160 / np.tan(np.radians(34.5))
    K = np.array([[f, 0, 80], [0, f, 45], [0, 0, 1]])
    cams = []
    for i in range(52):
        az = np.radians(-85 + 160 * (i % 18) / 17)
        el = np.radians(30 + 10 * (i // 18))
        eye = 0.55 * np.array([-np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        cams.append(Camera(K, look_at(eye, SPHERE_CENTRE * 0.5), 160, 90))
    held = cams[::8]
    trainer = NeRFTrainer(config.nerf, device=device, seed=0)
    for i, cam in enumerate(cams):
        if i % 8:
            trainer.add_frame(render_view(cam)[0], cam.T_world_cam, cam.K)
    start = time.perf_counter()
    trainer.train(steps)
    seconds = time.perf_counter() - start
    errs = []
    for cam in held:
        gt = render_view(cam)[1]
        _, d = cam.pixel_rays()
        err = trainer.render_depth(cam) - gt
        on_sphere = np.isfinite(gt) & (np.abs(gt - np.nanmedian(gt)) < 0.3)
        errs.append(err[on_sphere])
    e = np.concatenate(errs)
    return {
        "steps": steps,
        "steps_per_s": steps / seconds,
        "seconds_1000_steps": seconds * 1000 / max(steps, 1),
        "depth_rmse_objects_m": float(np.sqrt(np.nanmean(e**2))),
        "depth_missing_fraction": float(np.isnan(e).mean()),
        "train_points_per_s_in_training": trainer.points_trained / trainer.train_seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--points", type=int, default=2**18)
    parser.add_argument("--skip-training", action="store_true")
    args = parser.parse_args()
    if args.device == "cpu":
        torch.set_num_threads(2)
    out: dict = {"device": args.device, "points": args.points}
    out["train_points_per_s"] = field_mpts(args.device, args.points) * 1e6
    naive = _yardstick()
    if naive is not None and args.device == "cpu":
        from evonerf.nerf.encoding import HashEncoding

        out["naive_train_points_per_s"] = naive.train_mpts(naive.NaiveHashGrid(), args.points) * 1e6
        out["ours_in_yardstick_harness_points_per_s"] = naive.train_mpts(HashEncoding(), args.points) * 1e6
        out["speedup_vs_naive"] = out["train_points_per_s"] / out["naive_train_points_per_s"]
    else:
        out["naive_train_points_per_s"] = None
    if not args.skip_training:
        out.update(training(args.device, args.steps))
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


if __name__ == "__main__":
    main()
