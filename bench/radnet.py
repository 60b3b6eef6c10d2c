"""Rad-Net speed on CPU: one 128×128 heightmap through both exported nets, and training throughput.

Prints one JSON object: `infer_ms` (median of `predict` with k=1 on the exported net: location map, NMS,
one rotation patch), `infer_equivariant_ms` (the same on the e2cnn modules), `train_samples_per_s`
(heightmaps per second of a location + rotation training step at batch 32 / 64, in the preset's
`train.precision` as this machine resolves `auto`) and, measured in the same run,
`reference_train_samples_per_s`: the same step of the cpu preset's architecture before issue 14 (widths
4-8-16-32 / 4-8-8-16 at full resolution, float32).
Usage: .venv/bin/python -m bench.radnet [--preset cpu|paper] [--repeats N]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time

import numpy as np
import torch

import configs
from evonerf.config import Config
from radnet import RadNet, RadNetConfig
from radnet.inference import extract_patches, predict
from train.fit import precision

REFERENCE = RadNetConfig(location_widths=(4, 8, 16, 32), rotation_widths=(4, 8, 8, 16))
"""the cpu preset's architecture before issue 14, trained in float32"""


def _median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1000)
    return float(np.median(times))


def _train_samples_per_s(config: RadNetConfig, precision: str, repeats: int) -> float:
    """Heightmaps per second of one Adam step of both nets on a batch of 32 heightmaps and 64 patches."""
    with torch.random.fork_rng():
        torch.manual_seed(0)
        net = RadNet(config).train()
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    batch = torch.rand(32, 1, 128, 128) * 0.1
    centres = torch.stack([torch.randint(32, (64,)), torch.randint(128, (64,)), torch.randint(128, (64,))], 1)
    bf16 = precision.startswith("bf16")

    def step() -> None:
        cast = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
        with cast:
            patches = extract_patches(batch, centres, net.config.patch_px)
            loss = net.location(batch).float().mean() + net.rotation(patches).float().mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    return 32 / (_median_ms(step, repeats) / 1000)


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
    steps = max(3, args.repeats // 4)
    train_precision = precision(config)
    train = _train_samples_per_s(config.radnet, train_precision, steps)
    reference = _train_samples_per_s(REFERENCE, "32-true", steps)
    print(
        json.dumps(
            {
                "preset": args.preset,
                "infer_ms": round(infer_ms, 2),
                "infer_equivariant_ms": round(infer_eq_ms, 2),
                "train_samples_per_s": round(train, 2),
                "train_precision": train_precision,
                "reference_train_samples_per_s": round(reference, 2),
                "train_speedup": round(train / reference, 2),
                "torch_threads": torch.get_num_threads(),
            }
        )
    )


if __name__ == "__main__":
    main()
