"""A 2-step smoke run of `evonerf nerf fit` on a tiny captured-scene folder."""

import json

import cv2
import numpy as np
import pytest
from nerf_scenes import render_view, ring_cameras

from evonerf.camera import Capture, Frame, write_capture
from evonerf.cli import main


def _write_capture(scene):
    """A 9-view capture of the analytic test scene, with true depth."""
    (scene / "images").mkdir(parents=True)
    (scene / "depth").mkdir()
    cameras = ring_cameras(9, width=24, height=18)
    frames = []
    for i, camera in enumerate(cameras):
        rgb, depth = render_view(camera)
        cv2.imwrite(
            str(scene / "images" / f"{i:04d}.png"), cv2.cvtColor((rgb * 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
        )
        np.save(scene / "depth" / f"{i:04d}.npy", depth.astype(np.float32))
        frames.append(Frame(f"images/{i:04d}.png", camera.T_world_cam, depth_path=f"depth/{i:04d}.npy"))
    write_capture(scene, Capture(cameras[0].K, 24, 18, frames))


SMALL_FIT = ["--steps", "2", "--no-progress", "--nerf.grid-resolution", "16", "--nerf.rays-per-batch", "64"]
SMALL_FIT += ["--nerf.tv-points", "64", "--heightmap.size-px", "8"]


def test_nerf_fit_writes_a_run_folder(tmp_path, capsys):
    scene = tmp_path / "scene"
    _write_capture(scene)
    out = tmp_path / "run"
    argv = ["nerf", "fit", str(scene), "--out", str(out), *SMALL_FIT]
    assert main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 2 and metrics["heldout_frames"] == [4]
    assert np.isfinite(metrics["psnr"]) and metrics["depth_median_error_table_m"] is not None
    assert (out / "config.yaml").is_file() and (out / "view_004.png").is_file() and (out / "heightmap.npy").is_file()
    assert np.load(out / "heightmap.npy").shape == (8, 8)
    assert f"pictures: {out / 'heightmap.png'}" in capsys.readouterr().out
    # the saved field renders again, elsewhere, exactly as the fit did
    again = tmp_path / "again"
    argv = ["nerf", "render", str(out), "--cameras", str(scene), "--out", str(again), "--heightmap.size-px", "8"]
    assert main(argv) == 0
    np.testing.assert_array_equal(np.load(again / "depth_004.npy"), np.load(out / "depth_004.npy"))
    np.testing.assert_array_equal(np.load(again / "heightmap.npy"), np.load(out / "heightmap.npy"))
    assert len(list(again.glob("rgb_*.png"))) == 9
    assert main(["nerf", "render", str(tmp_path), "--cameras", str(scene), "--out", str(again)]) == 2
    assert "no such NeRF field file" in capsys.readouterr().err


def test_another_tools_scene_json_is_ignored_and_a_broken_own_one_stops_before_training(tmp_path, capsys):
    scene = tmp_path / "scene"
    _write_capture(scene)
    (scene / "scene.json").write_text(json.dumps({"objects": [{"name": "cup", "position": [0, 0, 0]}]}))
    assert main(["nerf", "fit", str(scene), "--out", str(tmp_path / "run"), *SMALL_FIT]) == 0
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["heightmap_median_error_footprints_m"] is None
    own = {"format": "evonerf.scene", "version": 1, "seed": 0, "objects": []}
    own["objects"].append({"object_id": 1, "kind": "tumbler", "mesh": "meshes/01_tumbler.ply", "T_world_obj": []})
    (scene / "scene.json").write_text(json.dumps(own))
    assert main(["nerf", "fit", str(scene), "--out", str(tmp_path / "broken"), *SMALL_FIT]) == 2
    assert "meshes/01_tumbler.ply does not exist" in capsys.readouterr().err
    assert not (tmp_path / "broken" / "field.pt").exists()  # it stopped before the fit


def test_nerf_fit_names_a_missing_folder(tmp_path, capsys):
    assert main(["nerf", "fit", str(tmp_path / "nowhere"), "--out", str(tmp_path / "run")]) == 2
    assert "transforms.json" in capsys.readouterr().err


def _synthetic_layout(scene, **fields):
    """A NeRF-synthetic style capture: camera_angle_x, no w/h, file paths without extension."""
    (scene / "images").mkdir(parents=True)
    camera = ring_cameras(1, width=24, height=18)[0]
    rgb, _ = render_view(camera)
    cv2.imwrite(str(scene / "images" / "0.png"), cv2.cvtColor((rgb * 255).astype(np.uint8), cv2.COLOR_RGB2BGR))
    T_gl = camera.T_world_cam @ np.diag([1.0, -1.0, -1.0, 1.0])
    data = {"camera_angle_x": 0.9, "frames": [{"file_path": "images/0", "transform_matrix": T_gl.tolist()}], **fields}
    (scene / "transforms.json").write_text(json.dumps(data))


def test_captures_of_other_tools_load_or_say_what_is_wrong(tmp_path):
    from configs import InputError
    from evonerf.camera import read_capture

    _synthetic_layout(tmp_path / "synthetic")
    capture = read_capture(tmp_path / "synthetic")
    assert (capture.width, capture.height) == (24, 18)  # from the image, as the layout gives no w/h
    assert capture.K[0, 0] == pytest.approx(0.5 * 24 / np.tan(0.45))
    _synthetic_layout(tmp_path / "distorted", k1=-0.12, p2=0.001)
    with pytest.raises(InputError, match=r"lens distortion \(k1=-0.12, p2=0.001\) is not modelled: undistort"):
        read_capture(tmp_path / "distorted")
    _synthetic_layout(tmp_path / "nameless")
    data = json.loads((tmp_path / "nameless" / "transforms.json").read_text())
    del data["frames"][0]["file_path"]
    (tmp_path / "nameless" / "transforms.json").write_text(json.dumps(data))
    with pytest.raises(InputError, match="frame 0 has no 'file_path'"):
        read_capture(tmp_path / "nameless")


def test_camera_errors_measure_recorded_and_refined_poses_against_the_true_ones():
    from scipy.spatial.transform import Rotation

    from evonerf.camera import OPENGL_FROM_OPENCV
    from evonerf.cli.nerf import camera_errors

    cameras = ring_cameras(3)
    true = []
    for degrees, camera in zip((1.0, 2.0, 3.0), cameras, strict=True):
        T = camera.T_world_cam.copy()
        T[:3, :3] = Rotation.from_rotvec(np.radians([0.0, degrees, 0.0])).as_matrix() @ T[:3, :3]
        T[:3, 3] += [0.003, 0.0, 0.004]  # every camera 5 mm off the same way
        true.append(T)
    frames = [
        Frame(f"{i}.png", c.T_world_cam, extra={"T_world_cam_true": (T @ OPENGL_FROM_OPENCV).tolist()})
        for i, (c, T) in enumerate(zip(cameras, true, strict=True))
    ]
    capture = Capture(cameras[0].K, cameras[0].width, cameras[0].height, frames)
    errors = camera_errors(capture, [0, 1, 2], true)
    assert errors["recorded"] == pytest.approx({"centre_m": 0.005, "turn_deg": 2.0, "common_m": 0.005}, abs=1e-9)
    assert errors["refined"] == pytest.approx({"centre_m": 0.0, "turn_deg": 0.0, "common_m": 0.0}, abs=1e-6)
    frames[1].extra.clear()
    assert camera_errors(capture, [1], true[1:2]) is None  # a capture that does not record where it was
