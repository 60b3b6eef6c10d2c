"""The decluttering methods: what each one sees (its heightmap) and which planner grasps from it.

| method | heightmap | planner |
|---|---|---|
| `evonerf` | the evolving NeRF: weights kept between grasps, occupancy-masked reset where the scene changed | Rad-Net |
| `scratch` | a NeRF trained from scratch on each capture pass | Rad-Net |
| `analytic` | the evolving NeRF | the analytic antipodal planner (Dex-Net 2.0's analytic baseline in spirit) |
| `oracle` | ground-truth heights (no capture) | Rad-Net |
| `label` | ground-truth heights (no capture) | the best ground-truth label, fitted as Rad-Net is: the upper bound |
| `rgbd` | a simulated depth sensor that misreads glass, views fused | Rad-Net |
| `sixdof` | the evolving NeRF's depth at the capture views, fused into a point cloud | the 6-DoF scorer |
| `sixdof_gt` | the true depth of the capture views, fused into a point cloud | the 6-DoF scorer |
| `sixdof_rgbd` | the simulated depth sensor's views, fused into a point cloud | the 6-DoF scorer |

Every perception takes the frames of a capture pass (`observe`), trains between them (`train`), and renders the
top-down heightmap Rad-Net reads (`heightmap`) and, for the 6-DoF planner, the point cloud (`cloud`);
`frames_held` is how many frames those stand on (an evolving NeRF's include earlier passes');
`after_grasp` tells it what was executed and where objects left or moved. `evonerf.declutter.remote` runs the
evolving NeRF and Rad-Net in a service instead.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from configs import InputError
from datasets.heightmap import gt_heightmap
from evonerf.camera import Camera
from evonerf.declutter.config import METHODS
from evonerf.pointcloud import PointCloud, fuse_depths
from radnet.heightmap import HeightmapSpec

__all__ = ["Method", "build_method", "NeRFPerception", "RGBDPerception", "OraclePerception", "TrueDepthPerception"]


class NeRFPerception:
    """A NeRF of the table; `evolving` keeps its weights across grasps (Evo-NeRF), else one per pass."""

    takes_frames = True

    def __init__(self, config, spec: HeightmapSpec, seed: int, evolving: bool):
        self.config, self.spec, self.seed, self.evolving = config, spec, seed, evolving
        self.trainer = None
        self.passes = 0
        self.pass_frames: list[tuple[int, Camera]] = []  # this pass's frames: trainer index, camera

    def begin_pass(self) -> None:
        from evonerf.nerf.trainer import NeRFTrainer

        if self.trainer is None or not self.evolving:  # the evolving NeRF keeps its weights and its frames
            self.trainer = NeRFTrainer(self.config.nerf, device=self.config.device, seed=self.seed + self.passes)
        self.passes += 1
        self.pass_frames = []

    @property
    def frames_held(self) -> int:
        return self.trainer.n_frames if self.trainer is not None else 0

    def observe(self, table, camera: Camera, T_world_cam_believed: np.ndarray, seed: int) -> None:
        index = self.trainer.add_frame(table.render(camera, seed), T_world_cam_believed, camera.K)
        self.pass_frames.append((index, camera))

    def train(self, steps: int) -> None:
        if steps > 0:
            self.trainer.train(steps)

    @property
    def steps(self) -> int:
        return 0 if self.trainer is None else self.trainer.step

    def heightmap(self, table) -> np.ndarray:
        return self.trainer.render_heightmap(self.spec.pixel_centres_world())

    def cloud(self, table) -> PointCloud:
        """The NeRF's depth (`cloud.nerf_depth`) at `cloud.nerf_views` of this pass's views (their refined poses,
        `cloud.nerf_downscale` times smaller), fused."""
        c = self.config.cloud
        if c.nerf_downscale < 1:
            raise InputError(f"cloud.nerf_downscale must be at least 1, got {c.nerf_downscale}")
        n = min(c.nerf_views, len(self.pass_frames))
        picks = np.linspace(0, len(self.pass_frames) - 1, n).round().astype(int) if n else []
        scale = np.diag([1 / c.nerf_downscale, 1 / c.nerf_downscale, 1.0])
        cameras = [
            Camera(
                scale @ cam.K,
                self.trainer.refined_pose(i),
                cam.width // c.nerf_downscale,
                cam.height // c.nerf_downscale,
            )
            for i, cam in (self.pass_frames[p] for p in picks)
        ]
        return fuse_depths([self.trainer.render_depth(camera, rule=c.nerf_depth) for camera in cameras], cameras, c)

    def after_grasp(self, grasp, success: bool, boxes: list[np.ndarray]) -> None:
        # the occupancy-masked reset: the boxes' cells are emptied and old frames stop training rays through them
        if self.evolving and self.trainer is not None:
            for lo, hi in boxes:
                self.trainer.reset_region(lo, hi)


class RGBDPerception:
    """The simulated depth sensor (`evonerf.rgbd`): each frame's depth back-projected, the views fused."""

    takes_frames = True
    steps = 0

    def __init__(self, config, spec: HeightmapSpec, seed: int):
        self.config, self.spec = config, spec
        self.rng = np.random.default_rng(seed)
        self.views: list[np.ndarray] = []
        self.depths: list[tuple[np.ndarray, Camera]] = []
        self._scene = None

    def begin_pass(self) -> None:
        self.views, self.depths, self._scene = [], [], None

    @property
    def frames_held(self) -> int:
        return len(self.views)

    def observe(self, table, camera: Camera, T_world_cam_believed: np.ndarray, seed: int) -> None:
        from evonerf.rgbd import depth_to_heightmap, rgbd_depth

        self._scene = self._scene or table.scene()
        depth = rgbd_depth(self._scene, camera, self.config.rgbd, self.rng)
        believed = Camera(camera.K, T_world_cam_believed, camera.width, camera.height)
        self.views.append(depth_to_heightmap(depth, believed, self.spec))
        self.depths.append((depth, believed))

    def cloud(self, table) -> PointCloud:
        return fuse_depths(*zip(*self.depths), self.config.cloud) if self.depths else PointCloud.empty()

    def train(self, steps: int) -> None:
        pass

    def heightmap(self, table) -> np.ndarray:
        from evonerf.rgbd import fuse_heightmaps

        return fuse_heightmaps(self.views) if self.views else np.full(self.spec.shape, np.nan, np.float32)

    def after_grasp(self, grasp, success: bool, boxes: list[np.ndarray]) -> None:
        pass


