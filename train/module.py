"""The LightningModule of Rad-Net: losses, optimiser and validation metrics.

Loss = location BCE + `rotation_loss_weight` × rotation BCE (+ `geometry_loss_weight` × the geometry head's L1 on
the pad heights and widths of labels that hold, for a net with `radnet.grasp_geometry`), the BCEs with the ground-
truth quality in [0, 1] as a soft target. Location BCE: over labelled pixels only (`train.targets.location_target` ≥
0), the per-pixel target being the best quality among labels there; pixels with no label carry no loss (pixels with
no object are masked at inference). Rotation BCE: `rotation_batch_size` labelled pixels drawn from the step's
heightmaps, their patch centres shifted by up to `rotation_shift_px` (Evo-NeRF C.3), over the bins that have a
label. Optimiser: Adam with weight decay, learning rate × `lr_decay` after every epoch (Evo-NeRF C.3). Validation:
`val/loss`, the metrics of `train.metrics`, the expected calibration error of the (calibrated) confidence and how
many rotation bins the top-1 grasps use, under `val/`; checkpoints are chosen by `val/top1_quality`. A scene's top-1
grasp is the one inference would return first: of the location net's `predict.peaks_per_grasp` NMS peaks, the best
by `radnet.inference.rank_candidates`."""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F

import configs
from radnet.config import PredictConfig, RadNetConfig
from radnet.inference import extract_patches, nms_peaks, rank_candidates
from radnet.model import RadNet, checkpoint_payload, weights_state
from train import metrics
from train.calibration import expected_calibration_error
from train.config import TrainConfig

__all__ = ["RadNetModule"]

_VAL_PATCHES = 1024
"""labelled pixels a validation batch scores the rotation net on, evenly spread (the loss only; the top-1
metrics read every scene's chosen pixel)"""


