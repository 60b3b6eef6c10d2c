import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from evonerf.cli import main


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "scene" in out


def test_option_help_comes_from_config_docstrings(capsys):
    with pytest.raises(SystemExit):
        main(["scene", "render", "--help-all"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--trajectory.n-views" in out
    assert "52 recorded on the real robot, Evo-NeRF B" in out


def test_help_shows_what_the_preset_runs_and_help_all_the_rest(capsys, tmp_path):
    with pytest.raises(SystemExit):
        main(["nerf", "fit", "--help"])
    short = capsys.readouterr().out
    flat = " ".join(short.split())
    assert "--nerf.rays-per-batch" in flat and "[cpu: 1024]" in flat  # the cpu preset's value, not the dataclass's
    assert "--nerf.adam-eps" not in flat and "more options take the papers' defaults" in flat
    assert len(short.splitlines()) < 120
    with pytest.raises(SystemExit):
        main(["nerf", "fit", "--preset", "paper", "--help-all"])
    flat = " ".join(capsys.readouterr().out.split())
    assert "--nerf.adam-eps" in flat and "[paper: 4096]" in flat
    argv = ["nerf", "fit", str(tmp_path / "x"), "--out", str(tmp_path / "y"), "--nerf.adam-eps", "0.5"]
    assert main(argv) == 2  # a hidden option is still an option: the error is the missing folder
    assert "adam" not in capsys.readouterr().err


@pytest.mark.parametrize("command", [["declutter"], ["predict"], ["train"]])
def test_commands_that_fit_grasps_take_the_hand_on_the_command_line(capsys, command):
    """They execute through `grasps.gripper` and `grasps.fit`, so those options must be theirs too."""
    with pytest.raises(SystemExit):
        main([*command, "--help-all"])
    out = capsys.readouterr().out
    assert "--grasps.gripper.max-width-m" in out and "--grasps.fit.clearance-m" in out


def test_scene_render_smoke(tmp_path):
    out = tmp_path / "scene"
    code = main(
        [
            "scene",
            "render",
            "--objects",
            "2",
            "--seed",
            "0",
            "--views",
            "3",
            "--out",
            str(out),
            "--no-progress",
            "--trajectory.width-px",
            "48",
            "--trajectory.height-px",
            "27",
            "--render.spp",
            "4",
            "--render.texture-px",
            "64",
        ]
    )
    assert code == 0
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["trajectory"]["width_px"] == 48 and saved["trajectory"]["n_views"] == 3
    assert len(json.loads((out / "transforms.json").read_text())["frames"]) == 3
    assert len(json.loads((out / "scene.json").read_text())["objects"]) == 2
    assert np.load(out / "depth" / "0000.npy").shape == (27, 48)
    assert (out / "contact_sheet.png").stat().st_size > 0


def test_bad_config_is_one_clear_message(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("render:\n  sppp: 3\n")
    result = subprocess.run(
        [sys.executable, "-m", "evonerf", "scene", "render", "--out", str(tmp_path / "o"), "--config", str(bad)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "unknown config key 'render.sppp'; did you mean 'render.spp'?" in result.stderr
    assert "Traceback" not in result.stderr
    wrong_type = subprocess.run(
        [sys.executable, "-m", "evonerf", "scene", "render", "--out", str(tmp_path / "o"), "--render.spp", "many"],
        capture_output=True,
        text=True,
    )
    assert wrong_type.returncode != 0 and "Traceback" not in wrong_type.stderr


def test_version_and_did_you_mean_on_the_command_line(capsys):
    from evonerf import __version__

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"evonerf {__version__}"
    with pytest.raises(SystemExit) as exit_:
        main(["scene", "render", "--out", "x", "--render.sppp", "3"])
    assert exit_.value.code == 2
    assert "unrecognized arguments: --render.sppp 3; did you mean --render.spp?" in capsys.readouterr().err


@pytest.mark.parametrize(
    "failure, code, message",
    [
        (KeyboardInterrupt(), 130, "interrupted; what was finished is kept — rerun the same command to resume"),
        (RuntimeError("a bug"), 1, "internal error (RuntimeError: a bug); the traceback is in"),
    ],
)
def test_every_failure_is_one_sentence_and_an_exit_code(tmp_path, capsys, monkeypatch, failure, code, message):
    import evonerf.cli.scene

    def fail(args, config):
        raise failure

    monkeypatch.setattr(evonerf.cli.scene, "run", fail)
    assert main(["scene", "render", "--out", str(tmp_path / "run")]) == code
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    log = (tmp_path / "run" / "evonerf.log").read_text()
    if code == 1:  # the traceback is kept where the message says
        assert str(tmp_path / "run" / "evonerf.log") in err and "Traceback" in log and "a bug" in log


def test_dataset_grasps_says_why_an_object_has_no_grasp(tmp_path, capsys):
    import trimesh

    trimesh.creation.box((0.06, 0.06, 0.06)).export(tmp_path / "box.stl")
    argv = ["dataset", "grasps", "--mesh", str(tmp_path / "box.stl"), "--out", str(tmp_path / "g"), "--no-progress"]
    assert main([*argv, "--grasps.n-grasps-per-pose", "20"]) == 2
    err = capsys.readouterr().err
    assert "box: none of its 6 stable poses has a grasp the gripper reaches (stroke 50 mm" in err
    assert "60 x 60 x 60 mm" in err


def test_render_numbers_mitsuba_would_reject_are_refused_by_option(tmp_path, capsys):
    assert main(["scene", "render", "--out", str(tmp_path / "o"), "--render.spp", "-5"]) == 2
    assert "render.spp must be positive, got -5 (--render.spp)" in capsys.readouterr().err
    assert main(["scene", "render", "--out", str(tmp_path / "o"), "--render.spp", "32"]) == 2
    assert "must be a power of 4 (16, 64, 256) for the ldsampler, got 32" in capsys.readouterr().err
    assert main(["scene", "render", "--out", str(tmp_path / "o"), "--render.haze-probability", "1.5"]) == 2
    assert "render.haze_probability is a probability in [0, 1], got 1.5" in capsys.readouterr().err


def test_imports_are_quiet_no_pybullet_banner_nor_e2cnn_warning():
    code = (
        "import configs, evonerf.sim.world\n"
        "from evonerf.config import Config\n"
        "from radnet import RadNet\n"
        "RadNet(configs.resolve(Config, 'cpu').radnet)\n"
    )
    result = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "pybullet build time" not in result.stdout + result.stderr
    assert "uint8" not in result.stderr and result.stderr.strip() == ""
