"""Training on the fixture dataset learns; the dataset reader, label transforms and CLI commands."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from radnet_fixture import write_fixture_dataset

import configs
from configs import InputError
from evonerf.cli import main
from evonerf.config import Config
from train import augment, targets
from train.dataset import load_scene, read_index

TINY = {
    "radnet": {"location_widths": [2, 4, 8], "rotation_widths": [1, 2, 2, 2], "patch_px": 16},
    "train": {"epochs": 8, "location_batch_size": 8, "rotation_batch_size": 256, "lr": 5e-3, "n_pictures": 2},
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_fixture_dataset(tmp_path_factory.mktemp("data"), n_train=32, n_val=16, seed=0)


def test_training_beats_random_pixels(dataset, tmp_path):
    from train.fit import fit

    config = configs.from_dict(Config, TINY)
    result = fit(config, dataset, tmp_path, preset="test", progress=False)
    val = result["val"]
    assert val["top1_location_quality"] > 0.8  # the location net finds graspable pixels
    assert val["top1_quality"] > val["top1_quality_random"] + 0.15
    assert val["top1_quality"] <= val["top1_quality_ceiling"] + 1e-6  # no pick beats the scene's best label
    assert (tmp_path / "checkpoints" / "best.ckpt").is_file()
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert last["epoch"] == TINY["train"]["epochs"] - 1  # the last epoch's weights, whether or not it was the best
    assert json.loads((tmp_path / "metrics.json").read_text())["val"]["top1_quality"] == val["top1_quality"]
    assert len(list(tmp_path.glob("val_*.png"))) == 2 and (tmp_path / "reliability.png").is_file()
    import radnet

    calibrated = radnet.load(tmp_path / "checkpoints" / "radnet.ckpt")
    scale, bias = result["calibration"]["scale"], result["calibration"]["bias"]
    assert calibrated.calibration == (scale, bias) != (1.0, 0.0) and scale >= 0
    assert 0 < val["rotation_bins_chosen"] <= 8 and 0 <= val["ece"] <= 1
    # the geometry head learns the labels' pad heights and widths: well under the best constant's error
    scenes = [load_scene(dataset, e) for e in read_index(dataset, "test")]
    good = np.concatenate([s.grasps[s.quality >= 0.5][:, 3:5] for s in scenes])
    constant = np.abs(good - np.median(good, axis=0)).mean()
    assert val["geometry_error_m"] < 0.5 * constant
    # rerun with more epochs: it goes on from last.ckpt instead of starting again
    longer = configs.from_dict(Config, configs.merge(TINY, {"train": {"epochs": TINY["train"]["epochs"] + 1}}))
    again = fit(longer, dataset, tmp_path, preset="test", progress=False)
    last = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert last["epoch"] == TINY["train"]["epochs"] and again["epochs"] == TINY["train"]["epochs"] + 1
    other = configs.from_dict(Config, configs.merge(TINY, {"radnet": {"patch_px": 24}}))
    with pytest.raises(InputError, match="another Rad-Net architecture"):
        fit(other, dataset, tmp_path, preset="test", progress=False)
    assert list((tmp_path / "logs" / "csv").rglob("metrics.csv"))
    assert list((tmp_path / "logs" / "tensorboard").rglob("events.*"))


def test_cli_train_then_predict(dataset, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative --out (it once failed at the end, on best.relative_to(out))
    run = tmp_path / "run"
    argv = ["train", "--data", str(dataset), "--out", "run", "--no-progress", "--train.epochs", "1"]
    argv += [
        "--radnet.location-widths",
        "[2, 2]",
        "--radnet.rotation-widths",
        "[1, 1, 1, 1]",
        "--radnet.patch-px",
        "16",
    ]
    assert main(argv) == 0
    saved = configs.load_preset(run / "config.yaml")
    assert saved["train"]["epochs"] == 1 and saved["train"]["lr_decay"] == 0.994  # radnet.yaml applied
    fitted = json.loads((run / "metrics.json").read_text())
    best = run / fitted["best_checkpoint"]
    assert main(["train", "--data", str(dataset), "--out", str(tmp_path / "eval"), "--evaluate", str(best)]) == 0
    scored = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert scored["scenes"] == fitted["val_scenes"]
    assert scored["val"]["top1_quality"] == pytest.approx(fitted["val"]["top1_quality"], abs=1e-6)
    assert {"reliability.png", "early_stop.png"} <= set(scored["pictures"])
    assert all((tmp_path / "eval" / name).is_file() for name in scored["pictures"])
    curve = scored["early_stop_curve"]
    assert curve["coverage"][0] == 1.0 and all(a >= b for a, b in zip(curve["coverage"], curve["coverage"][1:]))
    heightmap = np.load(dataset / "scenes" / "000040.npz")["heightmap_nerf"]
    np.save(tmp_path / "h.npy", heightmap)
    out = tmp_path / "pred"
    argv = ["predict", "--checkpoint", str(run / "checkpoints" / "last.ckpt"), "--heightmap", str(tmp_path / "h.npy")]
    assert main([*argv, "--out", str(out), "--heightmap.metres-per-px", "0.006", "-k", "3"]) == 0
    grasps = json.loads((out / "grasps.json").read_text())
    assert 1 <= len(grasps) <= 3 and all(0 <= g["confidence"] <= 1 for g in grasps)
    assert (out / "predict.png").is_file()
    np.save(tmp_path / "bad.npy", np.zeros((10, 12), dtype=np.float32))
    assert (
        main(
            [
                "predict",
                "--checkpoint",
                str(run / "checkpoints" / "last.ckpt"),
                "--heightmap",
                str(tmp_path / "bad.npy"),
                "--out",
                str(out),
            ]
        )
        == 2
    )
    (tmp_path / "corrupt.ckpt").write_bytes(b"junk")
    assert main([*argv[:2], str(tmp_path / "corrupt.ckpt"), *argv[3:], "--out", str(out)]) == 2
    assert "cannot be read" in capsys.readouterr().err


def test_empty_and_broken_datasets_are_clear_errors(tmp_path, dataset):
    with pytest.raises(InputError, match="has no dataset.yaml"):
        read_index(tmp_path)
    (tmp_path / "dataset.yaml").write_text("version: 1\n")
    (tmp_path / "index.jsonl").write_text("")
    with pytest.raises(InputError, match="no complete scenes"):
        read_index(tmp_path)
    (tmp_path / "index.jsonl").write_text('{"id": "1", "status": "failed"}\n{"id": "2", "split": "tr')
    with pytest.raises(InputError, match="no complete scenes"):
        read_index(tmp_path)  # a failed scene and a torn last line
    with pytest.raises(InputError, match="split 'nope'"):
        read_index(dataset, "nope")


def test_errors_name_the_option_that_fixes_them(tmp_path, capsys):
    only_train = write_fixture_dataset(tmp_path / "data", n_train=4, n_val=0, seed=1)
    argv = ["train", "--data", str(only_train), "--out", str(tmp_path / "run"), "--no-progress"]
    assert main(argv) == 2
    assert "split 'test' (validate on its train split with --train.val-split train" in capsys.readouterr().err
    assert main([*argv, "--train.val-split", "train", "--train.heightmap-key", "heightmap_rgbd"]) == 2
    err = capsys.readouterr().err
    assert (
        "has no array 'heightmap_rgbd' (it has heightmap_gt, heightmap_nerf: choose one with --train.heightmap-key)"
        in err
    )
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError) as error:
        import radnet

        radnet.load(corrupt)
    assert "cannot be read" in str(error.value) and "weights_only" not in str(error.value)


def test_affine_moves_labels_with_the_image():
    h = np.zeros((32, 32), dtype=np.float32)
    h[10, 20] = 1.0
    grasps = np.array([[20, 10, 0.3, 0.05, 0.04]], dtype=np.float32)
    M = 0.9 * np.array([[1.0, math.tan(math.radians(5))], [0.0, 1.0]])
    t = np.array([2.0, -3.0])
    warped = augment.warp_heightmap(h, M, t, order=1)
    moved, inside = augment.warp_grasps(grasps, M, t, h.shape)
    v, u = np.unravel_index(np.argmax(warped), warped.shape)
    assert inside[0] and abs(moved[0, 0] - u) <= 0.5 and abs(moved[0, 1] - v) <= 0.5
    d = M @ np.array([math.cos(0.3), -math.sin(0.3)])  # the closing direction in pixel axes
    assert moved[0, 2] == pytest.approx(math.atan2(-d[1], d[0]) % math.pi, abs=1e-5)
    # pure scale keeps angles
    same, _ = augment.warp_grasps(grasps, 0.8 * np.eye(2), np.zeros(2), h.shape)
    assert same[0, 2] == pytest.approx(0.3, abs=1e-6) and same[0, 4] == pytest.approx(0.032, abs=1e-6)


def test_targets_take_the_best_label():
    grasps = np.array([[3, 4, 0.0, 0, 0], [3, 4, math.pi / 2, 0, 0], [3, 4, 0.01, 0, 0]], dtype=np.float32)
    quality = np.array([0.2, 0.9, 0.6], dtype=np.float32)
    loc = targets.location_target(grasps, quality, (8, 8))
    assert loc[4, 3] == pytest.approx(0.9) and (loc < 0).sum() == 63
    pixels, rot = targets.rotation_targets(grasps, quality, (8, 8), 8)
    assert pixels.tolist() == [[4, 3]]
    assert rot[0].tolist() == pytest.approx([0.6, -1, -1, -1, 0.9, -1, -1, -1])
    table = targets.match_map(grasps, quality, (8, 8), 8, radius_px=1)
    assert table[4, 4, 4] == pytest.approx(0.9) and table[6, 3, 4] == 0.0


def test_a_run_can_start_from_a_checkpoints_weights(tmp_path):
    """`train.init_checkpoint`: at lr 0 the run's parameters are the checkpoint's, not its own seed's (batch-norm
    statistics move with the data at any rate); another architecture is refused."""
    import radnet
    from radnet.model import RadNetConfig, save
    from train.fit import fit

    dataset = write_fixture_dataset(tmp_path / "data", n_train=4, n_val=2, seed=2)
    torch.manual_seed(5)
    start = save(radnet.RadNet(configs.from_dict(RadNetConfig, TINY["radnet"])), tmp_path / "start.ckpt")
    frozen = configs.merge(TINY, {"train": {"epochs": 1, "lr": 0.0, "n_pictures": 0}})

    def run(out, init):
        config = configs.from_dict(Config, configs.merge(frozen, {"train": {"init_checkpoint": init}}))
        fit(config, dataset, tmp_path / out, preset="test", progress=False)
        return dict(radnet.load(tmp_path / out / "checkpoints" / "last.ckpt").named_parameters())

    expected = dict(radnet.load(start).named_parameters())
    started, fresh = run("started", str(start)), run("fresh", "")
    assert all(torch.equal(started[k], expected[k]) for k in expected)
    assert not all(torch.equal(fresh[k], expected[k]) for k in expected)
    other = configs.merge(frozen, {"radnet": {"patch_px": 24}, "train": {"init_checkpoint": str(start)}})
    with pytest.raises(InputError, match="another architecture"):
        fit(configs.from_dict(Config, other), dataset, tmp_path / "other", preset="test", progress=False)


def test_validation_can_read_another_folder_and_heightmap(dataset, tmp_path):
    """Train on one dataset's heightmap_gt, validate on another dataset's heightmap_nerf (its test split)."""
    from train.data import RadNetDataModule

    other = write_fixture_dataset(tmp_path / "other", n_train=2, n_val=3, seed=1)
    overrides = {
        "train": {"heightmap_key": "heightmap_gt", "val_data": str(other), "val_heightmap_key": "heightmap_nerf"}
    }
    config = configs.resolve(Config, "cpu", configs.merge(TINY, overrides))
    data = RadNetDataModule(dataset, config.train, bins=8, multiple_px=8, seed=0)
    assert (len(data.train_set), len(data.val_set)) == (32, 3)
    with np.load(other / data.val_set.entries[0].file) as arrays:
        np.testing.assert_array_equal(data.val_set.scene(0).heightmap_m, arrays["heightmap_nerf"])
    with np.load(dataset / data.train_set.entries[0].file) as arrays:
        np.testing.assert_array_equal(data.train_set.scene(0).heightmap_m, arrays["heightmap_gt"])


def test_platt_scaling_recovers_a_known_calibration_and_lowers_the_error():
    from train.calibration import expected_calibration_error, fit_platt

    rng = np.random.default_rng(0)
    logits = rng.normal(0.0, 2.0, 4000)
    success = rng.random(4000) < 1 / (1 + np.exp(-(0.5 * logits - 1.0)))  # an overconfident net
    scale, bias = fit_platt(logits, success)
    assert scale == pytest.approx(0.5, abs=0.08) and bias == pytest.approx(-1.0, abs=0.15)
    raw = 1 / (1 + np.exp(-logits))
    calibrated = 1 / (1 + np.exp(-(scale * logits + bias)))
    assert expected_calibration_error(calibrated, success) < 0.03 < expected_calibration_error(raw, success)
    # logits that rank failures above successes carry no signal: one constant confidence, the success rate
    scale, bias = fit_platt(-np.abs(logits) * np.where(success, 1, -1), success)
    assert scale == 0.0 and 1 / (1 + np.exp(-bias)) == pytest.approx(success.mean(), abs=0.01)


def test_platt_scaling_stays_finite_on_saturated_logits_that_separate_the_scenes():
    from train.calibration import fit_platt

    rng = np.random.default_rng(3)
    logits = np.concatenate([rng.uniform(5, 40, 20), rng.uniform(-40, -5, 20)])  # a net sure of every scene
    success = np.arange(40) < 20
    scale, bias = fit_platt(logits, success)
    assert 0.0 < scale < 1.0 and abs(bias) < 1.0
    # at the smoothed likelihood's optimum its gradient vanishes: Σ (p − t) = Σ z (p − t) = 0
    p = 1 / (1 + np.exp(-(scale * logits + bias)))
    target = np.where(success, 21 / 22, 1 / 22)
    np.testing.assert_allclose([np.sum(p - target), np.sum(logits * (p - target))], 0.0, atol=1e-6)


def test_nerf_artifacts_haze_the_table_hole_objects_and_lose_thin_rims():
    h = np.zeros((64, 64), dtype=np.float32)
    h[10:30, 10:30] = 0.08  # a solid block
    v, u = np.mgrid[:64, :64]
    ring = np.abs(np.hypot(u - 45, v - 45) - 8) < 0.5  # a 1 px glass rim
    h[ring] = 0.1
    h[(np.hypot(u - 45, v - 45) < 7.5)] = 0.004  # the glass's bottom inside the rim
    out = augment.nerf_artifacts(h, np.random.default_rng(1), fog_max_m=0.03, hole_fraction=0.3, rim_loss_prob=1.0)
    seen = np.isfinite(out)
    assert np.all(out[seen & ~ring] >= h[seen & ~ring] - 1e-6)  # haze only adds, away from rims
    assert np.nanmax(out[h == 0]) <= 0.03 + 1e-6  # the haze stays below fog_max_m
    assert np.nanmax(out[ring]) < 0.05  # the thin rim is lost
    assert np.nanmin(out[12:28, 12:28]) >= 0.08 - 1e-6  # the block's inside keeps its height where seen
    holes = ~seen
    assert holes.any() and not holes[h == 0].any()  # holes only where an object was
    again = augment.nerf_artifacts(h, np.random.default_rng(1), fog_max_m=0.03, hole_fraction=0.3, rim_loss_prob=1.0)
    assert np.array_equal(np.isnan(out), np.isnan(again)) and np.array_equal(out[seen], again[seen])


@pytest.mark.parametrize(
    ("amx", "avx512_bf16", "expected"),
    [(True, False, "bf16-mixed"), (False, True, "bf16-mixed"), (False, False, "32-true")],
)
def test_auto_precision_takes_bfloat16_only_where_the_cpu_computes_it(monkeypatch, amx, avx512_bf16, expected):
    from train.fit import precision

    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    assert precision(configs.from_dict(Config, {"train": {"precision": "auto"}})) == expected
    assert precision(configs.from_dict(Config, {"train": {"precision": "bf16-mixed"}})) == "bf16-mixed"  # as asked
    assert configs.resolve(Config, "cpu").train.precision == "auto"
