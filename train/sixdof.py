"""`evonerf train --model sixdof`: the 6-DoF scorer trained with Lightning on a dataset's labelled candidates.

The dataset's `sixdof_*` arrays (`evonerf dataset generate --dataset.sixdof true`) hold, per scene, every
collision-free candidate found on the ground-truth cloud, its context points and its robust quality on the true
meshes. The net learns the quality itself (binary cross-entropy on the soft target: the quality is a success
probability), so its score is a success probability too. Validation reports, over the `train.val_split` scenes
(unseen meshes), the quality of each scene's top-scored candidate against a random one and the best one, the
accuracy at `train.success_quality` and the expected calibration error; `fit` writes `checkpoints/sixdof.ckpt`
(plain, what to ship), `metrics.json` and `reliability.png`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import scipy.stats
import torch
from lightning.pytorch.loggers import CSVLogger
from torch.utils.data import DataLoader, Dataset, RandomSampler

import configs
from configs import InputError
from sixdof.network import SixDofNet, checkpoint_payload, save
from train.calibration import draw_reliability, expected_calibration_error
from train.dataset import read_index
from train.fit import accelerator, checkpoint_callbacks, precision

__all__ = ["CandidateSet", "SixDofModule", "validation_metrics", "fit", "evaluate"]

ARRAYS = ("sixdof_context", "sixdof_widths", "sixdof_quality")


class CandidateSet(Dataset):
    """Every labelled candidate of a split of one or more datasets, in memory (float16 points).

    `augment` turns candidates by a half-turn about the approach at random. Datasets of different capture
    trajectories (the full hemisphere, RGBGrasp's arc) train one scorer for both kinds of cloud.
    """

    def __init__(self, roots: Sequence[str | Path], split: str, augment: bool, n_points: int, seed: int = 0):
        context, widths, quality, scenes = [], [], [], []
        entries = [(Path(root), entry) for root in roots for entry in read_index(root, split)]
        for number, (root, entry) in enumerate(entries):
            with np.load(root / entry.file) as data:
                if any(name not in data for name in ARRAYS):
                    raise InputError(
                        f"{root / entry.file} has no 6-DoF candidates; generate with --dataset.sixdof true"
                    )
                context.append(data["sixdof_context"])
                widths.append(data["sixdof_widths"])
                quality.append(data["sixdof_quality"])
                scenes.append(np.full(len(data["sixdof_quality"]), number))
        stored = min((c.shape[1] for c in context), default=0)  # each file's points are a random draw: so is a prefix
        self.context = torch.from_numpy(np.concatenate([c[:, :stored] for c in context]).astype(np.float16))
        self.widths = torch.from_numpy(np.concatenate(widths).astype(np.float32))
        self.quality = torch.from_numpy(np.concatenate(quality).astype(np.float32))
        self.scenes = np.concatenate(scenes)
        if not len(self.quality):
            raise InputError(f"{', '.join(map(str, roots))}: no 6-DoF candidates in split '{split}'")
        if self.context.shape[1] < n_points:
            raise InputError(
                f"the datasets store {self.context.shape[1]} context points a candidate; the net reads {n_points}"
            )
        self.augment, self.n_points = augment, n_points
        self.generator = torch.Generator().manual_seed(seed)

    def __len__(self) -> int:
        return len(self.quality)

    def __getitem__(self, i: int):
        context = self.context[i].float()
        if context.shape[0] > self.n_points:  # the stored points are a random draw: any subset is one too
            if self.augment:
                context = context[torch.randperm(context.shape[0], generator=self.generator)[: self.n_points]]
            else:
                context = context[: self.n_points]
        if self.augment and torch.rand((), generator=self.generator) < 0.5:
            # the same grasp turned by π about its approach: the fingers swap, x and y change sign
            context = context * torch.tensor([-1.0, -1.0, 1.0, -1.0, -1.0, 1.0])
        return context, self.widths[i], self.quality[i], i


class SixDofModule(L.LightningModule):
    """The scorer, its soft-target loss and its validation metrics."""

    def __init__(self, config, train_config):
        super().__init__()
        self.config, self.train_config = config, train_config
        self.net = SixDofNet(config)
        self._val: list[tuple[torch.Tensor, ...]] = []
        self.validation_arrays: dict[str, np.ndarray] = {}
        self.val_scenes: np.ndarray | None = None

    def forward(self, context, widths):
        return self.net(context, widths)

    def training_step(self, batch, batch_idx):
        context, widths, quality, _ = batch
        loss = torch.nn.functional.binary_cross_entropy_with_logits(self(context, widths), quality)
        self.log("train/loss", loss, prog_bar=True, batch_size=len(quality))
        return loss

    def validation_step(self, batch, batch_idx):
        context, widths, quality, index = batch
        logits = self(context, widths)
        self._val.append((logits.detach().float().cpu(), quality.cpu(), index.cpu()))
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, quality)
        self.log("val/loss", loss, batch_size=len(quality))

    def on_validation_epoch_end(self):
        if not self._val:
            return
        logits, quality, index = (torch.cat(x).numpy() for x in zip(*self._val, strict=True))
        self._val.clear()
        scenes = self.val_scenes[index] if self.val_scenes is not None else np.zeros(len(index), int)
        metrics = validation_metrics(logits, quality, scenes, self.train_config.success_quality)
        for name, value in metrics.items():
            self.log(f"val/{name}", value)
        self.validation_arrays = {"logit": logits, "quality": quality, "scene": scenes}

    def configure_optimizers(self):
        return torch.optim.Adam(self.net.parameters(), lr=self.config.lr, weight_decay=self.config.weight_decay)

    def on_save_checkpoint(self, checkpoint):
        checkpoint["sixdof"] = checkpoint_payload(self.config)


def validation_metrics(logits: np.ndarray, quality: np.ndarray, scenes: np.ndarray, success: float) -> dict[str, float]:
    """Top-1 quality per scene (scored, random, best), accuracy at `success`, ECE of the scores, and their ROC AUC:
    the chance that a candidate of quality ≥ `success` scores above one below it (0.5 = chance; NaN with one class)."""
    score = 1 / (1 + np.exp(-logits))
    top1, mean, best = [], [], []
    for scene in np.unique(scenes):
        mine = scenes == scene
        top1.append(quality[mine][np.argmax(score[mine])])
        mean.append(quality[mine].mean())
        best.append(quality[mine].max())
    good = quality >= success
    return {
        "top1_quality": float(np.mean(top1)),
        "top1_quality_random": float(np.mean(mean)),
        "top1_quality_best": float(np.mean(best)),
        "top1_success": float(np.mean(np.array(top1) >= success)),
        "accuracy": float(np.mean((score >= success) == good)),
        "ece": expected_calibration_error(score, good),
        "auc": _roc_auc(logits, good),
    }


def _roc_auc(logits: np.ndarray, good: np.ndarray) -> float:
    """Mann–Whitney ROC AUC of `logits` for labels `good`, ties counted half."""
    n_good, n_bad = int(good.sum()), int((~good).sum())
    if n_good == 0 or n_bad == 0:
        return float("nan")
    ranks = scipy.stats.rankdata(logits)
    return float((ranks[good].sum() - n_good * (n_good + 1) / 2) / (n_good * n_bad))


def fit(config, data: Sequence[str | Path], out: str | Path, progress: bool = True) -> dict[str, Any]:
    """Train the 6-DoF scorer on dataset folders `data` into run folder `out`; resumes from `checkpoints/last.ckpt`.

    Validation is on `train.val_data` if set, else on every folder's `train.val_split`.
    """
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    c, tc = config.sixdof, config.train
    if c.epochs < 1 or c.batch_size < 1:
        raise InputError("sixdof.epochs and sixdof.batch_size must be at least 1")
    L.seed_everything(config.seed, workers=True, verbose=False)
    train_set = CandidateSet(data, tc.train_split, augment=True, n_points=c.n_context_points, seed=config.seed)
    val_set = CandidateSet(
        [tc.val_data] if tc.val_data else data, tc.val_split, augment=False, n_points=c.n_context_points
    )
    module = SixDofModule(c, tc)
    module.val_scenes = val_set.scenes
    loaders = (
        DataLoader(
            train_set,
            c.batch_size,
            sampler=RandomSampler(
                train_set,
                num_samples=min(len(train_set), c.epoch_candidates),
                generator=torch.Generator().manual_seed(config.seed),
            ),
            num_workers=tc.num_workers,
            drop_last=len(train_set) > c.batch_size,
        ),
        DataLoader(val_set, 1024, num_workers=tc.num_workers),
    )
    checkpoints, last = checkpoint_callbacks(out)
    trainer = L.Trainer(
        max_epochs=c.epochs,
        accelerator=accelerator(config),
        devices=int(tc.devices) if tc.devices.isdigit() else tc.devices,
        strategy=tc.strategy,
        precision=precision(config),
        logger=CSVLogger(out / "logs", name="csv"),
        callbacks=[checkpoints, last],
        enable_progress_bar=progress,
        enable_model_summary=False,
        log_every_n_steps=10,
        num_sanity_val_steps=0,
    )
    resume = out / "checkpoints" / "last.ckpt"
    if resume.is_file():
        saved = torch.load(resume, map_location="cpu", weights_only=False)
        if saved.get("sixdof", {}).get("config") != configs.to_dict(c):
            raise InputError(f"{resume} is a run of another 6-DoF architecture or recipe; use a new --out")
    start = time.perf_counter()
    trainer.fit(module, *loaders, ckpt_path=str(resume) if resume.is_file() else None)
    wall_s = time.perf_counter() - start
    best = out / "checkpoints" / "best.ckpt"
    best = best if best.is_file() else resume
    state = torch.load(best, map_location="cpu", weights_only=False)["state_dict"]
    module.net.load_state_dict({k.removeprefix("net."): v for k, v in state.items()})
    val = _validate(module, loaders[1], tc, out)
    save(module.net.cpu(), out / "checkpoints" / "sixdof.ckpt")
    result = {
        "model": "sixdof",
        "data": [str(root) for root in data],
        "best_checkpoint": str(best.relative_to(out)),
        "checkpoint": "checkpoints/sixdof.ckpt",
        "epochs": trainer.current_epoch,
        "train_candidates": len(train_set),
        "train_scenes": int(len(np.unique(train_set.scenes))),
        "val_candidates": len(val_set),
        "val_scenes": int(len(np.unique(val_set.scenes))),
        "wall_s": wall_s,
        "val": val,
        "pictures": ["reliability.png"],
    }
    configs.atomic_write(out / "metrics.json", json.dumps(result, indent=2) + "\n")
    return result


def _validate(module: SixDofModule, loader: DataLoader, tc, out: Path) -> dict[str, float]:
    """The metrics of `module` on `loader`, in float32 on one CPU, with the reliability diagram in `out`."""
    validator = L.Trainer(
        accelerator="cpu", devices=1, logger=False, enable_progress_bar=False, enable_model_summary=False
    )
    val = {k.removeprefix("val/"): float(v) for k, v in validator.validate(module, loader, verbose=False)[0].items()}
    arrays = module.validation_arrays
    success = arrays["quality"] >= tc.success_quality
    score = 1 / (1 + np.exp(-arrays["logit"]))
    draw_reliability(out / "reliability.png", {"6-DoF scorer": score}, success, title="validation candidates")
    return val


def evaluate(config, checkpoint: str | Path, data: Sequence[str | Path], out: str | Path) -> dict[str, Any]:
    """The validation metrics of a 6-DoF checkpoint on the `train.val_split` of folders `data`, into `out`."""
    from sixdof.network import load

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    net = load(checkpoint)
    val_set = CandidateSet(data, config.train.val_split, augment=False, n_points=net.config.n_context_points)
    module = SixDofModule(net.config, config.train)
    module.net = net
    module.val_scenes = val_set.scenes
    val = _validate(module, DataLoader(val_set, 1024), config.train, out)
    result = {"model": "sixdof", "checkpoint": str(checkpoint), "val_candidates": len(val_set), "val": val}
    result["val_scenes"] = int(len(np.unique(val_set.scenes)))
    result["data"] = [str(root) for root in data]
    configs.atomic_write(out / "metrics.json", json.dumps(result, indent=2) + "\n")
    return result
