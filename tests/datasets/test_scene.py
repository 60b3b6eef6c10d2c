import numpy as np
import pytest

from datasets.objects import make_glassware
from datasets.scene import SceneConfig, compose_scene, fcl_object, in_collision, stable_poses


@pytest.mark.parametrize("seed", range(4))
def test_objects_rest_on_the_table_without_overlap(seed):
    config = SceneConfig()
    scene = compose_scene(config, np.random.default_rng(seed), n_objects=4)
    assert len(scene.objects) == 4
    meshes = scene.world_meshes()
    for mesh in meshes:
        assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)
        centre = mesh.bounds.mean(0)
        assert np.all(np.abs(centre[:2]) <= config.placement_range_m + 1e-9)
    objects = [fcl_object(m) for m in meshes]
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            assert not in_collision(objects[i], objects[j])


def test_overlap_check_detects_overlap():
    mesh = make_glassware("tumbler", np.random.default_rng(0))
    T = np.eye(4)
    T[0, 3] = 0.01
    assert in_collision(fcl_object(mesh), fcl_object(mesh, T))
    T[0, 3] = 0.2
    assert not in_collision(fcl_object(mesh), fcl_object(mesh, T))


def test_stable_poses_upright_glass_is_most_probable():
    mesh = make_glassware("tumbler", np.random.default_rng(0))
    poses, probs = stable_poses(mesh, 10)
    assert len(poses) <= 10 and probs.sum() == pytest.approx(1.0)
    assert np.all(np.diff(probs) <= 1e-12)
    for T in poses:
        rested = mesh.copy().apply_transform(T)
        assert rested.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
    # The heavy flat base makes standing up (or upside down) the most probable rest: axis vertical.
    assert abs(poses[0][2, 2]) == pytest.approx(1.0, abs=1e-6)


def test_same_seed_same_scene():
    a = compose_scene(SceneConfig(), np.random.default_rng(3))
    b = compose_scene(SceneConfig(), np.random.default_rng(3))
    assert [o.kind for o in a.objects] == [o.kind for o in b.objects]
    for oa, ob in zip(a.objects, b.objects):
        assert np.array_equal(oa.T_world_obj, ob.T_world_obj)
        assert np.array_equal(oa.mesh.vertices, ob.mesh.vertices)


def test_crowded_scene_is_a_clear_error():
    config = SceneConfig(placement_range_m=0.01, max_placement_tries=5)
    with pytest.raises(ValueError, match="could not place object"):
        compose_scene(config, np.random.default_rng(0), n_objects=3)
