"""From a heightmap to world-frame top-down grasps: NaN fill, object mask, NMS, patch angles, ranking.

NaN fill rule (`fill_heightmap`): a pixel where nothing was seen (NaN) is taken to be bare table,
height 0 — a NeRF ray that never reaches transmittance 0.9 has passed through empty space; heights below 0
become 0 and heights above `max_height_m` (floaters, Evo-NeRF C.1) are clipped to it. Pixels that were NaN
or lower than `object_min_height_m` are not objects and are never returned as grasps.

Speck rule (`drop_specks`): an object region smaller than `object_min_area_m2` is NeRF fog, read as nothing seen
(NaN) before anything else — the net, the object mask and the hand's fit never see it.

Ranking rule (`rank_candidates`): the location net's NMS peaks are ranked by their estimated success at their
best angle, σ(location logit) · max over bins of σ(rotation logit), not by the location alone: both nets are
trained with BCE on the label quality, so each output is a success probability, and a peak whose angle is
unsure gives way to one a little less likely by location whose angle is clear.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage

from configs import InputError
from radnet import groups
from radnet.config import PredictConfig
from radnet.hand import FitConfig, GripperConfig, fit_top_down, place_top_down
from radnet.heightmap import HeightmapSpec, TopDownGrasp
from radnet.model import RadNet

__all__ = [
    "drop_specks",
    "fill_heightmap",
    "object_mask",
    "extract_patches",
    "nms_peaks",
    "rank_candidates",
    "predict",
    "predict_maps",
    "predict_geometry",
]


def fill_heightmap(heightmap_m: np.ndarray, max_height_m: float = 0.35) -> np.ndarray:
    """(H, W) float32 heights with NaN → 0 (table), clipped to [0, max_height_m]; a new array."""
    h = np.asarray(heightmap_m, dtype=np.float32)
    return np.clip(np.nan_to_num(h, nan=0.0, posinf=max_height_m, neginf=0.0), 0.0, max_height_m)


def object_mask(heightmap_m: np.ndarray, min_height_m: float = 0.005) -> np.ndarray:
    """(H, W) bool: pixels with a surface seen at least `min_height_m` above the table."""
    h = np.asarray(heightmap_m, dtype=np.float32)
    return np.isfinite(h) & (np.nan_to_num(h, nan=0.0) >= min_height_m)


def drop_specks(heightmap_m: np.ndarray, metres_per_px: float, config: PredictConfig | None = None) -> np.ndarray:
    """A float32 copy of a heightmap whose objects smaller than `config.object_min_area_m2` read as NaN (nothing seen).

    An object is an 8-connected region of `object_mask`. Measured on the cpu preset's NeRF heightmaps of
    `python -m bench.depth --seeds 201 ... 210`: 174 of their 195 fog regions are under 4 cm², against 39 of the
    9082 object pixels (broken-off bits of glass); whole glasses cover 30 cm² and more.
    """
    config = config or PredictConfig()
    if not metres_per_px > 0:
        raise InputError(f"metres_per_px must be positive, got {metres_per_px}")
    if config.object_min_area_m2 < 0:
        raise InputError(f"predict.object_min_area_m2 must be at least 0, got {config.object_min_area_m2}")
    h = np.array(heightmap_m, dtype=np.float32)
    min_area_px = config.object_min_area_m2 / metres_per_px**2
    if min_area_px <= 1:
        return h
    labels, _ = ndimage.label(object_mask(h, config.object_min_height_m), structure=np.ones((3, 3), dtype=bool))
    area = np.bincount(labels.ravel()).astype(np.float64)
    area[0] = np.inf  # the background is no speck
    h[area[labels] < min_area_px] = np.nan
    return h


def extract_patches(heightmaps: torch.Tensor, centres: torch.Tensor, size: int) -> torch.Tensor:
    """Square patches around pixels, zero (table) outside the map.

    Args:
        heightmaps: (B, 1, H, W) float32, NaN filled.
        centres: (N, 3) int64 rows (b, v, u); the patch covers rows v - size//2 ... v + (size-1)//2.
        size: patch side, pixels.

    Returns:
        (N, 1, size, size) float32.
    """
    lo = size // 2
    hi = size - lo
    padded = F.pad(heightmaps, (lo, hi, lo, hi))
    offsets = torch.arange(size, device=heightmaps.device)
    b, v, u = centres[:, 0], centres[:, 1], centres[:, 2]
    rows = (v[:, None] + offsets[None, :])[:, :, None]  # padded index of row v - lo + i
    cols = (u[:, None] + offsets[None, :])[:, None, :]
    return padded[b[:, None, None], 0, rows, cols][:, None]


def nms_peaks(score: np.ndarray, k: int, radius_px: int) -> list[tuple[int, int]]:
    """Up to `k` pixels (v, u) of highest score, greedily, no two within `radius_px`; -inf is never chosen."""
    order = np.argsort(score, axis=None)[::-1]
    chosen: list[tuple[int, int]] = []
    for flat in order:
        if len(chosen) >= k:
            break
        v, u = divmod(int(flat), score.shape[1])
        if not np.isfinite(score[v, u]):
            break
        if all((v - cv) ** 2 + (u - cu) ** 2 > radius_px**2 for cv, cu in chosen):
            chosen.append((v, u))
    return chosen


def rank_candidates(location_logits: torch.Tensor, rotation_logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each candidate pixel's score and best rotation bin, (P,) each: σ(location) · max_b σ(rotation_b).

    Uncalibrated on purpose: the confidence is calibrated on the pixels this rule chooses, so the rule must
    not move with the calibration.

    Args:
        location_logits: (P,) location logits at the candidate pixels.
        rotation_logits: (P, bins) rotation logits of their patches.
    """
    p_bin, best_bin = torch.sigmoid(rotation_logits).max(dim=1)
    return torch.sigmoid(location_logits) * p_bin, best_bin


