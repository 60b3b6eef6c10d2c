"""The training entry point behind `evonerf train`: Lightning fit, logs, checkpoints, metrics, pictures.

`fit(config, data, out)` writes into `out`: `checkpoints/best.ckpt` (highest `val/top1_quality`),
`checkpoints/last.ckpt`, `checkpoints/radnet.ckpt` (the best, its confidence Platt-scaled on the validation
split, plain: what to ship or pass to `--checkpoint`), `reliability.png`, CSV logs (`logs/csv/`) and
TensorBoard logs (`logs/tensorboard/`), `metrics.json` (the best checkpoint's validation metrics, its
calibration, throughput, wall time) and `val_<scene>.png` pictures.
`evaluate(config, checkpoint, data, out)` scores any checkpoint on a dataset's validation split the same way.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

import configs
import radnet
from configs import InputError
from radnet.heightmap import HeightmapSpec
from radnet.inference import predict, predict_maps
from radnet.model import weights_state
from train.calibration import (
    draw_reliability,
    draw_threshold_curve,
    expected_calibration_error,
    fit_platt,
    threshold_curve,
)
from train.data import RadNetDataModule, SceneSamples, collate, sample_entries
from train.module import RadNetModule
from train.pictures import draw_grasps

__all__ = ["fit", "evaluate", "Throughput", "checkpoint_callbacks", "accelerator"]

log = logging.getLogger(__name__)


class Throughput(Callback):
    """Counts training heightmaps per second of training-step time (data loading included)."""

    def __init__(self):
        self.samples = 0
        self.seconds = 0.0
        self._start = 0.0

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self._start = time.perf_counter()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.seconds += time.perf_counter() - self._start
        self.samples += len(batch["heightmap"])

    @property
    def samples_per_s(self) -> float:
        return self.samples / self.seconds if self.seconds > 0 else 0.0


def _plain(values: dict[str, Any]) -> dict[str, float | None]:
    out = {}
    for k, v in values.items():
        v = float(v.item() if isinstance(v, torch.Tensor) else v)
        out[k] = None if math.isnan(v) else v
    return out


def fit(config, data: str | Path, out: str | Path, preset: str = "", progress: bool = True) -> dict[str, Any]:
    """Train Rad-Net on dataset folder `data`, writing everything into run folder `out`.

    A run folder that holds `checkpoints/last.ckpt` (a killed or shorter run) is resumed from it: rerun the
    same command, with more `train.epochs` to train longer.

    Args:
        config: the resolved root `evonerf.config.Config` (sections `radnet`, `train`, `predict`, `heightmap`).
        data: a Rad-Net dataset folder (DESIGN.md).
        out: the run folder.
        preset: name of the preset that made `config`, recorded in `metrics.json`.
        progress: show Lightning's progress bar.

    Returns:
        the contents written to `metrics.json`.

    Raises:
        InputError: the dataset is missing, malformed or has an empty split, or `out` holds a run of another
            architecture.
    """
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    tc = config.train
    if not tc.val_data and tc.val_split == tc.train_split:
        log.warning("validating on the training split: the best checkpoint and the calibration are in-sample")
    module = RadNetModule(config.radnet, tc, seed=config.seed, predict_config=config.predict)
    datamodule = RadNetDataModule(data, tc, module.net.bins, module.net.multiple_px, seed=config.seed)
    checkpoints, last = checkpoint_callbacks(out)
    throughput = Throughput()
    trainer = L.Trainer(
        max_epochs=tc.epochs,
        accelerator=accelerator(config),
        devices=int(tc.devices) if tc.devices.isdigit() else tc.devices,
        strategy=tc.strategy,
        precision=precision(config),
        logger=[CSVLogger(out / "logs", name="csv"), TensorBoardLogger(out / "logs", name="tensorboard")],
        callbacks=[checkpoints, last, throughput],
        enable_progress_bar=progress,
        enable_model_summary=False,
        log_every_n_steps=1,
        num_sanity_val_steps=0,
        deterministic=False,
    )
    resume = _resumable(out / "checkpoints" / "last.ckpt", config.radnet)
    if tc.init_checkpoint and resume is None:
        _initialise(module, tc.init_checkpoint, config.radnet)
    start = time.perf_counter()
    trainer.fit(module, datamodule=datamodule, ckpt_path=resume)
    wall_s = time.perf_counter() - start
    best = out / "checkpoints" / "best.ckpt"
    if not best.is_file():
        best = out / "checkpoints" / "last.ckpt"
    validated = _validator(config).validate(module, datamodule=datamodule, ckpt_path=str(best), verbose=False)
    val = {k.removeprefix("val/"): v for k, v in _plain(validated[0]).items()}
    result = {
        "preset": preset,
        "best_checkpoint": str(best.relative_to(out)),
        "last_checkpoint": "checkpoints/last.ckpt",
        "epochs": trainer.current_epoch,
        "train_scenes": len(datamodule.train_set),
        "val_scenes": len(datamodule.val_set),
        "train_samples_per_s": throughput.samples_per_s,
        "wall_s": wall_s,
        "val": val,
    }
    result["calibration"] = _calibrate(module, tc, out)
    result["checkpoint"] = "checkpoints/radnet.ckpt"
    result["pictures"] = [
        "reliability.png",
        *_pictures(out / "checkpoints" / "radnet.ckpt", datamodule.val_set, config, out),
    ]
    configs.atomic_write(out / "metrics.json", json.dumps(result, indent=2) + "\n")
    return result


def checkpoint_callbacks(out: Path) -> tuple[ModelCheckpoint, ModelCheckpoint]:
    """`checkpoints/best.ckpt` (highest `val/top1_quality`) and `checkpoints/last.ckpt` (every epoch) of a run.

    Always those names, found by name: a moved run folder keeps the old path in Lightning's callback state, and
    Lightning's own save_last writes only when `best` does.
    """
    kwargs = dict(dirpath=out / "checkpoints", enable_version_counter=False)
    best = ModelCheckpoint(filename="best", monitor="val/top1_quality", mode="max", **kwargs)
    return best, ModelCheckpoint(filename="last", save_top_k=1, **kwargs)


def _resumable(last: Path, net_config) -> str | None:
    """`last` if a killed run of this architecture left it (training goes on from its epoch), else None."""
    if not last.is_file():
        return None
    saved = torch.load(last, map_location="cpu", weights_only=False)
    stored = {"grasp_geometry": False, **(saved.get("radnet", {}).get("config") or {})}  # as `radnet.load` reads it
    if stored != configs.to_dict(net_config):
        raise InputError(f"{last} is a run of another Rad-Net architecture; use a new --out")
    log.info("resuming from %s (epoch %d done)", last, saved.get("epoch", -1) + 1)
    return str(last)


def _initialise(module: RadNetModule, checkpoint: str, net_config) -> None:
    """Start `module`'s net from a checkpoint's weights (`train.init_checkpoint`)."""
    start = radnet.load(checkpoint)
    gains_geometry = net_config.grasp_geometry and not start.config.grasp_geometry
    if dataclasses.replace(start.config, grasp_geometry=net_config.grasp_geometry) != net_config:
        raise InputError(f"train.init_checkpoint {checkpoint} is a Rad-Net of another architecture than radnet's")
    module.net.train()  # the keys of the stored weights: no cached filters
    missing, unexpected = module.net.load_state_dict(weights_state(start.train()), strict=False)
    # a net without the geometry head starts everything but it; one with it gives up nothing else
    if unexpected or any(not k.startswith("rotation_net.geometry_fc.") for k in missing):
        raise InputError(f"train.init_checkpoint {checkpoint}: its weights do not fit radnet's architecture")
    if gains_geometry:
        log.info("starting from the weights of %s; its geometry head starts afresh", checkpoint)
    else:
        log.info("starting from the weights of %s", checkpoint)


def accelerator(config) -> str:
    """Lightning's accelerator for the config's torch device."""
    return "gpu" if str(config.device).startswith("cuda") else "cpu"


def precision(config) -> str:
    """Lightning's precision flag for `train.precision`; `auto` is bf16-mixed where the device has bfloat16
    arithmetic (a CPU with AMX or AVX-512-BF16, a GPU that supports it) and 32-true elsewhere: without it
    torch emulates bfloat16 and a step is 18× slower (bench.radnet on an AVX2-only CPU)."""
    if config.train.precision != "auto":
        return config.train.precision
    if accelerator(config) == "gpu":
        native = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    else:
        native = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    return "bf16-mixed" if native else "32-true"


def _validator(config) -> L.Trainer:
    """A trainer that validates in float32 on one device: the figures reported are those of inference."""
    return L.Trainer(
        accelerator=accelerator(config), devices=1, logger=False, enable_progress_bar=False, enable_model_summary=False
    )


def _calibrate(module: RadNetModule, tc, out: Path) -> dict[str, float]:
    """Platt-scale the best net's confidence on the validation scenes; save it plain as `checkpoints/radnet.ckpt`."""
    arrays = module.validation_arrays
    seen = arrays["has_object"]
    logit, success = arrays["logit"][seen], arrays["quality"][seen] >= tc.success_quality
    before = module.net.confidence(torch.from_numpy(logit)).numpy()
    module.net.calibration = fit_platt(logit, success)
    if module.net.calibration[0] == 0.0:
        log.warning(
            "the confidence carries no signal on the %d validation scenes: radnet.ckpt gives every grasp %.2f",
            len(logit),
            float(module.net.confidence(torch.zeros(1))[0]),
        )
    after = module.net.confidence(torch.from_numpy(logit)).numpy()
    radnet.save(module.net, out / "checkpoints" / "radnet.ckpt")
    curves = {"raw": before, "calibrated (in-sample)": after}
    draw_reliability(out / "reliability.png", curves, success, title="validation scenes")
    scale, bias = module.net.calibration
    return {
        "scale": scale,
        "bias": bias,
        "scenes": int(seen.sum()),
        "ece_raw": expected_calibration_error(before, success),
        "ece_calibrated_in_sample": expected_calibration_error(after, success),
    }


