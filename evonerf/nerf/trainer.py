"""The incremental NeRF trainer: frames can be added at any time, training runs in short bursts.

`NeRFTrainer` owns the field, the occupancy grid, the optimisers and the frames. Each step samples
rays from all frames, marches them through occupied cells (or samples them where the proposal
networks say, `nerf.sampler: proposal`), composites colour over the background (Huber loss), adds
Evo-NeRF A.3's TV term and an optional L1 density prior against fog, and refines every frame's
extrinsics (Evo-NeRF A.1). Rendering marches in stages and stops rays whose transmittance is spent.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from scipy import ndimage
from torch import nn

from configs import InputError
from evonerf.camera import Camera
from evonerf.nerf.config import NeRFConfig
from evonerf.nerf.field import NeRFField, spherical_harmonics
from evonerf.nerf.losses import depth_rank_loss, distortion_loss, huber, sample_tv_points, tv_loss
from evonerf.nerf.occupancy import UNSEEN, OccupancyGrid
from evonerf.nerf.optim import FusedAdam
from evonerf.nerf.proposal import ProposalSampler, interlevel_loss
from evonerf.nerf.render import (
    accumulate_along_rays,
    depth_at_transmittance,
    ray_aabb,
    step_boundaries,
    transmittance_and_alpha,
)

__all__ = ["NeRFTrainer", "drop_floaters", "so3_exp"]

log = logging.getLogger(__name__)

_STAGE_STEPS = 32
"""Marching steps evaluated per stage when rendering, between early-termination checks."""


def occupiable_boxes(config: NeRFConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """World boxes (box_min, box_max) where `nerf.occupiable: table_top` lets density be: the workspace column on
    the table, and the table slab across the scene box unless the table is known."""
    half, slab, w = config.aabb_size_m / 2, config.table_slab_m, config.workspace_half_m
    column_top = np.array([w, w, config.depth_max_height_m])
    if config.table == "known":
        return [(np.array([-w, -w, 0.0]), column_top)]
    return [(np.array([-half, -half, -slab]), np.array([half, half, slab])), (np.array([-w, -w, -slab]), column_top)]


def table_distance(config: NeRFConfig, origins: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
    """(R,) distance along each ray to the known table top z = 0; inf where the ray never reaches it from above, or
    the table is learned."""
    if config.table != "known":
        return torch.full_like(origins[:, 0], math.inf)
    down = (dirs[:, 2] < 0) & (origins[:, 2] > 0)
    return torch.where(down, -origins[:, 2] / dirs[:, 2].clamp(max=-1e-12), math.inf)


def end_at_table(
    t_starts: torch.Tensor, t_ends: torch.Tensor, ray_indices: torch.Tensor, t_table: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The packed samples in front of each ray's table distance `t_table` (R,), the last one cut at it."""
    limit = t_table[ray_indices]
    keep = t_starts < limit
    return t_starts[keep], torch.minimum(t_ends[keep], limit[keep]), ray_indices[keep]


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of axis-angle vectors (..., 3)."""
    zero = torch.zeros_like(w[..., 0])
    skew = torch.stack(
        [zero, -w[..., 2], w[..., 1], w[..., 2], zero, -w[..., 0], -w[..., 1], w[..., 0], zero], -1
    ).reshape(*w.shape[:-1], 3, 3)
    return torch.linalg.matrix_exp(skew)


class NeRFTrainer:
    """Field + occupancy grid + optimisers + frames of one scene.

    Args:
        config: the `nerf` config section.
        device: torch device ("cpu" or "cuda").
        seed: seed of initialisation and of every random choice in training.
    """

    def __init__(self, config: NeRFConfig, device: str | torch.device = "cpu", seed: int = 0) -> None:
        self.config = config
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        init = torch.Generator().manual_seed(seed)
        self.field = NeRFField(config, generator=init).to(self.device)
        self.box_lo = self.field.box.lo.to(self.device)
        self.dt_min = math.sqrt(3.0) * config.aabb_size_m / config.marching_steps
        self.grid = OccupancyGrid(
            self.box_lo,
            config.aabb_size_m,
            config.grid_resolution,
            self.dt_min,
            config.grid_decay,
            config.grid_threshold,
        ).to(self.device)
        if config.occupiable == "table_top":
            self.grid.allow_only(occupiable_boxes(config))
        elif config.occupiable != "box":
            raise InputError(f"nerf.occupiable must be box or table_top, got {config.occupiable!r}")
        far = 2.0 * math.sqrt(3.0) * config.aabb_size_m
        self.boundaries = step_boundaries(config.near_m, far, config.cone_angle, self.dt_min, config.max_step_m)
        self.render_boundaries = step_boundaries(
            config.near_m, far, config.render_cone_angle, self.dt_min, config.max_step_m
        )
        if not config.reset_frame_weight > 0:
            raise InputError(f"nerf.reset_frame_weight must be positive, got {config.reset_frame_weight}")
        if config.sampler not in ("occupancy", "proposal"):
            raise InputError(f"nerf.sampler must be occupancy or proposal, got {config.sampler!r}")
        self.proposal = ProposalSampler(config, init).to(self.device) if config.sampler == "proposal" else None
        params = list(self.field.parameters()) + ([] if self.proposal is None else list(self.proposal.parameters()))
        betas = (config.adam_beta1, config.adam_beta2)
        self.optimizer = FusedAdam(params, lr=config.lr, betas=betas, eps=config.adam_eps)
        self.pose_deltas: list[nn.Parameter] = []
        # one parameter group that every frame's correction joins: one multi-tensor update a step, not one a frame
        self.camera_optimizer = torch.optim.Adam(
            [torch.zeros(0)], lr=config.camera_lr, betas=betas, eps=1e-8, foreach=True
        )
        self.camera_optimizer.param_groups[0]["params"].clear()
        self.images: list[torch.Tensor] = []
        self.Ks: list[torch.Tensor] = []
        self.poses: list[torch.Tensor] = []
        self.step = 0
        self.points_trained = 0
        # The evolving NeRF: which pixels still train, how often each frame was drawn, reset cells held open.
        self._trainable: list[torch.Tensor] = []
        self.rays_drawn = torch.zeros(0, device=self.device)
        self._open_cells = torch.zeros_like(self.grid.occupied)
        self._open_until = 0
        self._frames_at_reset = 0  # frames added before the last reset; those after it draw `reset_frame_weight`×
        self.relative_depths: list[torch.Tensor | None] = []
        self.depth_prior: Callable[[np.ndarray], np.ndarray] | None = None
        """image (H, W, 3) → relative depth (H, W), larger = farther; `add_frame` calls it when set"""
        self.train_seconds = 0.0

    # -- frames ---------------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return len(self.images)

    def add_frame(
        self, image: np.ndarray, T_world_cam: np.ndarray, K: np.ndarray, relative_depth: np.ndarray | None = None
    ) -> int:
        """Add a posed RGB view (H, W, 3) in [0, 1] (or uint8); returns its frame index.

        Training may go on between calls: earlier frames keep their refined poses and the optimisers
        their state. `relative_depth` (H, W), larger = farther, feeds the depth-rank loss; without it
        `depth_prior(image)` gives it when set.
        """
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] not in (3, 4):
            raise InputError(f"frame image must be (H, W, 3), got shape {image.shape}")
        if image.dtype == np.uint8:
            image = image.astype(np.float32) / 255.0
        image = image[..., :3].astype(np.float32)
        if not np.isfinite(image).all():  # one NaN pixel, once drawn, turns every weight NaN
            raise InputError(f"frame image has {int((~np.isfinite(image)).any(-1).sum())} non-finite pixel(s)")
        if self.images and image.shape != tuple(self.images[0].shape):
            raise InputError(f"frame image has shape {image.shape}, the first frame had {tuple(self.images[0].shape)}")
        camera = Camera(K, T_world_cam, image.shape[1], image.shape[0])  # validates K and the pose
        self.images.append(torch.from_numpy(np.ascontiguousarray(image)).to(self.device))
        self.Ks.append(torch.as_tensor(camera.K, dtype=torch.float32, device=self.device))
        self.poses.append(torch.as_tensor(camera.T_world_cam, dtype=torch.float32, device=self.device))
        # Stacked copies for batched gathers, rebuilt once per added frame rather than once per step.
        self._images = torch.stack(self.images)
        self._Ks = torch.stack(self.Ks)
        self._poses = torch.stack(self.poses)
        delta = nn.Parameter(torch.zeros(6, device=self.device))
        self.pose_deltas.append(delta)
        self.camera_optimizer.param_groups[0]["params"].append(delta)
        self.grid.mark_visible(camera.K, camera.T_world_cam, camera.width, camera.height)
        self._add_frame_state(image, relative_depth)
        return self.n_frames - 1

    def _hold_gauge(self) -> None:
        """Take the frames' common correction (in the world frame) back out of every frame's.

        The recorded poses err at random, so their mean is right. A drift of every camera together moves
        the scene with it, which no image can tell, and the loop's streamed frames drifted so by ~1 cm.
        """
        with torch.no_grad():
            R0 = self._poses[:, :3, :3]
            deltas = torch.stack(self.pose_deltas).reshape(-1, 2, 3)  # rotation, translation: camera frame
            mean = torch.einsum("fij,fkj->ki", R0, deltas) / len(self.pose_deltas)  # R0 @ each, averaged
            common = torch.einsum("fji,kj->fki", R0, mean).reshape(-1, 6)  # R0ᵀ @ mean, back in each frame
            for delta, c in zip(self.pose_deltas, common, strict=True):
                delta.sub_(c)

    def refined_pose(self, index: int) -> np.ndarray:
        """T_world_cam (4, 4) of frame `index` after extrinsic refinement."""
        with torch.no_grad():
            R, t = self._frame_poses(torch.tensor([index], device=self.device))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[0].cpu().numpy(), t[0].cpu().numpy()
        return T

    def _frame_poses(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Refined rotation (R, 3, 3) and centre (R, 3) of each frame index in `frames`."""
        if not self.config.refine_cameras:
            poses = self._poses[frames]
            return poses[:, :3, :3], poses[:, :3, 3]
        # every frame's refined pose once, then each ray's: a batch has far more rays than there are frames
        deltas = torch.stack(self.pose_deltas)
        R0 = self._poses[:, :3, :3]
        R = R0 @ so3_exp(deltas[:, :3])
        t = self._poses[:, :3, 3] + (R0 @ deltas[:, 3:, None])[..., 0]
        # index_select, not tensor[index]: the latter's CPU float32 backward adds with atomics (run-to-run noise).
        return R.index_select(0, frames), t.index_select(0, frames)

    # -- training -------------------------------------------------------------------------------
    def _density(self, x_world: torch.Tensor) -> torch.Tensor:
        return self.field.density(x_world)

    def update_grid(self) -> None:
        """One occupancy-grid update (Instant-NGP's schedule: all cells while warming up)."""
        self.grid.update(
            self._density, self.step < self.config.grid_warmup_steps, self.config.grid_sample_fraction, self.generator
        )
        if self.step < self.config.grid_open_steps:
            # An untrained field reads near-uniform density, so the grid's rule (below the mean of all cells) can
            # prune the cells of a faint glass before it has been fitted; no ray samples them again (seed 208,
            # fit seed 1: 15 055 → 813 occupied cells at step 32, both bulbs lost for good).
            self.grid.occupied |= self.grid.values != UNSEEN
        self._hold_reset_cells_open()

    def train(self, steps: int, progress: bool = False) -> dict:
        """Run `steps` training steps (any number, as often as wanted); returns the last step's stats."""
        if not self.images:
            raise InputError("NeRFTrainer.train: add at least one frame first")
        from tqdm import tqdm

        stats: dict = {}
        bar = tqdm(range(steps), desc="nerf", disable=not progress, leave=False)
        for _ in bar:
            start = time.perf_counter()
            if self.step % self.config.grid_update_every == 0 or self.grid.pending.any():
                self.update_grid()
            stats = self._train_step()
            self.train_seconds += time.perf_counter() - start
            self.step += 1
            if progress and self.step % 10 == 0:
                bar.set_postfix(loss=f"{stats['loss']:.4f}", psnr=f"{stats['psnr']:.1f}")
        return stats

    def _sample_rays(self, n: int) -> tuple[torch.Tensor, ...]:
        dev = self.device
        frames, u, v = self._sample_pixels(n)
        self._batch_pixels = (frames, u, v)
        K = self._Ks[frames]
        d_cam = torch.stack(
            [(u + 0.5 - K[:, 0, 2]) / K[:, 0, 0], (v + 0.5 - K[:, 1, 2]) / K[:, 1, 1], torch.ones(n, device=dev)], -1
        )
        R, origins = self._frame_poses(frames)
        dirs = (R @ d_cam[..., None])[..., 0]
        dirs = dirs / dirs.norm(dim=-1, keepdim=True)
        return origins, dirs, self._images[frames, v, u]

    def _ray_bounds(
        self, origins: torch.Tensor, dirs: torch.Tensor, boundaries: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Each ray's stretch (near, far), each (R,), inside the scene box and the step schedule's range."""
        t_near, t_far = ray_aabb(origins, dirs, self.box_lo, self.box_lo + self.config.aabb_size_m)
        near = t_near.clamp(min=float(boundaries[0]))
        far = torch.minimum(t_far, table_distance(self.config, origins, dirs)).clamp(max=float(boundaries[-1]))
        return near, torch.maximum(near, far)

    def _colour_behind(
        self, origins: torch.Tensor, dirs: torch.Tensor, t_table: torch.Tensor, background: torch.Tensor
    ) -> torch.Tensor:
        """(R, 3) colour a ray sees past its samples: the known table's texture where the ray meets the table inside
        the scene box (`t_table` (R,) from `table_distance`), else `background` (R, 3)."""
        hit = torch.isfinite(t_table).nonzero()[:, 0]
        points = origins[hit] + dirs[hit] * t_table[hit, None]
        inside = ((points >= self.box_lo) & (points <= self.box_lo + self.config.aabb_size_m)).all(-1)
        if not inside.any():
            return background
        return background.index_put((hit[inside],), self.field.table_texture(points[inside, :2]))

    def _proposal_samples(
        self, origins: torch.Tensor, dirs: torch.Tensor, boundaries: torch.Tensor, training: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, list]:
        """Packed samples (t_starts, t_ends, ray_indices) from the proposal sampler, and its levels for the loss."""
        anneal = self.proposal.anneal(self.step) if training else 1.0
        generator = self.generator if training else None
        origins, dirs = origins.detach(), dirs.detach()  # the interlevel loss must not move the cameras
        near, far = self._ray_bounds(origins, dirs, boundaries)
        edges, levels = self.proposal.sample(origins, dirs, near, far, anneal, generator)
        n = edges.shape[1] - 1
        ray_idx = torch.arange(origins.shape[0], device=self.device).repeat_interleave(n)
        return edges[:, :-1].reshape(-1), edges[:, 1:].reshape(-1), ray_idx, levels

    def _training_samples(self):
        """A batch of rays and their packed samples, within `max_samples_per_batch` (rays beyond it are dropped)."""
        cfg = self.config
        origins, dirs, target = self._sample_rays(cfg.rays_per_batch)
        if self.proposal is not None:
            n_rays = min(origins.shape[0], max(1, cfg.max_samples_per_batch // cfg.proposal_field_samples))
            origins, dirs, target = origins[:n_rays], dirs[:n_rays], target[:n_rays]
            return origins, dirs, target, *self._proposal_samples(origins, dirs, self.boundaries, training=True)
        with torch.no_grad():
            t_table = table_distance(cfg, origins, dirs)
            t_starts, t_ends, ray_idx = self.grid.sample(origins, dirs, self.boundaries, t_stop=t_table)
            # Every ray shares one step schedule; unjittered, the field would be fitted only on the shells at those
            # distances from each camera, and anything between them would be free to hold fog (Instant-NGP jitters too).
            shift = torch.rand(origins.shape[0], generator=self.generator, device=self.device)[ray_idx]
            shift = shift * (t_ends - t_starts)
            t_starts, t_ends = t_starts + shift, t_ends + shift
            t_starts, t_ends, ray_idx = end_at_table(t_starts, t_ends, ray_idx, t_table)
        if t_starts.numel() > cfg.max_samples_per_batch:  # drop the rays that do not fit whole
            n_rays = int(ray_idx[cfg.max_samples_per_batch])
            keep = ray_idx < n_rays
            t_starts, t_ends, ray_idx = t_starts[keep], t_ends[keep], ray_idx[keep]
            origins, dirs, target = origins[:n_rays], dirs[:n_rays], target[:n_rays]
        return origins, dirs, target, t_starts, t_ends, ray_idx, []

    def _train_step(self) -> dict:
        cfg = self.config
        origins, dirs, target, t_starts, t_ends, ray_idx, proposal_levels = self._training_samples()
        n_rays = origins.shape[0]
        mids = 0.5 * (t_starts + t_ends)
        points = origins.index_select(0, ray_idx) + dirs.index_select(0, ray_idx) * mids[:, None]
        tv_points = None
        if cfg.tv_weight > 0 and self.step >= cfg.tv_start_step:
            tv_points = sample_tv_points(self.grid, cfg.tv_points, cfg.tv_min_density, cfg.tv_radius_m, self.generator)
        n_tv = 0 if tv_points is None else tv_points.shape[0]
        if n_tv:
            points = torch.cat([points, tv_points])
        sh = spherical_harmonics(dirs, cfg.sh_degree).index_select(0, ray_idx)
        sigmas, rgbs = self.field(points, sh, n_density_only=n_tv)
        ray_sigmas = sigmas[: sigmas.shape[0] - n_tv]
        if cfg.near_gradient_m > 0:  # a sample near its camera learns slower: fog there explains one view only
            scale = (mids / cfg.near_gradient_m).square().clamp(max=1.0)
            ray_sigmas = _scaled_gradient(ray_sigmas, scale)
            rgbs = _scaled_gradient(rgbs, scale[:, None])
        trans, alpha = transmittance_and_alpha(t_starts, t_ends, ray_sigmas, ray_idx, n_rays)
        weights = trans * alpha
        rgb = accumulate_along_rays(weights, ray_idx, n_rays, rgbs)
        opacity = accumulate_along_rays(weights, ray_idx, n_rays)
        if cfg.background == "random":
            background = torch.rand(n_rays, 3, generator=self.generator, device=self.device)
        elif cfg.background == "learned":
            background = self.field.background(dirs)
        else:
            background = torch.zeros(n_rays, 3, device=self.device)
        rgb = rgb + (1.0 - opacity) * self._colour_behind(origins, dirs, table_distance(cfg, origins, dirs), background)
        loss = huber(rgb, target, cfg.huber_delta_warmup if self.step < cfg.grid_warmup_steps else cfg.huber_delta)
        if cfg.sparsity_weight:  # fog costs little colour but ends 0.9-transmittance depth early
            loss = loss + cfg.sparsity_weight * (ray_sigmas * (t_ends - t_starts)).mean()
        if cfg.distortion_weight:  # one compact stretch of weight per ray: no fog in front of the surface
            loss = loss + cfg.distortion_weight * distortion_loss(weights, t_starts, t_ends, ray_idx, n_rays)
        if cfg.depth_rank_weight > 0:
            loss = loss + cfg.depth_rank_weight * self._depth_rank_term(weights, t_starts, t_ends, ray_idx, n_rays)
        if n_tv:
            # on the optical thickness of the smallest step, σ·dt_min, the unit of Instant-NGP's density grid: on σ
            # itself (1/m) the TV term of a fitted field is ~300× the photometric loss (measured), and swamps it
            thickness = sigmas[sigmas.shape[0] - n_tv :] * self.dt_min
            loss = loss + tv_loss(thickness, cfg.tv_weight)
        if proposal_levels:
            edges = torch.cat([t_starts.reshape(n_rays, -1), t_ends.reshape(n_rays, -1)[:, -1:]], 1)
            field_weights = weights.reshape(n_rays, -1)
            interlevel = sum(interlevel_loss(edges, field_weights, e, w) for e, w in proposal_levels)
            loss = loss + cfg.interlevel_weight * interlevel
        refine = cfg.refine_cameras and self.step % cfg.camera_update_every == 0
        self.camera_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        if refine:
            self.camera_optimizer.step()
            self._hold_gauge()
        self.points_trained += points.shape[0]
        mse = float(((rgb.detach() - target) ** 2).mean())
        return {
            "step": self.step,
            "loss": float(loss.detach()),
            "psnr": -10.0 * math.log10(max(mse, 1e-10)),
            "samples": int(points.shape[0]),
            "rays": n_rays,
        }

    # -- the evolving NeRF: frame sampling, occupancy-masked reset, depth rank ------------------
    def _add_frame_state(self, image: np.ndarray, relative_depth: np.ndarray | None) -> None:
        h, w, _ = image.shape
        self._trainable.append(torch.ones(h, w, dtype=torch.bool, device=self.device))
        self._index_trainable()
        self.rays_drawn = torch.cat([self.rays_drawn, torch.zeros(1, device=self.device)])
        if relative_depth is None and self.depth_prior is not None:
            relative_depth = self.depth_prior(image)
        if relative_depth is not None:
            relative_depth = np.asarray(relative_depth, dtype=np.float32)
            if relative_depth.shape != (h, w):
                raise InputError(f"relative depth has shape {relative_depth.shape}, the frame is {(h, w)}")
            relative_depth = torch.from_numpy(np.ascontiguousarray(relative_depth)).to(self.device)
        self.relative_depths.append(relative_depth)
        if any(d is not None for d in self.relative_depths):
            nan = torch.full((h, w), math.nan, device=self.device)
            self._relative_depths = torch.stack([nan if d is None else d for d in self.relative_depths])

    def _index_trainable(self) -> None:
        """Each frame's trainable pixels as flat indices into the stacked frames, frame by frame: `_sample_pixels`
        draws a pixel of frame f as `_trainable_index[_trainable_start[f] + k]`, k uniform below its count."""
        flat = torch.stack(self._trainable).reshape(self.n_frames, -1)
        self._trainable_count = flat.sum(1)
        self._trainable_start = torch.cumsum(self._trainable_count, 0) - self._trainable_count
        self._trainable_index = flat.reshape(-1).nonzero()[:, 0]

    def trainable_pixels(self, index: int) -> torch.Tensor:
        """(H, W) bool: the pixels of frame `index` that still train (False where they saw a reset box)."""
        return self._trainable[index]

    def frame_weights(self) -> torch.Tensor:
        """(N,) probability that a training ray comes from each frame (`frame_sampling`'s rule; the frames after a
        reset weigh `reset_frame_weight` times more while its cells are held open)."""
        n_trainable = self._trainable_count.float()
        if self.config.frame_sampling == "least_seen":
            weights = 1.0 / (1.0 + self.rays_drawn / n_trainable.clamp(min=1.0))
        else:
            weights = torch.ones(self.n_frames, device=self.device)
        if self.step < self._open_until:
            weights[self._frames_at_reset :] *= self.config.reset_frame_weight
        weights = weights * (n_trainable > 0)
        if not weights.any():
            raise InputError("NeRFTrainer: no frame has a trainable pixel left (every pixel crosses a reset box)")
        return weights / weights.sum()

    def _sample_pixels(self, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Frame, column and row (each (n,)) of training rays: frames by `frame_weights`, trainable pixels uniform."""
        h, w = self._trainable[0].shape
        frames = torch.multinomial(self.frame_weights(), n, replacement=True, generator=self.generator)
        count = self._trainable_count[frames]
        k = (torch.rand(n, generator=self.generator, device=self.device) * count).long().minimum(count - 1)
        pixel = self._trainable_index[self._trainable_start[frames] + k] - frames * (h * w)
        self.rays_drawn += torch.bincount(frames, minlength=self.n_frames).float()
        return frames, pixel % w, pixel // w

    @torch.no_grad()
    def reset_region(self, box_min: np.ndarray, box_max: np.ndarray) -> int:
        """Forget what the NeRF knows inside an axis-aligned world box (an object left it); returns cells reset.

        Four things, so the next frames alone decide what is there:
        - occupancy: every seen cell whose centre is in the box is emptied (value 0; unseen cells stay unseen);
        - evidence: pixels of the frames added so far whose rays cross the box stop training (they saw the old
          scene there; the rest of each frame still trains);
        - the network's density: the hash features are shared across space, so nothing is re-initialised
          (that would damage the neighbours that collide with them); instead the box's cells are marched for
          `reset_open_steps` steps whatever density the grid reads, so the new frames' photometric loss drives
          the density left there to what they show, and can grow what has moved in. After that the grid's
          ordinary decayed-max rule takes over;
        - emphasis: while the cells are held open, the frames added after the reset draw `reset_frame_weight` times
          their share of training rays, since only they show what is left in the box.
        """
        lo = torch.as_tensor(np.asarray(box_min, dtype=np.float32), device=self.device)
        hi = torch.as_tensor(np.asarray(box_max, dtype=np.float32), device=self.device)
        if lo.shape != (3,) or hi.shape != (3,) or not bool((lo < hi).all()):
            raise InputError(f"reset_region: need box_min < box_max, each (3,); got {box_min} and {box_max}")
        centres = self.grid.cell_centres()
        inside = ((centres >= lo) & (centres <= hi)).all(-1).reshape(self.grid.values.shape)
        inside &= self.grid.values != UNSEEN
        self.grid.values[inside] = 0.0
        self._open_cells |= inside
        self._open_until = self.step + self.config.reset_open_steps
        self._frames_at_reset = self.n_frames
        self._hold_reset_cells_open()
        for i in range(self.n_frames):
            origins, dirs = self._frame_rays(i)
            t_near, t_far = ray_aabb(origins, dirs, lo, hi)
            self._trainable[i] &= ~(t_far > t_near).reshape(self._trainable[i].shape)
        if self.images:
            self._index_trainable()
        return int(inside.sum())

    def _hold_reset_cells_open(self) -> None:
        if self.step < self._open_until:
            self.grid.occupied |= self._open_cells
        else:
            self._open_cells.zero_()

    def _frame_rays(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        """World origins and unit directions (H·W, 3) of every pixel of frame `index`, at its refined pose."""
        h, w, _ = self.images[index].shape
        v, u = torch.meshgrid(torch.arange(h, device=self.device), torch.arange(w, device=self.device), indexing="ij")
        K = self._Ks[index]
        d_cam = torch.stack(
            [(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], torch.ones_like(u.float())], -1
        )
        R, t = self._frame_poses(torch.tensor([index], device=self.device))
        dirs = d_cam.reshape(-1, 3) @ R[0].T
        return t.expand(dirs.shape[0], 3), dirs / dirs.norm(dim=-1, keepdim=True)

    def _depth_rank_term(self, weights, t_starts, t_ends, ray_idx, n_rays) -> torch.Tensor:
        """RGBGrasp's depth-rank loss on pairs of this batch's rays that share a frame with a prior."""
        if not any(d is not None for d in self.relative_depths):
            return weights.new_zeros(())
        frames, u, v = (x[:n_rays] for x in self._batch_pixels)
        prior = self._relative_depths[frames, v, u]
        mids = 0.5 * (t_starts + t_ends)
        opacity = accumulate_along_rays(weights, ray_idx, n_rays)[:, 0]
        depth = accumulate_along_rays(weights, ray_idx, n_rays, mids[:, None])[:, 0] / opacity.clamp(min=1e-6)
        order = torch.argsort(frames * 2 + torch.isnan(prior).long(), stable=True)  # pairs of neighbours in a frame
        a, b = order[:-1:2], order[1::2]
        same = (frames[a] == frames[b]) & torch.isfinite(prior[a]) & torch.isfinite(prior[b]) & (opacity[a] > 0.5)
        same &= opacity[b] > 0.5
        if not same.any():
            return weights.new_zeros(())
        a, b = a[same], b[same]
        return depth_rank_loss(depth[a], depth[b], prior[a], prior[b], self.config.depth_rank_margin_m)

    # -- rendering ------------------------------------------------------------------------------
    @torch.no_grad()
    def render_rays(
        self,
        origins: torch.Tensor,
        dirs: torch.Tensor,
        boundaries: torch.Tensor | None = None,
        table_z_m: float = 0.0,
        expected: bool = False,
    ) -> dict[str, torch.Tensor]:
        """Colour, opacity and depth of rays (R, 3), marching in stages.

        Density more than `depth_max_height_m` above `table_z_m` is ignored for depth (Evo-NeRF C.1);
        a ray stops once its colour transmittance is below `early_stop_transmittance` and its depth is found,
        or once it reaches a known table (`nerf.table: known`), which ends its depth where nothing in front did.

        Returns:
            rgb (R, 3), opacity (R,), distance (R,) along the ray where transmittance first falls below
            `depth_transmittance` (NaN where it never does); with `expected`, also expected_distance (R,): the
            weight-averaged sample distance (RGBGrasp's expected depth), NaN where `distance` is.
        """
        cfg = self.config
        boundaries = self.render_boundaries if boundaries is None else boundaries
        n_all = origins.shape[0]
        rgb = torch.zeros(n_all, 3, device=self.device)
        opacity = torch.zeros(n_all, device=self.device)
        distance = torch.full((n_all,), math.nan, device=self.device)
        weighted_t = torch.zeros(n_all, device=self.device)  # Σ w t and Σ w of the samples depth counts
        depth_weight = torch.zeros(n_all, device=self.device)
        depth_left = torch.ones(n_all, device=self.device)  # transmittance for depth past the last sample
        t_table = table_distance(cfg, origins, dirs)
        background = self.field.background(dirs) if cfg.background == "learned" else torch.zeros_like(rgb)
        n_steps = boundaries.numel() - 1
        for c0 in range(0, n_all, cfg.render_chunk_rays):
            chunk = torch.arange(c0, min(c0 + cfg.render_chunk_rays, n_all), device=self.device)
            alive = chunk
            t_rgb = torch.ones(alive.numel(), device=self.device)
            t_depth = torch.ones(alive.numel(), device=self.device)
            for s0 in range(0, n_steps, _STAGE_STEPS) if self.proposal is None else [0]:  # proposals: one stage
                o, d = origins[alive], dirs[alive]
                if self.proposal is None:
                    t_stop = t_table[alive]
                    t_starts, t_ends, idx = self.grid.sample(o, d, boundaries, s0, s0 + _STAGE_STEPS, t_stop)
                    t_starts, t_ends, idx = end_at_table(t_starts, t_ends, idx, t_stop)
                else:
                    t_starts, t_ends, idx, _ = self._proposal_samples(o, d, boundaries, training=False)
                if t_starts.numel():
                    n = alive.numel()
                    points = o[idx] + d[idx] * (0.5 * (t_starts + t_ends))[:, None]
                    sigmas, rgbs = self.field(points, spherical_harmonics(d, cfg.sh_degree)[idx])
                    trans, alpha = transmittance_and_alpha(t_starts, t_ends, sigmas, idx, n, t_rgb)
                    w = trans * alpha
                    rgb.index_add_(0, alive, accumulate_along_rays(w, idx, n, rgbs))
                    opacity.index_add_(0, alive, accumulate_along_rays(w, idx, n)[:, 0])
                    tau = torch.zeros(n, device=self.device).index_add_(0, idx, sigmas * (t_ends - t_starts))
                    t_rgb = t_rgb * torch.exp(-tau)
                    low = points[:, 2] <= table_z_m + cfg.depth_max_height_m
                    sig_d = torch.where(low, sigmas, torch.zeros_like(sigmas))
                    if expected:
                        trans_d, alpha_d = transmittance_and_alpha(t_starts, t_ends, sig_d, idx, n, t_depth)
                        w_d = trans_d * alpha_d
                        depth_weight.index_add_(0, alive, accumulate_along_rays(w_d, idx, n)[:, 0])
                        t_mid = (0.5 * (t_starts + t_ends))[:, None]
                        weighted_t.index_add_(0, alive, accumulate_along_rays(w_d, idx, n, t_mid)[:, 0])
                    dist = depth_at_transmittance(t_starts, t_ends, sig_d, idx, n, cfg.depth_transmittance, t_depth)
                    found = ~torch.isnan(dist) & torch.isnan(distance[alive])
                    distance[alive[found]] = dist[found]
                    tau_d = torch.zeros(n, device=self.device).index_add_(0, idx, sig_d * (t_ends - t_starts))
                    t_depth = t_depth * torch.exp(-tau_d)
                    depth_left[alive] = t_depth
                keep = (t_rgb >= cfg.early_stop_transmittance) | (t_depth >= cfg.depth_transmittance)
                if self.proposal is None:  # past the table nothing is left to see
                    keep &= t_table[alive] > float(boundaries[min(s0 + _STAGE_STEPS, n_steps)])
                alive, t_rgb, t_depth = alive[keep], t_rgb[keep], t_depth[keep]
                if alive.numel() == 0:
                    break
            # what the ray sees past its samples, as in training: the known table, or what lies beyond the box
            behind = self._colour_behind(origins[chunk], dirs[chunk], t_table[chunk], background[chunk])
            rgb[chunk] += (1.0 - opacity[chunk])[:, None] * behind
        on_table = torch.isfinite(t_table)  # an opaque known table ends the depth of a ray nothing stopped before
        distance = torch.where(distance.isnan() & on_table, t_table, distance)
        out = {"rgb": rgb, "opacity": opacity, "distance": distance}
        if expected:
            table_weight = torch.where(on_table, depth_left, 0.0)
            weighted_t = weighted_t + table_weight * torch.where(on_table, t_table, 0.0)
            depth_weight = depth_weight + table_weight
            out["expected_distance"] = torch.where(
                distance.isnan(), distance, weighted_t / depth_weight.clamp_min(1e-12)
            )
        return out

    def _camera_rays(self, camera: Camera) -> tuple[torch.Tensor, torch.Tensor]:
        o, d = camera.pixel_rays()
        return (
            torch.as_tensor(o, dtype=torch.float32, device=self.device),
            torch.as_tensor(d, dtype=torch.float32, device=self.device),
        )

    # -- the fitted field on disk ---------------------------------------------------------------
    FIELD_VERSION = 3
    """version of the file `save_field` writes (2: the occupancy grid keeps its allowed region; 3: the table)"""

    def save_field(self, path: str | Path) -> Path:
        """Write what rendering needs (config, field, occupancy grid, proposal sampler) to `path`, atomically.

        Frames and optimiser state are not kept: `load_field` gives a trainer that renders, not one that resumes.
        """
        import configs

        path = Path(path)
        payload = {
            "version": self.FIELD_VERSION,
            "nerf": configs.to_dict(self.config),
            "step": self.step,
            "field": self.field.state_dict(),
            "grid": self.grid.state_dict(),
            "proposal": None if self.proposal is None else self.proposal.state_dict(),
        }
        tmp = path.with_name(f".{path.name}.tmp")
        torch.save(payload, tmp)
        tmp.replace(path)
        return path

    @classmethod
    def load_field(cls, path: str | Path, device: str | torch.device = "cpu") -> "NeRFTrainer":
        """A trainer holding the field `save_field` wrote, ready to render (it has no frames)."""
        import configs

        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: no such NeRF field file (`evonerf nerf fit` writes field.pt)")
        try:
            payload = torch.load(path, map_location=device, weights_only=True)
        except Exception as error:  # torch raises many types for a damaged file
            raise InputError(f"{path}: cannot be read as a NeRF field ({type(error).__name__})") from None
        if not isinstance(payload, dict) or payload.get("version") != cls.FIELD_VERSION:
            raise InputError(f"{path}: not a NeRF field file of version {cls.FIELD_VERSION}")
        trainer = cls(configs.from_dict(NeRFConfig, payload["nerf"]), device=device)
        trainer.field.load_state_dict(payload["field"])
        trainer.grid.load_state_dict(payload["grid"])
        if trainer.proposal is not None:
            trainer.proposal.load_state_dict(payload["proposal"])
        trainer.step = int(payload["step"])
        return trainer

    # -- everything learned, to resume from -----------------------------------------------------
    STATE_VERSION = 3
    """version of `state_dict`'s layout (3: the cameras' corrections share one optimiser parameter group)"""

    def state_dict(self) -> dict:
        """Everything the trainer has learned: frames, refined poses, field, occupancy grid, optimiser moments,
        random state and the reset history (pixels that no longer train, cells held open, the frames after it).
        A copy on the CPU that training on does not change, loadable with `torch.load(..., weights_only=True)`;
        `load_state_dict` restores it exactly, into as many trainers as wanted."""
        import configs

        return _snapshot(
            {
                "version": self.STATE_VERSION,
                "nerf": configs.to_dict(self.config),
                "step": self.step,
                "points_trained": self.points_trained,
                "train_seconds": self.train_seconds,
                "generator": self.generator.get_state(),
                "field": self.field.state_dict(),
                "grid": self.grid.state_dict(),
                "proposal": None if self.proposal is None else self.proposal.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "camera_optimizer": self.camera_optimizer.state_dict(),
                "images": self.images,
                "Ks": self.Ks,
                "poses": self.poses,
                "pose_deltas": self.pose_deltas,
                "relative_depths": self.relative_depths,
                "trainable": self._trainable,
                "rays_drawn": self.rays_drawn,
                "open_cells": self._open_cells,
                "open_until": self._open_until,
                "frames_at_reset": self._frames_at_reset,
            }
        )

    def load_state_dict(self, state: dict) -> None:
        """Restore what `state_dict` returned into this trainer, which must be new (no frames) and built with the
        same `nerf` config; training on afterwards equals training on from where the state was taken."""
        import configs

        if not isinstance(state, dict) or state.get("version") != self.STATE_VERSION:
            raise InputError(f"not a NeRF trainer state of version {self.STATE_VERSION}")
        if state["nerf"] != configs.to_dict(self.config):
            raise InputError("the NeRF trainer state was saved with a different nerf config")
        if self.images:
            raise InputError("load_state_dict needs a new trainer, this one already has frames")
        state = _snapshot(state)  # training mutates what it is given in place; the state may seed other trainers
        for image, K, pose, depth in zip(state["images"], state["Ks"], state["poses"], state["relative_depths"]):
            self.add_frame(image.numpy(), pose.numpy().astype(np.float64), K.numpy().astype(np.float64), depth)
        with torch.no_grad():
            for delta, saved in zip(self.pose_deltas, state["pose_deltas"]):
                delta.copy_(saved)
        self._trainable = [t.to(self.device) for t in state["trainable"]]
        if self._trainable:
            self._index_trainable()
        self.rays_drawn = state["rays_drawn"].to(self.device)
        self._open_cells = state["open_cells"].to(self.device)
        self._open_until = int(state["open_until"])
        self._frames_at_reset = int(state["frames_at_reset"])
        self.field.load_state_dict(state["field"])
        self.grid.load_state_dict(state["grid"])
        if self.proposal is not None:
            self.proposal.load_state_dict(state["proposal"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.camera_optimizer.load_state_dict(state["camera_optimizer"])
        self.generator.set_state(state["generator"])
        self.step = int(state["step"])
        self.points_trained = int(state["points_trained"])
        self.train_seconds = float(state["train_seconds"])

    def render(self, camera: Camera, table_z_m: float = 0.0) -> dict[str, np.ndarray]:
        """Render a pinhole view: rgb (H, W, 3), opacity (H, W), depth (H, W) z-depth metres (NaN = none)."""
        o, d = self._camera_rays(camera)
        out = self.render_rays(o, d, table_z_m=table_z_m)
        shape = (camera.height, camera.width)
        distance = out["distance"].cpu().numpy().reshape(shape)
        return {
            "rgb": out["rgb"].cpu().numpy().reshape(*shape, 3),
            "opacity": out["opacity"].cpu().numpy().reshape(shape),
            "depth": camera.z_depth_of_ray_distance(distance).astype(np.float32),
        }

    def render_depth(
        self, camera: Camera, table_z_m: float = 0.0, rule: Literal["transmittance", "expected"] = "transmittance"
    ) -> np.ndarray:
        """(H, W) float32 z-depth in metres, NaN where transmittance never falls below 0.9.

        `rule` "transmittance": where it first falls below 0.9 (Evo-NeRF C.1); "expected": the weight-averaged
        sample depth (RGBGrasp).
        """
        if rule not in ("transmittance", "expected"):
            raise InputError(f"depth rule must be 'transmittance' or 'expected', got {rule!r}")
        o, d = self._camera_rays(camera)
        out = self.render_rays(o, d, table_z_m=table_z_m, expected=rule == "expected")
        distance = out["distance" if rule == "transmittance" else "expected_distance"].cpu().numpy()
        return camera.z_depth_of_ray_distance(distance.reshape(camera.height, camera.width)).astype(np.float32)

    def render_heightmap(self, grid_xy: tuple[np.ndarray, np.ndarray], table_z_m: float = 0.0) -> np.ndarray:
        """Orthographic top-down heightmap (H, W) float32: height above the table, metres; NaN = no surface.

        `grid_xy` is the world x and y of each cell centre, each (H, W) (`HeightmapSpec.pixel_centres_world()`).

        Rays start `depth_max_height_m` above the table (density above is ignored anyway) and step
        down by the smallest marching step (no cone growth for parallel rays) to the table plane: a
        surface below the table is not one a gripper can reach, so it reads as no surface. Regions that
        float (`floater_gap_m`, seen by rays cast up from the table) read as no surface too.
        """
        x, y = (np.asarray(a, dtype=np.float64) for a in grid_xy)
        height = self._vertical_hits(x, y, table_z_m, up=False)
        gap = self.config.floater_gap_m
        if gap > 0:  # rays cast up only where a region stands: no other pixel can float or hold one
            high = np.nan_to_num(height, nan=0.0) > gap
            underside = np.full(height.shape, np.nan, dtype=np.float32)
            if high.any():
                underside[high] = self._vertical_hits(x[high], y[high], table_z_m, up=True)
            height = drop_floaters(height, underside, gap)
        return height

    def _vertical_hits(self, x: np.ndarray, y: np.ndarray, table_z_m: float, up: bool) -> np.ndarray:
        """(H, W) float32 height above the table of the first surface met by vertical rays at (x, y), cast down
        from `depth_max_height_m` or up from the table (from the top of its slab where the table is learned, not to
        meet the table itself); NaN where they meet none."""
        cfg = self.config
        top = cfg.depth_max_height_m
        start = (cfg.table_slab_m if cfg.table == "learned" else 0.0) if up else top
        o = np.stack([x.ravel(), y.ravel(), np.full(x.size, table_z_m + start)], -1)
        d = np.tile([0.0, 0.0, 1.0 if up else -1.0], (x.size, 1))
        out = self.render_rays(
            torch.as_tensor(o, dtype=torch.float32, device=self.device),
            torch.as_tensor(d, dtype=torch.float32, device=self.device),
            step_boundaries(0.0, top - start if up else top, 0.0, self.dt_min, self.dt_min),
            table_z_m,
        )
        distance = out["distance"].cpu().numpy().reshape(x.shape)
        return (start + distance if up else top - distance).astype(np.float32)


def drop_floaters(height_m: np.ndarray, underside_m: np.ndarray, gap_m: float) -> np.ndarray:
    """A copy of a heightmap whose floating regions read as no surface (NaN).

    A region is 8-connected pixels of `height_m` higher than `gap_m`; it floats when none of its pixels has an
    `underside_m` (the first surface a ray cast up from the table meets, NaN = none) within `gap_m` of the table.
    """
    high = np.nan_to_num(height_m, nan=0.0) > gap_m
    regions, n = ndimage.label(high, structure=np.ones((3, 3), dtype=bool))
    held = np.zeros(n + 1, dtype=bool)
    held[0] = True  # not a region: kept as it is
    held[regions[high & (np.nan_to_num(underside_m, nan=np.inf) <= gap_m)]] = True
    out = np.array(height_m, dtype=np.float32)
    out[~held[regions]] = np.nan
    return out


def _snapshot(value):
    """Nested dicts and lists as they are, every tensor in them copied to the CPU and detached."""
    if torch.is_tensor(value):
        return value.detach().to("cpu", copy=True)
    if isinstance(value, dict):
        return {key: _snapshot(v) for key, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_snapshot(v) for v in value)
    return value


def _scaled_gradient(x: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """x itself, whose gradient is multiplied by `scale` on the way back."""
    return x * scale + (x * (1.0 - scale)).detach()