@torch.no_grad()
def predict_maps(
    net: RadNet, heightmap_m: np.ndarray, metres_per_px: float, config: PredictConfig | None = None
) -> np.ndarray:
    """(H, W) float32 success probability of the location net, 0 where there is no object."""
    config = config or PredictConfig()
    h = drop_specks(_check(heightmap_m, net), metres_per_px, config)
    filled = fill_heightmap(h, config.max_height_m)
    x = torch.from_numpy(filled)[None, None].to(_device(net))
    prob = net.confidence(net.location(x))[0, 0].cpu().numpy()
    return np.where(object_mask(h, config.object_min_height_m), prob, 0.0).astype(np.float32)


@torch.no_grad()
def predict(
    net: RadNet,
    heightmap_m: np.ndarray,
    metres_per_px: float,
    k: int = 1,
    config: PredictConfig | None = None,
    centre_xy: tuple[float, float] = (0.0, 0.0),
    gripper: GripperConfig | None = None,
    fit: FitConfig | None = None,
) -> list[TopDownGrasp]:
    """The `k` best top-down grasps of a heightmap, best first (fewer if fewer object pixels give one).

    Rad-Net says where and at which angle. How the hand takes it: as `radnet.hand.fit_top_down` fits it to the
    heightmap (height, opening, the run's middle), the rule the labels were made with; with a geometry head
    (`RadNet.has_geometry`) and `config.grasp_height` net, only where that fit puts the pads within
    `config.fit_agreement_m` of the height the net predicts for the bin or the net's own placement is refused —
    elsewhere at the net's height and width, as `radnet.hand.place_top_down` places it. Locations the hand cannot
    take either way are skipped.

    Args:
        net: a `RadNet` (or its `export()`), used in eval mode.
        heightmap_m: (S, S) float32 height above the table, metres, NaN = nothing seen; `H[v, u]`, u along
            world +x, v along world −y (`radnet.heightmap`). S a multiple of `net.multiple_px`.
        metres_per_px: pixel pitch of the heightmap.
        k: number of grasps wanted.
        config: NMS, masking and grasp-geometry settings.
        centre_xy: world (x, y) of the heightmap centre, metres.
        gripper, fit: the hand and the fitting rule (`grasps.gripper`, `grasps.fit` of the root config).

    Returns:
        `TopDownGrasp`s in the order of `rank_candidates`: world x, y, z and width of the fitted grasp; theta the
        centre of the best rotation bin; confidence = the location net's calibrated success probability at the
        pixel, in [0, 1]. Empty if no pixel is an object or the hand fits none of the peaks.
    """
    config = config or PredictConfig()
    if k < 1:
        raise InputError(f"k must be at least 1, got {k}")
    if not metres_per_px > 0:
        raise InputError(f"metres_per_px must be positive, got {metres_per_px}")
    h = drop_specks(_check(heightmap_m, net), metres_per_px, config)
    was_training = net.training
    net.eval()
    filled = fill_heightmap(h, config.max_height_m)
    x = torch.from_numpy(filled)[None, None].to(_device(net))
    logits = net.location(x)
    logit = logits[0, 0].cpu().numpy()  # ranks the peaks; the confidence is the calibrated probability
    prob = net.confidence(logits)[0, 0].cpu().numpy()
    spec = HeightmapSpec(h.shape[0], metres_per_px, centre_xy)
    x_m, y_m = spec.pixel_centres_world()
    inside = (np.abs(x_m - centre_xy[0]) <= config.workspace_half_m) & (
        np.abs(y_m - centre_xy[1]) <= config.workspace_half_m
    )
    score = np.where(object_mask(h, config.object_min_height_m) & inside, logit, -np.inf)
    peaks = nms_peaks(score, k * config.peaks_per_grasp, config.nms_radius_px)
    if not peaks:
        net.train(was_training)
        return []
    centres = torch.tensor([(0, v, u) for v, u in peaks], dtype=torch.int64, device=x.device)
    angle_logits, geometry = net.rotation_heads(extract_patches(x, centres, net.config.patch_px))
    net.train(was_training)
    score, best_bin = rank_candidates(logits[0, 0, centres[:, 1], centres[:, 2]], angle_logits)
    order = torch.argsort(score.cpu(), descending=True, stable=True).numpy()
    peaks = [peaks[i] for i in order]
    vs, us = np.array(peaks, dtype=np.float64).T
    bins = best_bin.cpu().numpy()[order]
    theta = groups.bin_angles(net.bins)[bins] % math.pi
    gripper = gripper or GripperConfig()
    fitted = fit_top_down(h, spec, us, vs, theta, gripper, fit)
    if geometry is not None and config.grasp_height == "net":
        z_m, width_m = geometry.cpu().numpy()[order, :, bins].T
        placed = place_top_down(h, spec, us, vs, theta, z_m, width_m, gripper, fit)
        # where the heightmap's own fit agrees with the net's height, the fit (it centres the hand on the run and
        # keeps the fingers clear); where it refuses or disagrees, as over a glass a NeRF filled, the net's placement;
        # where that is refused, the fit if it holds one
        agrees = fitted.valid & ((np.abs(fitted.z - z_m) <= config.fit_agreement_m) | ~placed.valid)
        fitted = placed.where(agrees, fitted)
    grasps = [fitted.grasp(i, prob[peaks[i]]) for i in np.nonzero(fitted.valid)[0]]
    return grasps[:k]


