"""The `train` config section: Rad-Net's training recipe (Evo-NeRF C.3) and its validation metrics.

No Lightning or torch import here, so `evonerf.config` stays light.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TrainConfig"]


@dataclass
class TrainConfig:
    """How `evonerf train` fits Rad-Net on a dataset."""

    epochs: int = 100
    """passes over the training scenes — 100, Evo-NeRF C.3"""
    location_batch_size: int = 32
    """heightmaps per step for the location net — 32, Evo-NeRF C.3"""
    rotation_batch_size: int = 64
    """patches per step for the rotation net, drawn from the step's heightmaps — 64, Evo-NeRF C.3"""
    lr: float = 1e-3
    """Adam learning rate — 1e-3, Evo-NeRF C.3"""
    weight_decay: float = 1e-5
    """Adam weight decay — 1e-5, Evo-NeRF C.3"""
    lr_decay: float = 0.994
    """exponential learning-rate decay per epoch — 0.994, Evo-NeRF C.3"""
    rotation_shift_px: int = 5
    """random translation of rotation patches, ± pixels per axis — 5, Evo-NeRF C.3"""
    location_shift_frac: float = 0.1
    """random translation of location heightmaps, ± fraction of the side per axis — 10 %, Evo-NeRF C.3"""
    location_shear_deg: float = 5.0
    """random shear of location heightmaps, ± degrees — 5°, Evo-NeRF C.3"""
    location_scale_min: float = 0.8
    """smallest random scale of location heightmaps — 80 %, Evo-NeRF C.3"""
    location_scale_max: float = 1.0
    """largest random scale of location heightmaps — 100 %, Evo-NeRF C.3"""
    nerf_artifact_prob: float = 0.5
    """share of training heightmaps given NeRF-like artifacts (`train.augment.nerf_artifacts`), so a net
    trained on ground truth reads NeRF depth — our choice"""
    fog_max_m: float = 0.03
    """haze of an artifact-augmented heightmap rises at most this far above the table, metres — our choice,
    the height of the fog measured in NeRF heightmaps of glass (issue 17)"""
    hole_fraction: float = 0.3
    """at most this share of object pixels loses its surface in an artifact-augmented heightmap — our choice"""
    rim_loss_prob: float = 0.5
    """chance that an artifact-augmented heightmap loses its thin glass rims — our choice"""
    rotation_loss_weight: float = 1.0
    """weight of the rotation loss against the location loss — our choice"""
    geometry_loss_weight: float = 1.0
    """weight of the geometry head's L1 loss (pad height and width in units of `radnet.height_scale_m`) — our
    choice"""
    init_checkpoint: str = ""
    """Rad-Net checkpoint whose weights a new run starts from, to fine-tune it (e.g. the shipped net on NeRF
    heightmaps); its architecture must be `radnet`'s; empty: random weights. A resumed run ignores it"""
    heightmap_key: str = "heightmap_nerf"
    """scene array the nets read: heightmap_nerf (what the robot sees), heightmap_gt, or stages_heightmap_nerf (each
    NeRF state of a staged fit a sample, with the labels of the table it shows) — DESIGN.md dataset format"""
    train_split: str = "train"
    """index.jsonl split used for training"""
    val_split: str = "test"
    """index.jsonl split used for validation, checkpoint selection and pictures — test, the split
    `evonerf dataset generate` holds out (Evo-NeRF B)"""
    val_data: str = ""
    """dataset folder to validate on instead of the training folder (e.g. NeRF-depth scenes of another seed);
    empty: the training folder"""
    val_heightmap_key: str = ""
    """scene array validation reads (e.g. heightmap_nerf while training on heightmap_gt); empty: heightmap_key"""
    match_radius_px: int = 2
    """a predicted grasp takes the best ground-truth quality among labels this close and in its angle bin,
    pixels — our choice (9 mm at 4.5 mm/px)"""
    success_quality: float = 0.5
    """ground-truth quality at or above which a grasp counts as a success in precision — our choice"""
    precision_thresholds: tuple[float, ...] = (0.5, 0.7, 0.9)
    """confidences at which validation reports precision of the top-1 grasp — our choice"""
    n_pictures: int = 4
    """validation scenes drawn with heatmap and grasps at the end of training"""
    num_workers: int = 0
    """data-loader worker processes (0 = in the main process; the cpu machine has 2 cores)"""
    cache_scenes: bool = True
    """keep each scene's arrays in memory after the first read (about 100 KB a scene): epochs after the
    first read no files — our choice"""
    precision: str = "32-true"
    """Lightning's precision flag: 32-true, bf16-mixed (autocast; 2–3× faster steps on a CPU with AMX, 18×
    slower on one without bfloat16 arithmetic, measured in bench.radnet), 16-mixed on a GPU, or auto:
    bf16-mixed where the device has bfloat16 arithmetic, else 32-true (`train.fit.precision`)"""
    devices: str = "1"
    """Lightning's devices flag: how many (or which) accelerators train, e.g. 4 or "0,1" on a GPU machine"""
    strategy: str = "auto"
    """Lightning's strategy flag, e.g. ddp to train across several GPUs"""