class RadNetModule(L.LightningModule):
    """Trains one `RadNet`.

    Args:
        net_config: the architecture.
        train_config: the recipe.
        seed: seeds the weight initialisation and the patch sampling (the global RNG is left as it was).
    """

    def __init__(
        self,
        net_config: RadNetConfig,
        train_config: TrainConfig,
        seed: int = 0,
        predict_config: PredictConfig | None = None,
    ):
        super().__init__()
        self.predict_config = predict_config or PredictConfig()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.net = RadNet(net_config)
        self.train_config = train_config
        self.seed = seed
        self.patch_generator = torch.Generator().manual_seed(seed)
        self._val: list[dict[str, np.ndarray]] = []
        self.validation_arrays: dict[str, np.ndarray] = {}
        """per-scene arrays of the last validation (top-1 logit, quality, bin, ...), for calibration"""

    def _location_loss(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.net.location(batch["heightmap"])[:, 0]
        target = batch["loc_target"]
        labelled = target >= 0
        if not labelled.any():
            return logits.sum() * 0.0, logits
        return F.binary_cross_entropy_with_logits(logits[labelled], target[labelled]), logits

    def _rotation_loss(self, batch: dict, n: int, shift_px: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The rotation BCE and, for a net with the geometry head, the mean absolute error of its pad heights and
        widths where a label that holds gives them, in units of `height_scale_m` (None without the head)."""
        pixels, target, geometry = batch["rot_pixels"], batch["rot_targets"], batch["rot_geometry"]
        zero = batch["heightmap"].sum() * 0.0
        if len(pixels) == 0:
            return zero, zero if self.net.has_geometry else None
        if n > 0:
            pick = torch.randint(len(pixels), (n,), generator=self.patch_generator).to(pixels.device)
            pixels, target, geometry = pixels[pick], target[pick], geometry[pick]
        elif len(pixels) > _VAL_PATCHES:  # validation: an even, fixed subset (all ~10^4 would cost minutes a batch)
            pick = torch.linspace(0, len(pixels) - 1, _VAL_PATCHES, device=pixels.device).long()
            pixels, target, geometry = pixels[pick], target[pick], geometry[pick]
        centres = pixels.clone()
        if shift_px > 0:
            shift = torch.randint(-shift_px, shift_px + 1, (len(pixels), 2), generator=self.patch_generator)
            H, W = batch["heightmap"].shape[-2:]
            centres[:, 1] = (centres[:, 1] + shift[:, 0].to(pixels.device)).clamp(0, H - 1)
            centres[:, 2] = (centres[:, 2] + shift[:, 1].to(pixels.device)).clamp(0, W - 1)

        def patches(at: torch.Tensor) -> torch.Tensor:
            return extract_patches(batch["heightmap"], at, self.net.config.patch_px)

        logits, predicted = self.net.rotation_heads(patches(centres))
        labelled = target >= 0
        loss = F.binary_cross_entropy_with_logits(logits[labelled], target[labelled])
        if predicted is None:
            return loss, None
        rows = torch.isfinite(geometry).any(dim=2).any(dim=1)
        if not rows.any():
            return loss, zero
        if shift_px > 0:  # a label's height and width are its own pixel's: read them off patches centred there
            # (a pass of their own: one pass of both, sharing batch statistics, learned the fixture's heights half
            # as well, 0.48 against 0.29 cm after 8 epochs of tests/train's recipe)
            _, predicted = self.net.rotation_heads(patches(pixels[rows]))
        else:
            predicted = predicted[rows]
        geometry = geometry[rows]
        known = torch.isfinite(geometry)
        scale = self.net.config.height_scale_m
        return loss, F.l1_loss(predicted.float()[known] / scale, geometry[known] / scale)

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        c = self.train_config
        loss_loc, _ = self._location_loss(batch)
        loss_rot, loss_geometry = self._rotation_loss(batch, c.rotation_batch_size, c.rotation_shift_px)
        loss = loss_loc + c.rotation_loss_weight * loss_rot
        B = len(batch["heightmap"])
        if loss_geometry is not None:
            loss = loss + c.geometry_loss_weight * loss_geometry
            self.log("train/loss_geometry", loss_geometry, batch_size=B)
        self.log("train/loss", loss, prog_bar=True, batch_size=B)
        self.log("train/loss_location", loss_loc, batch_size=B)
        self.log("train/loss_rotation", loss_rot, batch_size=B)
        return loss

    def on_train_epoch_start(self) -> None:
        datamodule = getattr(self.trainer, "datamodule", None)
        if datamodule is not None:
            datamodule.train_set.epoch = self.current_epoch

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        loss_loc, logits = self._location_loss(batch)
        loss_rot, loss_geometry = self._rotation_loss(batch, 0, 0)
        B = len(batch["heightmap"])
        self.log("val/loss", loss_loc + self.train_config.rotation_loss_weight * loss_rot, batch_size=B)
        if loss_geometry is not None:  # the geometry's mean absolute error, metres
            self.log("val/geometry_error_m", loss_geometry * self.net.config.height_scale_m, batch_size=B)
        centres, best_bin, has_object = self._top1(batch["heightmap"], logits, batch["mask"])
        b, v, u = centres.unbind(1)
        match = batch["match"]
        quality = match[b, v, u, best_bin] * has_object
        self._val.append(
            {
                "quality": quality.float().cpu().numpy(),
                "logit": logits[b, v, u].float().cpu().numpy(),
                "confidence": (self.net.confidence(logits[b, v, u]) * has_object).float().cpu().numpy(),
                "bin": best_bin.cpu().numpy(),
                "has_object": has_object.cpu().numpy(),
                "baseline": metrics.random_baseline(match, batch["mask"]).float().cpu().numpy(),
                "location_quality": (match[b, v, u].amax(dim=-1) * has_object).float().cpu().numpy(),
                "ceiling": match.flatten(1).amax(dim=1).float().cpu().numpy(),
            }
        )

    def _top1(self, heightmaps: torch.Tensor, logits: torch.Tensor, mask: torch.Tensor):
        """Each scene's top-1 grasp as inference chooses it: centres (B, 3) rows (b, v, u), best bin (B,),
        has_object (B,) bool (a scene without object pixels gets pixel (0, 0), quality 0)."""
        pc = self.predict_config
        score = torch.where(mask, logits, float("-inf")).float().cpu().numpy()
        candidates = [
            (b, v, u) for b in range(len(score)) for v, u in nms_peaks(score[b], pc.peaks_per_grasp, pc.nms_radius_px)
        ]
        B = len(score)
        centres = torch.zeros(B, 3, dtype=torch.int64, device=logits.device)
        centres[:, 0] = torch.arange(B)
        best_bin = torch.zeros(B, dtype=torch.int64, device=logits.device)
        has_object = mask.flatten(1).any(dim=1)
        if candidates:
            cand = torch.tensor(candidates, dtype=torch.int64, device=logits.device)
            rotation = self.net.rotation(extract_patches(heightmaps, cand, self.net.config.patch_px))
            rank, bins = rank_candidates(logits[cand[:, 0], cand[:, 1], cand[:, 2]].float(), rotation.float())
            for i in torch.argsort(rank, stable=True).tolist():  # ascending: each scene's best is written last
                centres[cand[i, 0]] = cand[i]
                best_bin[cand[i, 0]] = bins[i]
        return centres, best_bin, has_object

    def on_validation_epoch_end(self) -> None:
        if not self._val:
            return
        arrays = {k: np.concatenate([r[k] for r in self._val]) for k in self._val[0]}
        self._val = []
        self.validation_arrays = arrays
        c = self.train_config
        values = metrics.summarize(
            arrays["quality"],
            arrays["confidence"],
            arrays["baseline"],
            arrays["location_quality"],
            c.precision_thresholds,
            c.success_quality,
        )
        values["top1_quality_ceiling"] = float(np.mean(arrays["ceiling"]))
        values["ece"] = expected_calibration_error(arrays["confidence"], arrays["quality"] >= c.success_quality)
        values["rotation_bins_chosen"] = float(len(np.unique(arrays["bin"][arrays["has_object"]])))
        for name, value in values.items():
            self.log(f"val/{name}", value, prog_bar=name == "top1_quality")

    def configure_optimizers(self):
        c = self.train_config
        optimiser = torch.optim.Adam(self.net.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        schedule = torch.optim.lr_scheduler.ExponentialLR(optimiser, gamma=c.lr_decay)
        return {"optimizer": optimiser, "lr_scheduler": {"scheduler": schedule, "interval": "epoch"}}

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["radnet"] = checkpoint_payload(self.net.config, self.net.calibration)
        checkpoint["train_config"] = configs.to_dict(self.train_config)
        checkpoint["state_dict"] = weights_state(self.net, prefix="net.")

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        self.net.train()  # cached e2cnn filters are not stored; drop them so the keys match
