"""The root config of a run: one section per component, each defined next to what it configures.

Presets in `configs/` and command-line options fill these sections; every run saves the whole
resolved config as `config.yaml`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from datasets.generate import DatasetConfig
from datasets.grasps import GraspConfig
from datasets.render import RenderConfig
from datasets.scene import SceneConfig
from datasets.trajectory import TrajectoryConfig
from evonerf.declutter.config import DeclutterConfig
from evonerf.nerf.config import EvolveConfig, NeRFConfig
from evonerf.planners.config import PlannerConfig
from evonerf.pointcloud import CloudConfig
from evonerf.rgbd import RGBDConfig
from evonerf.service.config import ServiceConfig
from evonerf.sim.config import SimConfig
from radnet.config import PredictConfig, RadNetConfig
from radnet.heightmap import HeightmapConfig
from sixdof.config import SixDofConfig
from train.config import TrainConfig

__all__ = ["Config"]


@dataclass
class Config:
    """Every tunable number of evonerf, by section."""

    seed: int = 0
    """seed of everything random in the run (0 is a seed like any other)"""
    device: str = "cpu"
    """torch device for tensor work: cpu or cuda"""
    scene: SceneConfig = field(default_factory=SceneConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    heightmap: HeightmapConfig = field(default_factory=HeightmapConfig)
    grasps: GraspConfig = field(default_factory=GraspConfig)
    radnet: RadNetConfig = field(default_factory=RadNetConfig)
    predict: PredictConfig = field(default_factory=PredictConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    nerf: NeRFConfig = field(default_factory=NeRFConfig)
    evolve: EvolveConfig = field(default_factory=EvolveConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    rgbd: RGBDConfig = field(default_factory=RGBDConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    sixdof: SixDofConfig = field(default_factory=SixDofConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    declutter: DeclutterConfig = field(default_factory=DeclutterConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
