"""6-DoF labels on the true meshes, and their agreement with the simulator: what they call good lifts."""

import numpy as np
import pytest
import trimesh

from datasets.grasps import GraspConfig
from datasets.scene import Scene, SceneObject
from evonerf.sim import SimConfig, World
from sixdof.candidates import Candidates, sample_candidates
from sixdof.config import SixDofConfig
from sixdof.labels import label_candidates
from tests.sixdof.test_candidates import POST, box_scene, cloud_of


@pytest.fixture(scope="module")
def labelled():
    scene = box_scene(POST)
    found = sample_candidates(cloud_of(scene), GraspConfig().gripper, SixDofConfig(), np.random.default_rng(0))
    quality, object_ids = label_candidates(scene, found, GraspConfig(), np.random.default_rng(1))
    return scene, found, quality, object_ids


def _moved(found: Candidates, i: int, shift_world) -> Candidates:
    moved = found[[i]]
    moved.T_world_grasp = moved.T_world_grasp.copy()
    moved.T_world_grasp[0, :3, 3] += shift_world
    return moved


def test_candidates_across_a_post_mostly_hold(labelled):
    _, found, quality, object_ids = labelled
    assert np.mean(quality >= 0.5) > 0.6
    assert set(object_ids[quality > 0].tolist()) == {1}


def test_a_grasp_off_the_post_or_into_an_obstacle_scores_zero(labelled):
    scene, found, quality, _ = labelled
    best = int(np.argmax(quality))
    beside = _moved(found, best, (0.1, 0.0, 0.0))
    assert label_candidates(scene, beside, GraspConfig(), np.random.default_rng(0))[0][0] == 0.0
    # a second post standing where the open hand's palm comes down
    T = found.T_world_grasp[best]
    palm_xy = (T[:3, 3] - 0.05 * T[:3, 2])[:2]
    post = trimesh.creation.box(extents=(0.02, 0.02, 0.3)).apply_translation((*palm_xy, 0.15))
    crowded = Scene([*scene.objects, SceneObject(2, "tumbler", post, np.eye(4))])
    assert label_candidates(crowded, found[[best]], GraspConfig(), np.random.default_rng(0))[0][0] == 0.0


def test_labels_agree_with_the_simulator(labelled, tmp_path):
    """The label the planners trust must lift in pybullet; the same grasp 6 cm off the post must close on air."""
    scene, found, quality, _ = labelled
    sim = SimConfig(cache_dir=str(tmp_path))
    best = np.argsort(-quality)[:3]
    assert quality[best].min() >= 0.9
    for i in best:
        with World.from_scene(scene, sim, GraspConfig().gripper) as world:
            assert world.execute_grasp(found.T_world_grasp[i], width_m=found.widths[i]).success
    off = _moved(found, int(best[0]), (0.0, 0.06, 0.0))
    with World.from_scene(scene, sim, GraspConfig().gripper) as world:
        outcome = world.execute_grasp(off.T_world_grasp[0], width_m=off.widths[0])
    assert not outcome.success