@torch.no_grad()
def predict_geometry(
    net: RadNet,
    heightmap_m: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    theta: np.ndarray,
    config: PredictConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The geometry head's pad height and width, (N,) metres each, for grasps at given pixels and angles (the bin
    nearest each angle), read off the heightmap as `predict` reads it.

    Raises:
        InputError: the net has no geometry head, or the heightmap is not one `predict` takes.
    """
    config = config or PredictConfig()
    if not net.has_geometry:
        raise InputError("this Rad-Net has no geometry head (radnet.grasp_geometry): it predicts no grasp height")
    filled = fill_heightmap(_check(heightmap_m, net), config.max_height_m)
    x = torch.from_numpy(filled)[None, None].to(_device(net))
    H, W = filled.shape
    vi = np.clip(np.rint(np.asarray(v)).astype(np.int64), 0, H - 1)
    ui = np.clip(np.rint(np.asarray(u)).astype(np.int64), 0, W - 1)
    if len(ui) == 0:
        return np.zeros(0), np.zeros(0)
    centres = torch.from_numpy(np.stack([np.zeros_like(ui), vi, ui], axis=1)).to(x.device)
    was_training = net.training
    net.eval()
    chunk = 256  # patches a pass: a scene's labels run to thousands
    geometry = np.concatenate(
        [
            net.rotation_heads(extract_patches(x, centres[i : i + chunk], net.config.patch_px))[1].cpu().numpy()
            for i in range(0, len(centres), chunk)
        ]
    )
    net.train(was_training)
    bins = groups.angle_to_bin(theta, net.bins)
    z_m, width_m = geometry[np.arange(len(ui)), :, bins].T
    return z_m.astype(np.float64), width_m.astype(np.float64)


def _device(net: torch.nn.Module) -> torch.device:
    return next(net.parameters()).device


MAX_PLAUSIBLE_HEIGHT_M = 1.0
"""no tabletop scene reaches a metre above the table: heights beyond it are in other units (millimetres)"""


def _check(heightmap_m: np.ndarray, net: RadNet) -> np.ndarray:
    h = np.asarray(heightmap_m, dtype=np.float32)
    if h.ndim != 2 or h.shape[0] != h.shape[1]:
        raise InputError(f"heightmap must be a square (S, S) array of heights in metres, got shape {h.shape}")
    if h.shape[0] % net.multiple_px:
        raise InputError(f"heightmap side {h.shape[0]} px is not a multiple of {net.multiple_px} (the U-Net depth)")
    if not np.isfinite(h).any():
        raise InputError("heightmap has no finite height: nothing was seen (NaN everywhere)")
    top = float(h[np.isfinite(h)].max())
    if top > MAX_PLAUSIBLE_HEIGHT_M:
        raise InputError(
            f"heightmap reaches {top:.4g} above the table; heights must be in metres above the table "
            f"(a glass stands about 0.1 m; millimetres would read {top:.0f} mm)"
        )
    return h
