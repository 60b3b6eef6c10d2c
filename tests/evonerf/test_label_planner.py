"""The labels and the simulator agree: a top-down label, fitted as every planner fits, holds a glass when lifted."""

import dataclasses

import numpy as np
import pytest

import configs
from datasets.grasps import GraspConfig
from datasets.heightmap import gt_heightmap
from datasets.library import TopDownLabels
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject, resting_side, stable_poses
from evonerf.config import Config
from evonerf.planners import LabelPlanner, Planner
from evonerf.planners.label import coverage
from evonerf.sim import World
from radnet.heightmap import HeightmapSpec

SPEC = HeightmapSpec(64, 0.0045)


@pytest.fixture(scope="module", params=["yumi", "panda"])
def hand(request, tmp_path_factory) -> Config:
    """The root config of each hand preset: the default YuMi-like one and `--config panda`."""
    data = configs.load_preset("cpu")
    if request.param == "panda":
        data = configs.merge(data, configs.load_preset("panda"))
    config = configs.from_dict(Config, data)
    config.grasps.n_grasps_per_pose = 80
    config.sim.cache_dir = str(tmp_path_factory.mktemp("vhacd"))
    return config


@pytest.fixture(scope="module")
def tumbler_scene() -> Scene:
    mesh = make_glassware("tumbler", np.random.default_rng(0))
    transforms, _ = stable_poses(mesh, 10)
    upright = next(i for i, T in enumerate(transforms) if resting_side(T) == "upright")
    T = transforms[upright].copy()
    T[:2, 3] += (0.02, -0.01)
    return Scene([SceneObject(1, "tumbler", mesh, T, upright)])


@pytest.fixture(scope="module")
def best_grasp(hand, tumbler_scene):
    store = TopDownLabels(hand.grasps, SPEC.metres_per_px, seed=0)
    planner = LabelPlanner(store, lambda: tumbler_scene, k=3)
    assert isinstance(planner, Planner)
    grasps, scores = planner.plan(gt_heightmap(tumbler_scene, SPEC), SPEC)
    assert grasps and np.all(scores >= hand.grasps.min_quality) and np.all(np.diff(scores) <= 0)
    assert coverage(store, tumbler_scene, hand.grasps.min_quality) == {1: True}
    assert all(g.width <= hand.grasps.gripper.max_width_m for g in grasps)
    return grasps[0]


def test_the_best_label_lifts_the_tumbler(hand, tumbler_scene, best_grasp):
    with World.from_scene(tumbler_scene, hand.sim, hand.grasps.gripper) as world:
        outcome = world.execute_grasp(best_grasp)
    assert outcome.success, outcome


def test_the_same_label_drops_it_when_the_hand_squeezes_less_than_the_labels_assume(hand, tumbler_scene, best_grasp):
    weak = dataclasses.replace(hand.sim, gripper=dataclasses.replace(hand.sim.gripper, finger_force_n=0.2))
    with World.from_scene(tumbler_scene, weak, hand.grasps.gripper) as world:
        outcome = world.execute_grasp(best_grasp)
    assert not outcome.success and outcome.reason == "not_lifted"


def test_an_upside_down_tumbler_has_no_top_down_label(tumbler_scene):
    obj = tumbler_scene.objects[0]
    flipped = np.diag([1.0, -1.0, -1.0, 1.0]) @ obj.T_world_obj
    flipped[2, 3] -= (obj.mesh.vertices @ flipped[:3, :3].T + flipped[:3, 3])[:, 2].min()
    scene = Scene([dataclasses.replace(obj, T_world_obj=flipped)])
    assert resting_side(flipped) == "upside_down"
    config = GraspConfig(n_grasps_per_pose=80)
    store = TopDownLabels(config, SPEC.metres_per_px, seed=0)
    assert coverage(store, scene, config.min_quality) == {1: False}
    assert LabelPlanner(store, lambda: scene).plan(gt_heightmap(scene, SPEC), SPEC)[0] == []


def test_labels_fitted_at_any_height_follow_a_heightmap_that_reads_low(tumbler_scene):
    """On a heightmap reading the tumbler 2 cm low (NeRF depth of clear glass), labels held to their labelled
    height plan nothing; with `fit_tolerance_m=None` they are planned where the fit puts them, 2 cm lower."""
    config = GraspConfig(n_grasps_per_pose=80)
    store = TopDownLabels(config, SPEC.metres_per_px, seed=0)
    truth = gt_heightmap(tumbler_scene, SPEC)
    low = np.clip(truth - 0.02, 0.0, None)
    assert LabelPlanner(store, lambda: tumbler_scene).plan(low, SPEC)[0] == []
    as_labelled = LabelPlanner(store, lambda: tumbler_scene, k=1).plan(truth, SPEC)[0]
    anywhere = LabelPlanner(store, lambda: tumbler_scene, k=1, fit_tolerance_m=None).plan(low, SPEC)[0]
    assert as_labelled and anywhere
    assert anywhere[0].z == pytest.approx(as_labelled[0].z - 0.02, abs=0.0045)


def test_a_label_placed_at_its_own_height_on_a_glass_read_filled_still_lifts_it(hand, tumbler_scene, best_grasp):
    """What a NeRF makes of an upright glass — filled to its rim — does not stop a grasp placed at the label's
    height and width (`place_top_down`, the geometry head's path), and the simulator lifts it."""
    from radnet.hand import fit_top_down, place_top_down

    truth = gt_heightmap(tumbler_scene, SPEC)
    filled = np.where(truth > 0.005, truth.max(), truth).astype(np.float32)  # a solid cylinder up to the rim
    assert (filled > truth + 0.02).sum() > 50  # the tumbler is open: the fill stands over its inside
    u, v = SPEC.world_to_pixel(np.array([best_grasp.x]), np.array([best_grasp.y]))
    g = best_grasp
    placed = place_top_down(filled, SPEC, u, v, [g.theta], [g.z], [g.width], hand.grasps.gripper, hand.grasps.fit)
    assert placed.valid[0] and placed.z[0] == pytest.approx(g.z)
    refitted = fit_top_down(filled, SPEC, u, v, [g.theta], hand.grasps.gripper, hand.grasps.fit)
    assert not refitted.valid[0] or abs(refitted.z[0] - g.z) > 0.004  # the heightmap's own fit loses the label
    with World.from_scene(tumbler_scene, hand.sim, hand.grasps.gripper) as world:
        outcome = world.execute_grasp(placed.grasp(0, 1.0))
    assert outcome.success, outcome
