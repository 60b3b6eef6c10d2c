"""The mesh library and its label cache: meshes split by mesh, labels read back bit for bit, never across configs."""

import dataclasses

import numpy as np
import pytest

import datasets.library
from configs import InputError
from datasets.grasps import GraspConfig
from datasets.library import MeshLibrary, TopDownLabels
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject, stable_poses

PITCH_M = 0.0045


def test_the_library_is_fixed_by_its_seed_and_holds_out_whole_meshes():
    a = MeshLibrary(("tumbler", "wineglass"), 5, 2, seed=4)
    b = MeshLibrary(("tumbler", "wineglass"), 5, 2, seed=4)
    other = MeshLibrary(("tumbler", "wineglass"), 5, 2, seed=5)
    for kind in ("tumbler", "wineglass"):
        for m, n, o in zip(a.meshes[kind], b.meshes[kind], other.meshes[kind]):
            assert np.array_equal(m.vertices, n.vertices) and not np.array_equal(m.vertices, o.vertices)
        train, test = a.split("train")[kind], a.split("test")[kind]
        assert len(test) == 2 and len(train) == 3
        names = lambda meshes: {m.metadata["library_mesh"] for m in meshes}  # noqa: E731
        assert not names(train) & names(test) and names(test) == {f"{kind}/00", f"{kind}/01"}
    with pytest.raises(InputError, match="test meshes"):
        MeshLibrary(("tumbler",), 2, 2)
    with pytest.raises(InputError, match="unknown kind"):
        MeshLibrary(("teapot",), 4, 1)


@pytest.fixture(scope="module")
def tumbler() -> SceneObject:
    mesh = make_glassware("tumbler", np.random.default_rng(3))
    transforms, _ = stable_poses(mesh, 10)
    upright = int(np.argmax(transforms[:, 2, 2]))
    return SceneObject(1, "tumbler", mesh, transforms[upright], upright)


def _labels_made(monkeypatch) -> list:
    """Record every call to the labeller, so a test can tell a cache hit from a fresh labelling."""
    calls = []
    label_object = datasets.library.label_object

    def spy(*args, **kwargs):
        calls.append(1)
        return label_object(*args, **kwargs)

    monkeypatch.setattr(datasets.library, "label_object", spy)
    return calls


def test_cached_labels_are_read_back_bit_for_bit_and_only_by_the_same_config(tumbler, tmp_path, monkeypatch):
    config = GraspConfig(n_grasps_per_pose=60, n_robust_samples=3)
    calls = _labels_made(monkeypatch)
    fresh = TopDownLabels(config, PITCH_M, seed=1, cache_dir=tmp_path).labels(tumbler)
    assert len(calls) == 1 and len(fresh) > 0 and list(tmp_path.rglob("*.npz"))

    again = TopDownLabels(config, PITCH_M, seed=1, cache_dir=tmp_path).labels(tumbler)
    assert len(calls) == 1  # read from disk, not relabelled
    (a,), (b,) = fresh.poses, again.poses
    assert a.pose_index == b.pose_index and np.array_equal(a.T_table_obj, b.T_table_obj)
    assert np.array_equal(a.quality, b.quality) and a.quality.dtype == np.float64
    for field in ("centers", "axes", "approaches", "widths"):
        assert np.array_equal(getattr(a.grasps, field), getattr(b.grasps, field))

    narrow = dataclasses.replace(config, gripper=dataclasses.replace(config.gripper, max_width_m=0.04))
    for other in (
        TopDownLabels(narrow, PITCH_M, seed=1, cache_dir=tmp_path),
        TopDownLabels(config, PITCH_M * 2, seed=1, cache_dir=tmp_path),
        TopDownLabels(config, PITCH_M, seed=2, cache_dir=tmp_path),
    ):
        other.labels(tumbler)
    assert len(calls) == 4  # another gripper, grid or seed labels afresh


def test_an_object_off_its_stable_poses_has_no_labels(tumbler, tmp_path):
    tipped = dataclasses.replace(tumbler, T_world_obj=tumbler.T_world_obj.copy())
    angle = 0.4  # 23°: on no stable pose of a tumbler
    rotation = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    tipped.T_world_obj[:3, :3] = rotation @ tipped.T_world_obj[:3, :3]
    store = TopDownLabels(GraspConfig(n_grasps_per_pose=20), PITCH_M, cache_dir=tmp_path)
    assert len(store.labels(tipped).poses) == 0
    assert len(store.scene_grasps(Scene([tipped]))) == 0
