"""The 6-DoF dataset stage and `evonerf train --model sixdof`: labelled candidates in, a scorer that ranks out."""

import json
import shutil

import numpy as np
import pytest

import configs
from configs import InputError
from datasets import format as fmt
from datasets.generate import generate
from evonerf.cli import main
from evonerf.config import Config
from sixdof.network import load
from train.sixdof import validation_metrics

TINY = {
    "seed": 1,
    "scene": {"n_objects_min": 2, "n_objects_max": 2},
    "dataset": {"n_views": 8, "depth_source": "gt", "sixdof": True, "meshes_per_kind": 0},
    "trajectory": {"width_px": 96, "height_px": 54},
    "grasps": {"n_grasps_per_pose": 40, "n_robust_samples": 2},
    "heightmap": {"size_px": 32, "metres_per_px": 0.018},
    "sixdof": {"n_seed_points": 60, "n_context_points": 32, "hidden": [16, 32], "head": 16},
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("sixdof") / "data"
    generate(root, 3, configs.resolve(Config, "cpu", TINY), progress=False)
    return root


def _arrays(root):
    out = {}
    for entry in fmt.latest_index(root).values():
        with np.load(root / entry["file"]) as data:
            out[entry["id"]] = {k: data[k] for k in data.files if k.startswith("sixdof_")}
    return out


def test_the_stage_writes_labelled_candidates_the_same_every_time(dataset, tmp_path):
    arrays = _arrays(dataset)
    assert sum(len(a["sixdof_quality"]) for a in arrays.values()) > 20
    for a in arrays.values():
        n = len(a["sixdof_quality"])
        assert a["sixdof_context"].shape == (n, 32, 6) and a["sixdof_T_world_grasp"].shape == (n, 4, 4)
        assert ((a["sixdof_quality"] >= 0) & (a["sixdof_quality"] <= 1)).all()
        assert (a["sixdof_quality"][a["sixdof_object_ids"] == 0] == 0).all()  # no object, no quality
    again = tmp_path / "again"
    generate(again, 3, configs.resolve(Config, "cpu", TINY), progress=False)
    for key, a in _arrays(again).items():
        for name, value in a.items():
            np.testing.assert_array_equal(value, arrays[key][name], err_msg=f"{key}/{name}")


def test_cli_trains_a_scorer_that_ranks_above_chance(dataset, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--model", "sixdof", "--data", str(dataset), "--out", str(out), "--no-progress"]
    args += ["--train.val-split", "train", "--sixdof.epochs", "16", "--sixdof.batch-size", "32"]
    args += [f"--sixdof.{k.replace('_', '-')}" + "=" + json.dumps(v) for k, v in TINY["sixdof"].items()]
    assert main(args) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    val = metrics["val"]
    # ranked over every candidate: the top-1 of three scenes is too coarse (one scene's pick moves it by 1/3)
    assert val["auc"] > 0.58  # 0.60-0.72 over training seeds 1-4; an untrained scorer sits at 0.5
    assert (out / "reliability.png").is_file()
    net = load(out / "checkpoints" / "sixdof.ckpt")
    assert net.config.hidden == (16, 32)
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["val"]["top1_quality"] == pytest.approx(val["top1_quality"])


def test_validation_metrics_score_each_scenes_top_pick():
    logits = np.array([2.0, -1.0, 0.0, 3.0, -3.0])
    quality = np.array([0.2, 1.0, 0.6, 0.9, 0.0])
    scenes = np.array([0, 0, 0, 1, 1])
    m = validation_metrics(logits, quality, scenes, success=0.5)
    assert m["top1_quality"] == pytest.approx((0.2 + 0.9) / 2)
    assert m["top1_quality_random"] == pytest.approx((0.6 + 0.45) / 2)
    assert m["top1_quality_best"] == pytest.approx((1.0 + 0.9) / 2)
    assert m["top1_success"] == pytest.approx(0.5)
    assert m["auc"] == pytest.approx(4 / 6)  # good (-1, 0, 3) above bad (2, -3) in 4 of the 6 pairs


def test_a_dataset_without_candidates_is_a_clear_error(tmp_path):
    root = tmp_path / "plain"
    generate(
        root, 1, configs.resolve(Config, "cpu", configs.merge(TINY, {"dataset": {"sixdof": False}})), progress=False
    )
    with pytest.raises(InputError, match="--dataset.sixdof true"):
        from train.sixdof import CandidateSet

        CandidateSet([root], "train", augment=False, n_points=32)


def test_several_folders_train_on_their_union_with_each_scene_its_own(dataset):
    from train.sixdof import CandidateSet

    one = CandidateSet([dataset], "train", augment=False, n_points=32)
    two = CandidateSet([dataset, dataset], "train", augment=False, n_points=32)
    assert len(two) == 2 * len(one)
    assert len(np.unique(two.scenes)) == 2 * len(np.unique(one.scenes))  # top-1 is per scene, not per folder


def test_folders_storing_fewer_context_points_train_on_the_common_prefix(dataset, tmp_path):
    from train.sixdof import CandidateSet

    fewer = tmp_path / "fewer"
    shutil.copytree(dataset, fewer)
    for entry in fmt.latest_index(fewer).values():
        with np.load(fewer / entry["file"]) as data:
            arrays = {k: data[k] for k in data.files}
        arrays["sixdof_context"] = arrays["sixdof_context"][:, :24]
        np.savez(fewer / entry["file"], **arrays)
    both = CandidateSet([dataset, fewer], "train", augment=False, n_points=24)
    one = CandidateSet([dataset], "train", augment=False, n_points=32)
    assert both.context.shape[1] == 24
    np.testing.assert_array_equal(both.context[: len(one)], one.context[:, :24])
    with pytest.raises(InputError, match="store 24 context points"):
        CandidateSet([dataset, fewer], "train", augment=False, n_points=32)


def test_radnet_refuses_several_folders(dataset, tmp_path, capsys):
    assert main(["train", "--data", str(dataset), str(dataset), "--out", str(tmp_path / "r"), "--no-progress"]) != 0
    assert "one dataset folder" in capsys.readouterr().err
    assert not (tmp_path / "r" / "config.yaml").exists()  # refused before the run starts
