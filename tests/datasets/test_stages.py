"""A staged fit: heightmaps at the loop's capture stages and after an object is taken away, read back as samples."""

import json

import numpy as np
import pytest
from test_generate import records, tiny_config

import configs
from datasets.generate import generate
from datasets.heightmap import gt_heightmap
from datasets.stages import PASS_AFTER_REMOVAL, PASS_COMPOSED, removed_scene, stage_frames
from evonerf.config import Config
from evonerf.declutter.loop import steps_per_frame
from radnet.heightmap import HeightmapSpec
from train import dataset as train_dataset

STAGED = {
    "dataset": {"n_views": 6, "stage_every": 2, "steps_per_frame": 2, "reset_frames": 4},
    "scene": {"n_objects_min": 2, "n_objects_max": 2},
}


def test_stages_fall_every_n_frames_and_at_the_last():
    assert stage_frames(52, 8) == [8, 16, 24, 32, 40, 48, 52]
    assert stage_frames(48, 8) == [8, 16, 24, 32, 40, 48]
    assert stage_frames(5, 0) == [5]
    assert stage_frames(0, 8) == []


def test_the_datasets_capture_is_the_loops():
    """The cpu preset's staged fit takes the frames, the clock and the checks the decluttering loop takes."""
    config = configs.resolve(Config, "cpu", {})
    assert config.dataset.n_views == config.trajectory.n_views
    assert config.dataset.steps_per_frame == steps_per_frame(config)
    assert config.dataset.stage_every == config.declutter.early_stop_every
    assert PASS_AFTER_REMOVAL == train_dataset.PASS_AFTER_REMOVAL  # the writer's and the reader's format agree


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    root = tmp_path_factory.mktemp("staged")
    generate(root, 2, tiny_config(**STAGED), progress=False)
    return root


def test_a_staged_record_holds_each_stage_and_the_table_after_a_removal(staged):
    for record in records(staged).values():
        meta = json.loads(str(record["meta"]))
        frames = [s["frames"] for s in meta["stages"]]
        assert frames == stage_frames(6, 2) + stage_frames(4, 2)
        passes = record["stages_pass"].tolist()
        assert passes == [PASS_COMPOSED] * 3 + [PASS_AFTER_REMOVAL] * 2
        assert [s["frames_held"] for s in meta["stages"]] == [2, 4, 6, 8, 10]  # the second pass keeps the first's
        assert [s["steps"] for s in meta["stages"]] == [4, 8, 12, 16, 20]
        stack = record["stages_heightmap_nerf"]
        assert stack.shape == (5, 32, 32) and stack.dtype == np.float32
        np.testing.assert_array_equal(record["heightmap_nerf"], stack[2])  # all frames of the first pass
        # the table after the removal: its ground truth lacks the removed object, its labels are the others'
        removed = int(record["removed_object_id"])
        assert removed in {o["object_id"] for o in meta["objects"]}
        assert removed not in set(record["object_ids_after"].tolist())
        kept = [o["object_id"] for o in meta["objects"] if o["object_id"] != removed]
        assert set(record["object_ids_after"].tolist()) <= set(kept)


def test_the_table_after_a_removal_is_the_scene_without_that_object(staged):
    from datasets.library import MeshLibrary

    config = tiny_config(**STAGED)
    spec = HeightmapSpec.from_config(config.heightmap)
    d = config.dataset
    library = MeshLibrary(tuple(config.scene.kinds), d.meshes_per_kind, d.test_meshes_per_kind, d.library_seed)
    for record in records(staged).values():
        scene = library.scene(json.loads(str(record["meta"]))["objects"])
        np.testing.assert_allclose(record["heightmap_gt"], gt_heightmap(scene, spec), atol=1e-6)
        after = gt_heightmap(removed_scene(scene, int(record["removed_object_id"])), spec)
        np.testing.assert_allclose(record["heightmap_gt_after"], after, atol=1e-6)
        assert not np.array_equal(record["heightmap_gt_after"], record["heightmap_gt"])  # something left


def test_each_stage_is_a_sample_with_the_labels_of_the_table_it_shows(staged):
    scenes = train_dataset.read_index(staged)
    samples = train_dataset.read_index(staged, stages=True)
    assert len(samples) == 5 * len(scenes) and {s.stage for s in samples} == set(range(5))
    raw = records(staged)
    for sample in samples:
        data = train_dataset.load_scene(staged, sample, "stages_heightmap_nerf")
        record = raw[sample.id]
        np.testing.assert_array_equal(data.heightmap_m, record["stages_heightmap_nerf"][sample.stage])
        labels = "_after" if record["stages_pass"][sample.stage] == PASS_AFTER_REMOVAL else ""
        np.testing.assert_array_equal(data.grasps, record["grasps" + labels].reshape(-1, 5))
    with pytest.raises(configs.InputError, match="stack of stages"):
        train_dataset.load_scene(staged, scenes[0], "stages_heightmap_nerf")


def test_evaluation_reports_the_top1_grasp_by_capture_stage(staged, tmp_path):
    import radnet
    from radnet import RadNet, RadNetConfig
    from train.fit import evaluate

    net = RadNet(RadNetConfig(location_widths=(2, 2), rotation_widths=(1, 1, 1, 1), patch_px=16))
    checkpoint = radnet.save(net, tmp_path / "net.ckpt")
    overrides = {"train": {"heightmap_key": "stages_heightmap_nerf", "val_split": "train", "n_pictures": 0}}
    result = evaluate(tiny_config(**STAGED, **overrides), checkpoint, staged, tmp_path / "eval")
    stages = [(row["pass"], row["frames"]) for row in result["by_stage"]]
    assert stages == [(0, 2), (0, 4), (0, 6), (1, 2), (1, 4)]
    assert result["scenes"] == 10 and sum(row["samples"] for row in result["by_stage"]) <= 10
    assert all(row["stop_share"] is None or 0 <= row["stop_share"] <= 1 for row in result["by_stage"])


@pytest.mark.parametrize(
    "option, value", [("stage_every", -1), ("steps_per_frame", 0), ("reset_frames", -2), ("n_views", 0)]
)
def test_a_staged_option_no_scene_can_take_is_refused_before_any_scene(tmp_path, option, value):
    config = tiny_config(dataset={**STAGED["dataset"], option: value}, scene=STAGED["scene"])
    with pytest.raises(configs.InputError, match=f"dataset.{option}"):
        generate(tmp_path / "d", 1, config, progress=False)
    assert not (tmp_path / "d").exists()


def test_a_lone_object_is_not_taken_away_for_a_second_pass(tmp_path):
    """The loop plans on no bare table: the round ends with its last object."""
    generate(tmp_path, 1, tiny_config(dataset=STAGED["dataset"], scene={"n_objects_max": 1}), progress=False)
    (record,) = records(tmp_path).values()
    assert record["stages_pass"].tolist() == [PASS_COMPOSED] * 3 and "removed_object_id" not in record


def test_without_stages_a_scene_keeps_one_heightmap_of_all_its_views(tmp_path):
    generate(tmp_path, 1, tiny_config(dataset={"stage_every": 0}), progress=False)
    (record,) = records(tmp_path).values()
    assert record["heightmap_nerf"].shape == (32, 32)
    assert not any(name.startswith("stages_") or name.endswith("_after") for name in record)
    assert json.loads(str(record["meta"]))["stages"] is None
    assert [e.stage for e in train_dataset.read_index(tmp_path, stages=True)] == [None]
