"""The labels and the simulator agree: a top-down label, fitted as every planner fits, holds a glass when lifted."""

import dataclasses

import numpy as np
import pytest

from datasets.grasps import GraspConfig
from datasets.heightmap import gt_heightmap
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject, resting_side, stable_poses
from evonerf.planners import LabelPlanner, Planner, TopDownLabels
from evonerf.planners.label import coverage
from evonerf.sim import SimConfig, World
from radnet.heightmap import HeightmapSpec

SPEC = HeightmapSpec(64, 0.0045)
CONFIG = GraspConfig(n_grasps_per_pose=80)


@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> SimConfig:
    return SimConfig(cache_dir=str(tmp_path_factory.mktemp("vhacd")))


@pytest.fixture(scope="module")
def tumbler_scene() -> Scene:
    mesh = make_glassware("tumbler", np.random.default_rng(0))
    transforms, _ = stable_poses(mesh, 10)
    upright = next(i for i, T in enumerate(transforms) if resting_side(T) == "upright")
    T = transforms[upright].copy()
    T[:2, 3] += (0.02, -0.01)
    return Scene([SceneObject(1, "tumbler", mesh, T, upright)])


@pytest.fixture(scope="module")
def best_grasp(tumbler_scene):
    store = TopDownLabels(CONFIG, SPEC.metres_per_px, seed=0)
    planner = LabelPlanner(store, lambda: tumbler_scene, k=3)
    assert isinstance(planner, Planner)
    grasps, scores = planner.plan(gt_heightmap(tumbler_scene, SPEC), SPEC)
    assert grasps and np.all(scores >= CONFIG.min_quality) and np.all(np.diff(scores) <= 0)
    assert coverage(store, tumbler_scene, CONFIG.min_quality) == {1: True}
    return grasps[0]


def test_the_best_label_lifts_the_tumbler(sim, tumbler_scene, best_grasp):
    with World.from_scene(tumbler_scene, sim, CONFIG.gripper) as world:
        outcome = world.execute_grasp(best_grasp)
    assert outcome.success, outcome


def test_the_same_label_drops_it_when_the_hand_squeezes_less_than_the_labels_assume(sim, tumbler_scene, best_grasp):
    weak = dataclasses.replace(sim, gripper=dataclasses.replace(sim.gripper, finger_force_n=0.2))
    with World.from_scene(tumbler_scene, weak, CONFIG.gripper) as world:
        outcome = world.execute_grasp(best_grasp)
    assert not outcome.success and outcome.reason == "not_lifted"


def test_an_upside_down_tumbler_has_no_top_down_label(tumbler_scene):
    obj = tumbler_scene.objects[0]
    flipped = np.diag([1.0, -1.0, -1.0, 1.0]) @ obj.T_world_obj
    flipped[2, 3] -= (obj.mesh.vertices @ flipped[:3, :3].T + flipped[:3, 3])[:, 2].min()
    scene = Scene([dataclasses.replace(obj, T_world_obj=flipped)])
    assert resting_side(flipped) == "upside_down"
    store = TopDownLabels(CONFIG, SPEC.metres_per_px, seed=0)
    assert coverage(store, scene, CONFIG.min_quality) == {1: False}
    assert LabelPlanner(store, lambda: scene).plan(gt_heightmap(scene, SPEC), SPEC)[0] == []