def evaluate(config, checkpoint: str | Path, data: str | Path, out: str | Path) -> dict[str, Any]:
    """Validation metrics of a Rad-Net checkpoint on `data`'s `train.val_split` (heightmap `train.val_heightmap_key`
    or `train.heightmap_key`), written with pictures to `out/metrics.json`; returns that content.

    Raises:
        InputError: the checkpoint or dataset is missing or malformed, or the split is empty.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tc = config.train
    net = radnet.load(checkpoint)
    module = RadNetModule(net.config, tc, seed=config.seed, predict_config=config.predict)
    module.net = net
    val_set = SceneSamples(
        Path(data),
        sample_entries(Path(data), tc.val_split, tc.val_heightmap_key or tc.heightmap_key),
        tc,
        net.bins,
        net.multiple_px,
        False,
        config.seed,
        tc.val_heightmap_key,
    )
    loader = torch.utils.data.DataLoader(val_set, batch_size=tc.location_batch_size, collate_fn=collate)
    validated = _validator(config).validate(module, dataloaders=loader, verbose=False)
    result = {
        "checkpoint": str(checkpoint),
        "data": str(data),
        "split": tc.val_split,
        "heightmap_key": val_set.heightmap_key,
        "scenes": len(val_set),
        "val": {k.removeprefix("val/"): v for k, v in _plain(validated[0]).items()},
    }
    arrays = module.validation_arrays
    seen = arrays["has_object"]
    success = arrays["quality"][seen] >= tc.success_quality
    confidence = arrays["confidence"][seen]
    curve = threshold_curve(confidence, success)
    result["early_stop_curve"] = {k: [None if np.isnan(x) else round(float(x), 4) for x in v] for k, v in curve.items()}
    draw_reliability(out / "reliability.png", {"confidence": confidence}, success, title=str(data))
    draw_threshold_curve(out / "early_stop.png", confidence, success, config.declutter.early_stop_confidence)
    if any(e.stage is not None for e in val_set.entries):
        result["by_stage"] = _by_stage(val_set, arrays, tc.success_quality, config.declutter.early_stop_confidence)
    pictures = _pictures(Path(checkpoint), val_set, config, out)
    result["pictures"] = ["reliability.png", "early_stop.png", *pictures]
    configs.atomic_write(out / "metrics.json", json.dumps(result, indent=2) + "\n")
    return result


def _by_stage(val_set: SceneSamples, arrays: dict, success_quality: float, threshold: float) -> list[dict]:
    """The top-1 grasp by capture stage of a staged fit (pass, frames of the pass): how often it holds, how sure the
    net is, and what an early stop at `threshold` there would keep — the early-stop choice on NeRF depth."""
    keys = []
    for index, entry in enumerate(val_set.entries):
        stage = val_set.scene(index).meta["stages"][entry.stage]
        keys.append((stage["pass"], stage["frames"]))
    keys = np.array(keys)
    rows = []
    for pass_index, frames in sorted(set(map(tuple, keys.tolist()))):
        at = (keys[:, 0] == pass_index) & (keys[:, 1] == frames) & arrays["has_object"]
        success = arrays["quality"][at] >= success_quality
        confident = arrays["confidence"][at] >= threshold
        rows.append(
            {
                "pass": int(pass_index),
                "frames": int(frames),
                "samples": int(at.sum()),
                "top1_success": round(float(success.mean()), 4) if at.any() else None,
                "mean_confidence": round(float(arrays["confidence"][at].mean()), 4) if at.any() else None,
                "stop_share": round(float(confident.mean()), 4) if at.any() else None,
                "stop_precision": round(float(success[confident].mean()), 4) if confident.any() else None,
            }
        )
    return rows


def _pictures(checkpoint: Path, val_set: SceneSamples, config, out: Path) -> list[str]:
    """Draw the first `n_pictures` validation scenes with the best checkpoint's heatmap and top-5 grasps."""
    net = radnet.load(checkpoint).export()
    names = []
    for index in range(min(config.train.n_pictures, len(val_set))):
        entry = val_set.entries[index]
        scene = val_set.scene(index)
        metres_per_px = float(scene.meta.get("metres_per_px", config.heightmap.metres_per_px))
        heatmap = predict_maps(net, scene.heightmap_m, metres_per_px, config.predict)
        grasps = predict(
            net,
            scene.heightmap_m,
            metres_per_px,
            5,
            config.predict,
            gripper=config.grasps.gripper,
            fit=config.grasps.fit,
        )
        spec = HeightmapSpec(scene.heightmap_m.shape[0], metres_per_px)
        name = f"val_{entry.id}.png" if entry.stage is None else f"val_{entry.id}_stage{entry.stage}.png"
        draw_grasps(out / name, scene.heightmap_m, heatmap, grasps, spec, title=f"scene {entry.id}")
        names.append(name)
    return names