class OraclePerception:
    """Ground-truth heights of the table now (`datasets.heightmap.gt_heightmap`); needs no frames."""

    takes_frames = False
    steps = 0
    frames_held = 0

    def __init__(self, config, spec: HeightmapSpec):
        self.spec, self.ceiling_m = spec, config.nerf.depth_max_height_m

    def begin_pass(self) -> None:
        pass

    def observe(self, table, camera, T_world_cam_believed, seed) -> None:
        pass

    def train(self, steps: int) -> None:
        pass

    def heightmap(self, table) -> np.ndarray:
        return gt_heightmap(table.scene(), self.spec, self.ceiling_m)

    def after_grasp(self, grasp, success: bool, boxes: list[np.ndarray]) -> None:
        pass


class TrueDepthPerception(OraclePerception):
    """The exact depth of every capture view (`evonerf.rgbd.true_depth`, true poses), fused into a cloud; its
    heightmap is the ground truth's."""

    takes_frames = True

    def __init__(self, config, spec: HeightmapSpec):
        super().__init__(config, spec)
        self.config = config
        self.depths: list[tuple[np.ndarray, Camera]] = []

    def begin_pass(self) -> None:
        self.depths = []

    @property
    def frames_held(self) -> int:
        return len(self.depths)

    def observe(self, table, camera, T_world_cam_believed, seed) -> None:
        from evonerf.rgbd import true_depth

        self.depths.append((true_depth(table.scene(), camera), camera))

    def cloud(self, table) -> PointCloud:
        return fuse_depths(*zip(*self.depths), self.config.cloud) if self.depths else PointCloud.empty()


@dataclass
class Method:
    """A method of the comparison: its perception, its planner, and Rad-Net as the early-stop judge.

    `reads` is what the planner plans on: the perception's `heightmap` (top-down planners) or its `cloud`.
    """

    name: str
    perception: object
    planner: object
    judge: object
    reads: str = "heightmap"


def build_method(name: str, config, net, seed: int, table=None, labels=None) -> Method:
    """The method `name` (one of `METHODS`) for a root config and a Rad-Net; `seed` seeds its NeRF or sensor.

    `label` plans on the objects of `table` (a `SimTable`) with the label store `labels` (`TopDownLabels`).
    """
    from evonerf.planners import AnalyticPlanner, LabelPlanner, RadNetPlanner

    if name not in METHODS:
        raise InputError(f"unknown method '{name}'; methods: {', '.join(METHODS)}")
    spec = HeightmapSpec.from_config(config.heightmap)
    radnet = RadNetPlanner.from_config(net, config)
    if name in ("evonerf", "scratch", "analytic", "sixdof"):
        perception = NeRFPerception(config, spec, seed, evolving=name != "scratch")
    elif name in ("rgbd", "sixdof_rgbd"):
        perception = RGBDPerception(config, spec, seed)
    elif name == "sixdof_gt":
        perception = TrueDepthPerception(config, spec)
    else:
        perception = OraclePerception(config, spec)
    judge = copy.copy(radnet)  # the same net; it reads the best grasp's confidence however low, for the traces
    judge.min_confidence = 0.0
    if name.startswith("sixdof"):
        from evonerf.planners.sixdof import SixDofPlanner
        from sixdof.network import load

        planner = SixDofPlanner(load(config.sixdof.checkpoint or None), config.sixdof, config.grasps.gripper, seed)
        return Method(name, perception, planner, judge, reads="cloud")
    if name == "analytic":
        planner = AnalyticPlanner.from_config(config)
    elif name == "label":
        if table is None or labels is None:
            raise InputError("the label method needs the simulated table and a label store")
        planner = LabelPlanner(labels, table.scene, config.planner.k, config.grasps.min_quality)
    else:
        planner = radnet
    return Method(name, perception, planner, judge)
