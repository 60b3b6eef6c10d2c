"""An analytic top-down antipodal grasp planner on heightmaps, in the spirit of Dex-Net 2.0's analytic baseline.

It is *not* Dex-Net's learned GQ-CNN: nothing is trained. Like Dex-Net 2.0's antipodal depth-image sampler
it looks for two contacts whose surface normals (from the heightmap gradient) lie inside the friction cone
of the closing axis and that fit the stroke. Instead of Dex-Net's robust Ferrari–Canny metric it scores a
grasp by three closed-form terms:

- antipodality: how far inside the friction cone (half-angle atan μ) the worse contact normal lies;
- clearance: how far below the finger tips the ground under the open fingers is;
- gravity torque: how close the grasp centre is to the height-weighted centroid of the object it holds.

Every object pixel is a candidate location and `n_angles` closing axes are tried there. Each candidate is
fitted by `radnet.hand.fit_top_down`, the rule Rad-Net and the labels share: the lowest height at which the
palm and both open fingers clear the heightmap, on the middle of the run of material the pads close on. A
candidate is kept only if it fits and both run edges are antipodal. The best candidates are re-tried at the
angle their contact normals give.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from configs import InputError
from datasets.grasps import GraspConfig
from evonerf.planners.config import AnalyticConfig
from radnet.hand import fit_top_down
from radnet.heightmap import HeightmapSpec, TopDownGrasp

__all__ = ["AnalyticPlanner"]

_CHUNK = 512
_MIN_GRADIENT = 1e-5


class AnalyticPlanner:
    """Top-down antipodal grasps from heightmap geometry alone; deterministic for a given seed.

    Args:
        config: sampling and scoring settings (`AnalyticConfig()` if None).
        grasps: gripper geometry and friction coefficient (`GraspConfig()` if None).
        seed: seed of the rng that subsamples candidates when there are more than `config.max_candidates`;
            a fresh rng is made from it on every call, so the same heightmap always gives the same grasps.
        k: number of grasps returned at most.
    """

    def __init__(
        self, config: AnalyticConfig | None = None, grasps: GraspConfig | None = None, seed: int = 0, k: int = 5
    ):
        self.config = config or AnalyticConfig()
        self.grasps = grasps or GraspConfig()
        self.seed = seed
        self.k = k
        c = self.config
        if k < 1:
            raise InputError(f"planner.k must be at least 1, got {k}")
        if c.n_angles < 1 or c.max_candidates < 1 or c.n_refine < 0:
            raise InputError("planner.analytic: n_angles and max_candidates must be >= 1, n_refine >= 0")
        if not self.grasps.friction_coefficient > 0:
            raise InputError(f"grasps.friction_coefficient must be positive, got {self.grasps.friction_coefficient}")
        if c.normal_smoothing_px < 0:
            raise InputError("planner.analytic.normal_smoothing_px must be >= 0")
        if not (c.clearance_scale_m > 0 and c.com_scale_m > 0 and c.max_height_m > 0):
            raise InputError("planner.analytic: clearance_scale_m, com_scale_m and max_height_m must be positive")

    @classmethod
    def from_config(cls, config) -> "AnalyticPlanner":
        """The planner of a root `evonerf.config.Config` (its planner, grasps and seed sections)."""
        return cls(config.planner.analytic, config.grasps, config.seed, config.planner.k)

    def plan(self, heightmap_m: np.ndarray, spec: HeightmapSpec) -> tuple[list[TopDownGrasp], np.ndarray]:
        """The best top-down grasps of a heightmap.

        Args:
            heightmap_m: (H, W) float32 height above the table, metres, NaN = nothing seen; the grid of `spec`.
            spec: pixel ↔ world conversion of the heightmap.

        Returns:
            grasps: up to `k` `TopDownGrasp`s, world frame, best first, no two centres within `nms_radius_m`;
                width = distance between the contacts; confidence = score in (0, 1]. Empty if none is feasible.
            scores: (len(grasps),) float32, the confidences.
        """
        c = self.config
        raw = spec.check(heightmap_m)
        finite = np.isfinite(raw)
        height = np.clip(np.where(finite, raw, 0.0), 0.0, c.max_height_m).astype(np.float64)
        mask = finite & (height >= c.object_min_height_m)
        if not mask.any():
            return [], np.zeros(0, dtype=np.float32)
        labels, n_labels = ndimage.label(mask, structure=np.ones((3, 3)))
        com = np.asarray(ndimage.center_of_mass(height, labels, np.arange(1, n_labels + 1)), dtype=np.float64)
        smooth = ndimage.gaussian_filter(height, c.normal_smoothing_px) if c.normal_smoothing_px > 0 else height
        grad_v, grad_u = np.gradient(smooth)
        maps = _Maps(height, labels, np.vstack([[np.nan, np.nan], com]), grad_u, grad_v)

        vs, us = np.nonzero(mask)
        n_pixels = len(vs)
        total = n_pixels * c.n_angles
        pick = np.arange(total)
        if total > c.max_candidates:
            rng = np.random.default_rng(self.seed)
            pick = np.sort(rng.choice(total, size=c.max_candidates, replace=False))
        pixel, angle = pick % n_pixels, pick // n_pixels
        u0, v0 = us[pixel].astype(np.float64), vs[pixel].astype(np.float64)
        theta = angle * (math.pi / c.n_angles)
        result = self._evaluate_chunked(maps, spec, u0, v0, theta)

        if c.n_refine and result["score"].max() > 0:
            best = np.argsort(-result["score"], kind="stable")[: c.n_refine]
            best = best[result["score"][best] > 0]
            refined = self._evaluate_chunked(
                maps, spec, result["u"][best], result["v"][best], result["theta_normals"][best]
            )
            better = refined["score"] > result["score"][best]
            for key in result:
                result[key][best[better]] = refined[key][better]
        return self._select(result, spec)

    def _select(self, result: dict[str, np.ndarray], spec: HeightmapSpec) -> tuple[list[TopDownGrasp], np.ndarray]:
        order = np.argsort(-result["score"], kind="stable")
        order = order[result["score"][order] > 0]
        x, y = spec.pixel_to_world(result["u"], result["v"])
        radius2 = self.config.nms_radius_m**2
        chosen: list[int] = []
        for i in order:
            if len(chosen) >= self.k:
                break
            if all((x[i] - x[j]) ** 2 + (y[i] - y[j]) ** 2 >= radius2 for j in chosen):
                chosen.append(int(i))
        grasps = [
            TopDownGrasp(
                float(x[i]),
                float(y[i]),
                float(result["z"][i]),
                float(result["theta"][i] % math.pi),
                float(result["width"][i]),
                float(result["score"][i]),
            )
            for i in chosen
        ]
        return grasps, np.array([g.confidence for g in grasps], dtype=np.float32)

    def _evaluate_chunked(
        self, maps: "_Maps", spec: HeightmapSpec, u0: np.ndarray, v0: np.ndarray, theta: np.ndarray
    ) -> dict[str, np.ndarray]:
        parts = [
            self._evaluate(maps, spec, u0[i : i + _CHUNK], v0[i : i + _CHUNK], theta[i : i + _CHUNK])
            for i in range(0, len(u0), _CHUNK)
        ]
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}

    def _evaluate(
        self, maps: "_Maps", spec: HeightmapSpec, u0: np.ndarray, v0: np.ndarray, theta: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Fit candidates at pixel coordinates (u0, v0) with closing angles theta (N,) and score them."""
        c = self.config
        fitted = fit_top_down(maps.height, spec, u0, v0, theta, self.grasps.gripper, self.grasps.fit, chunk=_CHUNK)
        valid = fitted.valid.copy()
        cos, sin = np.cos(fitted.theta), np.sin(fitted.theta)
        normals = []
        for jaw in (0, 1):
            pu, pv = (np.nan_to_num(fitted.contacts_uv[:, jaw, i]) for i in (0, 1))
            gu = ndimage.map_coordinates(maps.grad_u, [pv, pu], order=1, mode="nearest")
            gv = ndimage.map_coordinates(maps.grad_v, [pv, pu], order=1, mode="nearest")
            normals.append(np.stack([gu, -gv], axis=1))  # uphill direction, world (x, y): the inward normal
        inward_1, inward_2 = normals
        norm_1, norm_2 = np.linalg.norm(inward_1, axis=1), np.linalg.norm(inward_2, axis=1)
        valid &= (norm_1 > _MIN_GRADIENT) & (norm_2 > _MIN_GRADIENT)
        unit_1 = inward_1 / np.maximum(norm_1, _MIN_GRADIENT)[:, None]
        unit_2 = inward_2 / np.maximum(norm_2, _MIN_GRADIENT)[:, None]
        # jaw 1 pushes along +axis onto contact 1, jaw 2 along −axis onto contact 2
        cos_1 = unit_1[:, 0] * cos + unit_1[:, 1] * sin
        cos_2 = -(unit_2[:, 0] * cos + unit_2[:, 1] * sin)
        cos_cone = math.cos(math.atan(self.grasps.friction_coefficient))
        antipodal = (np.minimum(cos_1, cos_2) - cos_cone) / (1.0 - cos_cone)
        valid &= antipodal > 0
        turned = unit_1 - unit_2
        theta_normals = np.arctan2(turned[:, 1], turned[:, 0]) % math.pi

        cu, cv = np.nan_to_num(fitted.u), np.nan_to_num(fitted.v)
        label = maps.labels[
            _clip_index(np.rint(cv), maps.labels.shape[0]), _clip_index(np.rint(cu), maps.labels.shape[1])
        ]
        com_v, com_u = maps.com[label, 0], maps.com[label, 1]
        offset = np.hypot(cu - com_u, cv - com_v) * spec.metres_per_px
        gravity = np.where(label > 0, 1.0 / (1.0 + (np.nan_to_num(offset) / c.com_scale_m) ** 2), 0.0)
        valid &= label > 0
        clearance = np.clip(np.nan_to_num(fitted.finger_clearance) / c.clearance_scale_m, 0.0, 1.0)
        score = np.where(valid, np.clip(antipodal, 0.0, 1.0) * clearance * gravity, 0.0)
        return {
            "score": score,
            "u": cu,
            "v": cv,
            "theta": fitted.theta,
            "theta_normals": theta_normals,
            "z": fitted.z,
            "width": np.where(valid, fitted.width, np.nan),
        }


class _Maps:
    """Per-heightmap arrays shared by all candidates."""

    def __init__(self, height, labels, com, grad_u, grad_v):
        self.height, self.labels, self.com = height, labels, com
        self.grad_u, self.grad_v = grad_u, grad_v


def _clip_index(x: np.ndarray, size: int) -> np.ndarray:
    return np.clip(x.astype(np.int64), 0, size - 1)
