"""Scenes as training samples: NaN fill, Evo-NeRF C.3 augmentation with labels, targets, batching.

Augmentation: NeRF-like artifacts on a share of the heightmaps (`augment.nerf_artifacts`), then the C.3 warp.
A sample is a dict: `heightmap` (1, H, W) float32 metres (NaN filled by `radnet.fill_heightmap`), `mask`
(H, W) bool object pixels, `loc_target` (H, W), `rot_pixels` (M, 2) and `rot_targets` (M, bins) (see
`train.targets`), `rot_geometry` (M, 2, bins) the labels' pad heights and widths (NaN = none that holds), and for
validation `match` (H, W, bins). Augmentation draws from a generator seeded by
(seed, epoch, scene index), so it is the same for any number of workers.
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from configs import InputError
from radnet.config import PredictConfig
from radnet.inference import fill_heightmap, object_mask
from train import augment, targets
from train.config import TrainConfig
from train.dataset import SceneEntry, load_scene, read_index

__all__ = ["SceneSamples", "collate", "sample_entries", "RadNetDataModule"]


class SceneSamples(Dataset):
    """Samples of the scenes of one split.

    Args:
        root: dataset folder.
        entries: its complete scenes of this split.
        config: the training config (augmentation ranges, heightmap key, match radius).
        bins: rotation bins of the net.
        multiple_px: heightmap sides must be multiples of this.
        augment: apply the C.3 location augmentation.
        seed: seed of the augmentation.
        heightmap_key: the scene array to read (default: config.heightmap_key).
    """

    def __init__(
        self,
        root: Path,
        entries: list[SceneEntry],
        config: TrainConfig,
        bins: int,
        multiple_px: int,
        augment: bool,
        seed: int,
        heightmap_key: str = "",
    ):
        self.root, self.entries, self.config = Path(root), entries, config
        self.heightmap_key = heightmap_key or config.heightmap_key
        self.bins, self.multiple_px, self.augment, self.seed = bins, multiple_px, augment, seed
        self.predict = PredictConfig()
        self.epoch = 0
        self.shape: tuple[int, int] | None = None
        self._cache: dict = {}

    def __len__(self) -> int:
        return len(self.entries)

    def scene(self, index: int):
        """The raw `SceneData` of sample `index` (kept in memory with `cache_scenes`)."""
        if index in self._cache:
            return self._cache[index]
        scene = load_scene(self.root, self.entries[index], self.heightmap_key)
        if self.config.cache_scenes:
            self._cache[index] = scene
        return scene

    def __getitem__(self, index: int) -> dict:
        entry = self.entries[index]
        scene = self.scene(index)
        raw = scene.heightmap_m
        shape = raw.shape
        if self.shape is None:
            self.shape = shape
        if shape != self.shape or shape[0] % self.multiple_px or shape[1] % self.multiple_px:
            raise InputError(
                f"scene {entry.id} ({entry.file}): heightmap shape {shape}; all scenes must share one shape "
                f"({self.shape}) with sides multiples of {self.multiple_px}"
            )
        grasps, quality = scene.grasps, scene.quality
        rng = np.random.default_rng([self.seed, self.epoch, index])
        c = self.config
        if self.augment and rng.random() < c.nerf_artifact_prob:
            raw = augment.nerf_artifacts(raw, rng, c.fog_max_m, c.hole_fraction, c.rim_loss_prob)
        heightmap = fill_heightmap(raw, self.predict.max_height_m)
        mask = object_mask(raw, self.predict.object_min_height_m)
        if self.augment:
            M, t = augment.random_affine(
                rng, shape[0], c.location_shift_frac, c.location_shear_deg, c.location_scale_min, c.location_scale_max
            )
            heightmap = augment.warp_heightmap(heightmap, M, t, order=1)
            mask = augment.warp_heightmap(mask.astype(np.float32), M, t, order=0) > 0.5
            grasps, inside = augment.warp_grasps(grasps, M, t, shape)
            grasps, quality = grasps[inside], quality[inside]
        rot_pixels, rot_targets = targets.rotation_targets(grasps, quality, shape, self.bins)
        geometry = targets.geometry_targets(grasps, quality, shape, self.bins, c.success_quality)
        sample = {
            "index": index,
            "heightmap": torch.from_numpy(np.ascontiguousarray(heightmap, dtype=np.float32))[None],
            "mask": torch.from_numpy(mask),
            "loc_target": torch.from_numpy(targets.location_target(grasps, quality, shape)),
            "rot_pixels": torch.from_numpy(rot_pixels),
            "rot_targets": torch.from_numpy(rot_targets),
            "rot_geometry": torch.from_numpy(geometry),
        }
        if not self.augment:
            table = targets.match_map(grasps, quality, shape, self.bins, self.config.match_radius_px)
            sample["match"] = torch.from_numpy(table)
        return sample


def collate(samples: list[dict]) -> dict:
    """Stack images; concatenate labelled rotation pixels as rows (b, v, u) with their targets."""
    batch = {k: torch.stack([s[k] for s in samples]) for k in ("heightmap", "mask", "loc_target")}
    batch["index"] = torch.tensor([s["index"] for s in samples])
    batch["rot_pixels"] = torch.cat(
        [torch.cat([torch.full((len(s["rot_pixels"]), 1), b), s["rot_pixels"]], 1) for b, s in enumerate(samples)]
    )
    batch["rot_targets"] = torch.cat([s["rot_targets"] for s in samples])
    batch["rot_geometry"] = torch.cat([s["rot_geometry"] for s in samples])
    if "match" in samples[0]:
        batch["match"] = torch.stack([s["match"] for s in samples])
    return batch


STAGES_PREFIX = "stages_"
"""scene arrays named so hold one heightmap per NeRF state of a staged fit (DESIGN.md's format)"""


def sample_entries(root: Path, split: str, heightmap_key: str) -> list[SceneEntry]:
    """The samples of a split: a scene each, or each of its NeRF states when the key names a stack of them."""
    return read_index(root, split, stages=heightmap_key.startswith(STAGES_PREFIX))


class RadNetDataModule(L.LightningDataModule):
    """The train split of a dataset folder and the validation split of it or of `config.val_data`.

    Raises:
        InputError: (at construction) the folder is not a dataset or a split has no complete scene.
    """

    def __init__(self, root: str | Path, config: TrainConfig, bins: int, multiple_px: int, seed: int):
        super().__init__()
        self.root, self.config, self.seed = Path(root), config, seed
        train_entries = sample_entries(self.root, config.train_split, config.heightmap_key)
        self.train_set = SceneSamples(self.root, train_entries, config, bins, multiple_px, True, seed)
        val_root = Path(config.val_data) if config.val_data else self.root
        self.val_set = SceneSamples(
            val_root,
            sample_entries(val_root, config.val_split, config.val_heightmap_key or config.heightmap_key),
            config,
            bins,
            multiple_px,
            False,
            seed,
            config.val_heightmap_key,
        )

    def train_dataloader(self) -> DataLoader:
        return DataLoader(
            self.train_set,
            batch_size=self.config.location_batch_size,
            shuffle=True,
            collate_fn=collate,
            num_workers=self.config.num_workers,
            generator=torch.Generator().manual_seed(self.seed),
        )

    def val_dataloader(self) -> DataLoader:
        return DataLoader(
            self.val_set,
            batch_size=self.config.location_batch_size,
            shuffle=False,
            collate_fn=collate,
            num_workers=self.config.num_workers,
        )
