import json

import numpy as np
import pytest

import configs
from configs import InputError
from datasets import format as fmt
from datasets.generate import generate, scene_split
from evonerf.config import Config

TINY = {
    "seed": 3,
    "scene": {"n_objects_min": 1, "n_objects_max": 2},
    "dataset": {"n_views": 4, "nerf_steps": 8, "steps_per_frame": 2, "reset_frames": 2},
    "trajectory": {"width_px": 32, "height_px": 18},
    "render": {"spp": 1, "texture_px": 32},
    "grasps": {"n_grasps_per_pose": 40, "n_robust_samples": 2},
    "heightmap": {"size_px": 32, "metres_per_px": 0.018},
}


def tiny_config(**sections) -> Config:
    return configs.resolve(Config, "cpu", configs.merge(TINY, sections))


def records(root):
    out = {}
    for entry in fmt.latest_index(root).values():
        assert entry["status"] == "ok", entry
        with np.load(root / entry["file"]) as data:
            out[entry["id"]] = {k: data[k] for k in data.files}
    return out


def assert_same_records(a, b):
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].keys() == b[key].keys()
        for name in a[key]:
            np.testing.assert_array_equal(a[key][name], b[key][name], err_msg=f"{key}/{name}")


@pytest.fixture(scope="module")
def two_scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    stats = generate(root / "a", 2, tiny_config(), progress=False)
    return root, stats


def test_records_hold_the_format(two_scenes):
    root, stats = two_scenes
    assert stats["counts"] == {"ok": 2, "failed": 0}
    assert set(stats["seconds_per_stage"]) == {"compose", "labels", "render", "nerf", "write"}
    for record in records(root / "a").values():
        assert record["heightmap_nerf"].shape == record["heightmap_gt"].shape == (32, 32)
        assert record["heightmap_nerf"].dtype == np.float32
        assert record["grasps"].shape[1] == 5 and record["quality"].shape == record["grasps"].shape[:1]
        assert np.all((record["quality"] >= 0) & (record["quality"] <= 1))
        assert np.all((record["grasps"][:, 2] >= 0) & (record["grasps"][:, 2] < np.pi))
        meta = json.loads(str(record["meta"]))
        assert meta["metres_per_px"] == 0.018 and 1 <= len(meta["objects"]) <= 2
        assert record["heightmap_gt"].max() > 0.01  # an object stands in view


def test_same_seed_same_records(two_scenes, tmp_path):
    root, _ = two_scenes
    generate(tmp_path / "b", 2, tiny_config(), progress=False)
    assert_same_records(records(root / "a"), records(tmp_path / "b"))


def test_killed_run_resumes_without_duplicates(two_scenes, tmp_path):
    root, _ = two_scenes
    out = tmp_path / "killed"

    def kill_after_first(entry):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate(out, 2, tiny_config(), progress=False, on_entry=kill_after_first)
    # Leave the debris a killed writer leaves: a torn index line and a half-written temporary file.
    with open(out / fmt.INDEX, "a") as f:
        f.write('{"id": "000001", "sta')
    (out / "scenes" / ".000001.npz.tmp").write_bytes(b"PK\x03")
    assert len(fmt.latest_index(out)) == 1
    generate(out, 2, tiny_config(), progress=False)
    lines = (out / fmt.INDEX).read_text().splitlines()
    assert sorted(json.loads(line)["id"] for line in lines) == ["000000", "000001"]
    assert_same_records(records(root / "a"), records(out))


def test_failed_scene_is_recorded_and_retried_on_request(tmp_path):
    config = tiny_config(scene={"n_objects_min": 9, "n_objects_max": 9, "placement_range_m": 0.02})
    stats = generate(tmp_path, 1, config, progress=False)
    assert stats["counts"] == {"ok": 0, "failed": 1}
    entry = fmt.latest_index(tmp_path)["000000"]
    assert entry["status"] == "failed" and "could not place object" in entry["error"]
    assert generate(tmp_path, 1, config, progress=False)["counts"]["failed"] == 1  # not retried by default


def test_resume_with_another_config_is_refused(two_scenes):
    root, _ = two_scenes
    with pytest.raises(InputError, match="another config"):
        generate(root / "a", 2, tiny_config(render={"spp": 4}), progress=False)


def test_ground_truth_only(tmp_path):
    stats = generate(tmp_path, 2, tiny_config(dataset={"depth_source": "gt"}), progress=False)
    assert "nerf" not in stats["seconds_per_stage"]
    for record in records(tmp_path).values():
        assert "heightmap_nerf" not in record and "heightmap_gt" in record


def test_split_is_fixed_by_seed_and_index():
    splits = [scene_split(0, i, 0.25) for i in range(400)]
    assert splits == [scene_split(0, i, 0.25) for i in range(400)]
    assert 0.18 < splits.count("test") / 400 < 0.32


def test_ray_backend_matches_local(two_scenes, tmp_path):
    ray = pytest.importorskip("ray")
    root, _ = two_scenes
    try:
        generate(tmp_path, 2, tiny_config(), backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert_same_records(records(root / "a"), records(tmp_path))


def test_test_scenes_place_only_held_out_meshes_and_a_warm_label_cache_changes_nothing(tmp_path):
    cache = tmp_path / "labels"
    library = {"test_fraction": 0.5, "meshes_per_kind": 3, "test_meshes_per_kind": 1, "label_cache": str(cache)}
    config = tiny_config(dataset={"depth_source": "gt", **library})
    generate(tmp_path / "cold", 6, config, progress=False)
    cached = sorted(cache.rglob("*.npz"))
    assert cached
    generate(tmp_path / "warm", 6, config, progress=False)
    assert sorted(cache.rglob("*.npz")) == cached  # the second dataset labelled nothing
    cold = records(tmp_path / "cold")
    assert_same_records(cold, records(tmp_path / "warm"))
    splits = {e["id"]: e["split"] for e in fmt.latest_index(tmp_path / "cold").values()}
    assert set(splits.values()) == {"train", "test"}
    for scene_id, record in cold.items():
        for obj in json.loads(str(record["meta"]))["objects"]:
            held_out = obj["mesh"] == f"{obj['kind']}/00"
            assert held_out == (splits[scene_id] == "test"), (scene_id, obj["mesh"])
