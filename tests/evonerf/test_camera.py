import numpy as np
import pytest

from configs import InputError
from datasets.trajectory import TrajectoryConfig, capture_poses, intrinsics
from evonerf.camera import OPENGL_FROM_OPENCV, Camera, Capture, Frame, look_at, read_capture, write_capture


def _camera():
    K = np.array([[100.0, 0, 80], [0, 100.0, 45], [0, 0, 1]])
    return Camera(K, look_at([0.3, -0.4, 0.5], [0.0, 0.05, 0.0]), 160, 90)


def test_pixel_ray_hits_the_point_that_projects_onto_it():
    camera = _camera()
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0, 160, 50), rng.uniform(0, 90, 50)
    origins, directions = camera.rays(u, v)
    points = origins + directions * rng.uniform(0.1, 2.0, (50, 1))
    uv, z = camera.project(points)
    assert np.allclose(uv, np.stack([u, v], 1), atol=1e-9)
    assert np.all(z > 0)


def test_opencv_axes():
    camera = Camera(np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]]), look_at([0, 0, 1.0], [0, 0, 0]), 100, 100)
    T = camera.T_world_cam
    assert np.allclose(T[:3, 2], [0, 0, -1])  # z forward: looking down
    # The image top points along +x when looking straight down, so image y (down) is −x.
    assert np.allclose(T[:3, 1], [-1, 0, 0])
    uv, _ = camera.project(np.array([[0.1, 0.0, 0.0]]))
    assert uv[0, 1] < 50  # a point at +x appears above the centre


def test_transforms_json_round_trip(tmp_path):
    config = TrajectoryConfig(n_views=5)
    poses = capture_poses(config)
    frames = [Frame(f"images/{i:04d}.png", T, extra={"note": i}) for i, T in enumerate(poses)]
    write_capture(tmp_path, Capture(intrinsics(config), 160, 90, frames))
    back = read_capture(tmp_path)
    assert np.allclose(back.K, intrinsics(config))
    assert (back.width, back.height) == (160, 90)
    for frame, T in zip(back.frames, poses):
        assert np.allclose(frame.T_world_cam, T, atol=1e-12)
        assert frame.file_path.startswith("images/")
    assert back.frames[3].extra["note"] == 3
    # On disk the pose is OpenGL's: the camera looks along its −z axis.
    import json

    on_disk = np.asarray(json.loads((tmp_path / "transforms.json").read_text())["frames"][0]["transform_matrix"])
    assert np.allclose(on_disk[:3, 2], -poses[0][:3, 2])


def test_trajectory_looks_at_the_workspace_centre():
    config = TrajectoryConfig()
    poses = capture_poses(config)
    assert len(poses) == 52
    elevations = []
    for T in poses:
        eye, forward = T[:3, 3], T[:3, 2]
        assert np.allclose(np.cross(forward, -eye / np.linalg.norm(eye)), 0, atol=1e-9)
        assert np.linalg.norm(eye) == pytest.approx(config.radius_m)
        elevations.append(np.degrees(np.arcsin(eye[2] / config.radius_m)))
    assert min(elevations) == pytest.approx(15.0) and max(elevations) == pytest.approx(50.0)
    arc = capture_poses(TrajectoryConfig(kind="rgbgrasp"))
    eyes = np.array([T[:3, 3] for T in arc])
    azimuths = np.degrees(np.arctan2(eyes[:, 1], -eyes[:, 0]))
    assert len(arc) < 10 and np.allclose(eyes[:, 2], eyes[0, 2])  # an arc in the table plane
    assert azimuths.max() - azimuths.min() == pytest.approx(90.0)


def test_bad_poses_are_clear_errors(tmp_path):
    K = np.eye(3)
    bad = np.eye(4)
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        Camera(K, bad, 10, 10)
    (tmp_path / "transforms.json").write_text(
        '{"fl_x": 10, "w": 4, "h": 4, "frames": [{"file_path": "a.png", "transform_matrix": [[1]]}]}'
    )
    with pytest.raises(InputError, match="frame 0"):
        read_capture(tmp_path)
    with pytest.raises(InputError, match="no transforms.json"):
        read_capture(tmp_path / "nowhere")


def test_true_camera_is_where_a_simulated_image_was_taken(tmp_path):
    config = TrajectoryConfig(n_views=3)
    recorded, taken, _ = capture_poses(config)
    frames = [
        Frame("images/0000.png", recorded, extra={"T_world_cam_true": (taken @ OPENGL_FROM_OPENCV).tolist()}),
        Frame("images/0001.png", taken),
    ]
    write_capture(tmp_path, Capture(intrinsics(config), 160, 90, frames))
    back = read_capture(tmp_path)
    assert np.allclose(back.camera(0).T_world_cam, recorded)
    assert np.allclose(back.true_camera(0).T_world_cam, taken)  # OpenCV axes, as every pose in memory
    assert np.allclose(back.true_camera(1).T_world_cam, taken)  # no true pose recorded: the recorded one
