"""Fused point clouds: true depth of a box back-projects onto its faces with the faces' normals."""

import numpy as np
import pytest
import trimesh

from configs import InputError
from datasets.scene import Scene, SceneObject
from evonerf.camera import Camera, look_at
from evonerf.pointcloud import CloudConfig, depth_points, fuse_depths
from evonerf.rgbd import true_depth

HALF = 0.02  # a 4 cm cube standing on the table at the origin


@pytest.fixture(scope="module")
def cube_scene() -> Scene:
    box = trimesh.creation.box(extents=(2 * HALF,) * 3).apply_translation((0.0, 0.0, HALF))
    return Scene([SceneObject(1, "tumbler", box, np.eye(4))])


def _cameras():
    K = np.array([[200.0, 0.0, 80.0], [0.0, 200.0, 60.0], [0.0, 0.0, 1.0]])
    eyes = [(0.0, 0.0, 0.5), (0.35, 0.0, 0.35), (-0.35, 0.0, 0.35), (0.0, 0.35, 0.35), (0.0, -0.35, 0.35)]
    return [
        Camera(
            K,
            look_at(np.asarray(eye), np.zeros(3), up=(1.0, 0.0, 0.0) if eye[:2] == (0.0, 0.0) else (0, 0, 1)),
            160,
            120,
        )
        for eye in eyes
    ]


def test_true_depth_of_the_table_is_the_distance_to_the_plane(cube_scene):
    camera = _cameras()[0]
    depth = true_depth(Scene([]), camera)
    assert np.allclose(depth, 0.5, atol=1e-6)  # looking straight down from 0.5 m
    assert np.isclose(np.nanmin(true_depth(cube_scene, camera)), 0.5 - 2 * HALF, atol=1e-6)


def test_back_projected_points_lie_on_the_surfaces(cube_scene):
    for camera in _cameras():
        points = depth_points(true_depth(cube_scene, camera), camera)
        on_table = np.abs(points[:, 2]) < 1e-6
        on_cube = np.all(np.abs(points[:, :2]) <= HALF + 1e-6, axis=1) & (points[:, 2] <= 2 * HALF + 1e-6)
        assert (on_table | on_cube).all()


def test_fused_cloud_normals_are_the_face_normals(cube_scene):
    cameras = _cameras()
    cloud = fuse_depths([true_depth(cube_scene, c) for c in cameras], cameras, CloudConfig())
    p, n = cloud.points, cloud.normals
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    top = (np.abs(p[:, 2] - 2 * HALF) < 1e-3) & (np.abs(p[:, :2]) < HALF - 0.005).all(axis=1)
    side = (
        (np.abs(p[:, 0] - HALF) < 1e-3)
        & (p[:, 2] > 0.008)
        & (p[:, 2] < 2 * HALF - 0.008)
        & (np.abs(p[:, 1]) < HALF - 0.005)
    )
    table = (np.abs(p[:, 2]) < 1e-3) & (np.abs(p[:, :2]).max(axis=1) > HALF + 0.01)
    assert top.sum() > 20 and side.sum() > 20 and table.sum() > 1000
    assert (n[top, 2] > 0.99).all()  # up, toward the cameras
    assert (n[side, 0] > 0.99).all()  # +x: the face the +x camera sees
    assert (n[table, 2] > 0.99).mean() > 0.99


def test_fusion_crops_the_workspace_and_checks_its_inputs(cube_scene):
    camera = _cameras()[1]
    cloud = fuse_depths([true_depth(cube_scene, camera)], [camera], CloudConfig(workspace_half_m=0.1))
    assert np.abs(cloud.points[:, :2]).max() <= 0.1 + 1e-6
    with pytest.raises(InputError, match="cameras"):
        fuse_depths([true_depth(cube_scene, camera)], [], CloudConfig())
    with pytest.raises(InputError, match="shape"):
        depth_points(np.zeros((3, 3)), camera)
    assert len(fuse_depths([np.full((120, 160), np.nan)], [camera], CloudConfig())) == 0


def test_the_sensor_perception_fuses_its_views_into_a_cloud(cube_scene):
    """`sixdof_rgbd` reads the sensor's cloud: an opaque cube reads true, at the believed poses."""
    import dataclasses

    import configs
    from evonerf.config import Config
    from evonerf.declutter.methods import RGBDPerception
    from radnet.heightmap import HeightmapSpec

    config = configs.resolve(Config, "cpu")
    config.rgbd = dataclasses.replace(config.rgbd, opaque_kinds=("tumbler",), noise_coefficient_per_m=0.0)
    perception = RGBDPerception(config, HeightmapSpec.from_config(config.heightmap), seed=0)

    class Table:
        def scene(self):
            return cube_scene

    perception.begin_pass()
    assert len(perception.cloud(Table())) == 0
    for camera in _cameras():
        perception.observe(Table(), camera, camera.T_world_cam, seed=0)
    cloud = perception.cloud(Table())
    top = (np.abs(cloud.points[:, :2]) < HALF - 0.005).all(axis=1) & (cloud.points[:, 2] > 0.01)
    assert top.sum() > 20 and np.allclose(cloud.points[top, 2], 2 * HALF, atol=1e-3)
