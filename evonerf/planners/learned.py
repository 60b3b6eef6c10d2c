"""Rad-Net as a `Planner`: the learned location and rotation nets on a heightmap (Evo-NeRF C)."""

from __future__ import annotations

import numpy as np

from configs import InputError
from datasets.grasps import GraspConfig
from radnet.config import PredictConfig
from radnet.heightmap import HeightmapSpec, TopDownGrasp
from radnet.inference import predict
from radnet.model import RadNet

__all__ = ["RadNetPlanner"]


class RadNetPlanner:
    """Grasps from Rad-Net's inference (`radnet.predict`); scores are its success probabilities.

    Args:
        net: a `RadNet` (trained or not). With `export=True` the planner runs `net.export()`, plain torch
            layers with the same outputs in eval mode; an already exported net is used as it is.
        config: NMS, masking and grasp-geometry settings of `radnet.predict` (`PredictConfig()` if None).
        k: number of grasps returned at most.
        export: run the exported copy of the net.
        grasps: the `grasps` section: the hand and the fitting rule (`GraspConfig()` if None).
        min_confidence: grasps below this confidence are left out.
    """

    def __init__(
        self,
        net: RadNet,
        config: PredictConfig | None = None,
        k: int = 5,
        export: bool = True,
        grasps=None,
        min_confidence: float = 0.0,
    ):
        if k < 1:
            raise InputError(f"planner.k must be at least 1, got {k}")
        if not 0.0 <= min_confidence <= 1.0:
            raise InputError(f"planner.min_confidence must be in [0, 1], got {min_confidence}")
        self.min_confidence = min_confidence
        self.config = config or PredictConfig()
        self.grasps = grasps or GraspConfig()
        self.k = k
        self.net = net.export() if export and not net.exported else net
        self.net.eval()

    @classmethod
    def from_config(cls, net: RadNet, config) -> "RadNetPlanner":
        """The planner of a root `evonerf.config.Config` (its predict and planner sections)."""
        p = config.planner
        return cls(net, config.predict, p.k, p.export_radnet, config.grasps, p.min_confidence)

    def plan(self, heightmap_m: np.ndarray, spec: HeightmapSpec) -> tuple[list[TopDownGrasp], np.ndarray]:
        """Rad-Net's `k` best grasps of a heightmap (see `Planner.plan`); scores = confidences."""
        heightmap_m = spec.check(heightmap_m)
        if not np.isfinite(heightmap_m).any():  # nothing seen yet (a fresh NeRF): nothing to grasp
            return [], np.zeros(0, dtype=np.float32)
        grasps = predict(
            self.net,
            heightmap_m,
            spec.metres_per_px,
            k=self.k,
            config=self.config,
            centre_xy=spec.centre_xy,
            gripper=self.grasps.gripper,
            fit=self.grasps.fit,
        )
        grasps = sorted((g for g in grasps if g.confidence >= self.min_confidence), key=lambda g: -g.confidence)
        return grasps, np.array([g.confidence for g in grasps], dtype=np.float32)

    def heatmap(self, heightmap_m: np.ndarray, spec: HeightmapSpec) -> np.ndarray:
        """Rad-Net's location heatmap (H, W) of a heightmap: the confidence of a grasp centred at each pixel."""
        from radnet.inference import predict_maps

        return predict_maps(self.net, spec.check(heightmap_m), spec.metres_per_px, self.config)
