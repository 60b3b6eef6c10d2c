"""Rad-Net speed on CPU: one 128×128 heightmap through both exported nets, and training throughput.

Prints one JSON object: `infer_ms` (median of `predict` with k=1 on the exported net: location map, NMS,
one rotation patch), `infer_equivariant_ms` (the same on the e2cnn modules), `train_samples_per_s`
(heightmaps per second of a location + rotation training step at batch 32 / 64) and the preset used.
Usage: .venv/bin/python -m bench.radnet [--preset cpu|paper] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import configs
from evonerf.config import Config
from radnet import RadNet
from radnet.inference import extract_patches, predict


def _median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1000)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    config = configs.resolve(Config, args.preset)
    with torch.random.fork_rng():
        torch.manual_seed(0)
        net = RadNet(config.radnet)
    rng = np.random.default_rng(0)
    heightmap = np.zeros((128, 128), dtype=np.float32)
    heightmap[40:80, 50:90] = rng.uniform(0.05, 0.1, (40, 40)).astype(np.float32)
    exported = net.export()
    with torch.no_grad():
        infer_ms = _median_ms(lambda: predict(exported, heightmap, 0.0045, k=1), args.repeats)
        infer_eq_ms = _median_ms(lambda: predict(net, heightmap, 0.0045, k=1), max(3, args.repeats // 4))
    net.train()
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    batch = torch.rand(32, 1, 128, 128) * 0.1
    centres = torch.stack([torch.randint(32, (64,)), torch.randint(128, (64,)), torch.randint(128, (64,))], 1)

    def step() -> None:
        loss = net.location(batch).mean() + net.rotation(extract_patches(batch, centres, net.config.patch_px)).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    step_ms = _median_ms(step, 3)
    print(
        json.dumps(
            {
                "preset": args.preset,
                "infer_ms": round(infer_ms, 2),
                "infer_equivariant_ms": round(infer_eq_ms, 2),
                "train_samples_per_s": round(32 / (step_ms / 1000), 2),
                "torch_threads": torch.get_num_threads(),
            }
        )
    )


if __name__ == "__main__":
    main()
