"""Grasp frames, the gripper model and its collisions, antipodal sampling, scene filtering, projection."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import numpy as np
import pytest
import trimesh
from shapes import DOWN, X, Y, make_box

from configs import InputError
from datasets.grasps import GraspBatch, GraspConfig, ParallelJawGrasp, sample_antipodal
from datasets.gripper import Gripper, GripperConfig, close_jaws
from datasets.labels import (
    ObjectLabels,
    PoseLabels,
    SceneGrasps,
    label_object,
    label_scene,
    project_top_down,
    scene_grasps,
)
from datasets.library import TopDownLabels
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject, fcl_object, stable_poses
from radnet.heightmap import HeightmapSpec, TopDownGrasp


def _pose(grasp: ParallelJawGrasp) -> np.ndarray:
    return grasp.T_obj_grasp[None]


def test_grasp_pose_round_trip_and_frame_convention():
    rng = np.random.default_rng(0)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    approach = np.cross(axis, rng.normal(size=3))
    approach /= np.linalg.norm(approach)
    grasp = ParallelJawGrasp(rng.normal(size=3), axis, approach, 0.02)
    T = grasp.T_obj_grasp
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3)) and np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    assert np.allclose(T[:3, 0], axis) and np.allclose(T[:3, 2], approach) and np.allclose(T[:3, 3], grasp.center)
    back = ParallelJawGrasp.from_transform(T, 0.02)
    assert np.allclose(back.axis, axis) and np.allclose(back.approach, approach) and back.width == 0.02
    batch = GraspBatch.from_grasps([grasp, back])
    assert np.allclose(batch.T_obj_grasp(), np.stack([T, T]))
    T_world_obj = trimesh.transformations.random_rotation_matrix(rng.random(3))
    T_world_obj[:3, 3] = (0.1, -0.2, 0.3)
    assert np.allclose(batch.transformed(T_world_obj).T_obj_grasp(), T_world_obj @ T)


def test_grasp_frame_matches_radnet_top_down_grasp():
    top = TopDownGrasp(0.1, -0.05, 0.03, theta=0.7, width=0.02)
    grasp = ParallelJawGrasp.from_transform(top.T_world_grasp(), top.width)
    assert np.allclose(grasp.T_obj_grasp, top.T_world_grasp())
    assert np.allclose(grasp.approach, DOWN)


def test_from_transform_rejects_a_non_rotation():
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(InputError, match="rotation"):
        ParallelJawGrasp.from_transform(T, 0.01)


def test_gripper_mesh_has_the_jaw_gap_and_follows_the_pose():
    config = GripperConfig()
    gripper = Gripper(config)
    width = 0.03
    extents, centres = gripper.boxes(width)
    inner = np.abs(centres[1:, 0]) - extents[1:, 0] / 2
    assert np.allclose(inner, width / 2)
    mesh = gripper.mesh(np.eye(4), width)
    assert np.isclose(mesh.bounds[1, 2], config.pad_length_m / 2)  # fingertips just past the pad centre
    assert np.isclose(mesh.bounds[0, 2], config.pad_length_m / 2 - config.finger_length_m - config.palm_height_m)
    assert not mesh.contains([[0.0, 0.0, 0.0]])[0]  # the grasp centre lies between the fingers
    assert mesh.contains([[width / 2 + config.finger_thickness_m / 2, 0.0, 0.0]])[0]
    T = trimesh.transformations.rotation_matrix(0.4, [1, 2, 3], [0.0, 0.0, 0.0])
    T[:3, 3] = (0.1, 0.2, 0.3)
    assert np.allclose(gripper.mesh(T, width).vertices, trimesh.transform_points(mesh.vertices, T))


def test_gripper_in_collision_only_when_it_intersects_the_object():
    gripper = Gripper()
    box = make_box((0.03, 0.03, 0.03))
    obstacles, bounds = [fcl_object(box)], [box.bounds]
    around = ParallelJawGrasp(np.zeros(3), X, DOWN, 0.0)  # jaws 50 mm apart straddle the 30 mm box
    shifted = ParallelJawGrasp(np.array([0.02, 0.0, 0.0]), X, DOWN, 0.0)  # a finger inside the box
    far = ParallelJawGrasp(np.array([0.3, 0.0, 0.0]), X, DOWN, 0.0)
    poses = np.concatenate([_pose(around), _pose(shifted), _pose(far)])
    hit = gripper.collides(poses, np.full(3, 0.05), obstacles, bounds)
    assert hit.tolist() == [False, True, False]
    # Clear at the grasp pose, but the box lies on the straight approach path behind it.
    beside = ParallelJawGrasp(np.array([-0.13, 0.0, 0.0]), Y, -X, 0.0)  # palm ends 35 mm short of the box
    assert not gripper.collides(_pose(beside), [0.05], obstacles, bounds)[0]
    assert gripper.collides(_pose(beside), [0.05], obstacles, bounds, approach_m=0.1)[0]


def test_gripper_below_table():
    gripper = Gripper()
    low = TopDownGrasp(0.0, 0.0, 0.005, 0.0, 0.02).T_world_grasp()
    high = TopDownGrasp(0.0, 0.0, 0.02, 0.0, 0.02).T_world_grasp()
    assert gripper.below_table(np.stack([low, high]), np.full(2, 0.04)).tolist() == [True, False]


def test_antipodal_samples_on_a_box_are_in_friction_cones_and_clear():
    config = dataclasses.replace(GraspConfig(), approach_spread_rad=math.pi)
    box = make_box((0.03, 0.04, 0.08), (0.0, 0.0, 0.04))
    grasps = sample_antipodal(box, 200, np.random.default_rng(0), config)
    assert len(grasps) == 200
    cos_cone = math.cos(math.atan(config.friction_coefficient))
    assert np.all(np.abs(grasps.axes).max(axis=1) >= cos_cone - 1e-9)  # within the cone of a face normal
    assert np.all(grasps.widths <= config.gripper.max_width_m) and np.all(grasps.widths > 0)
    assert np.allclose(np.linalg.norm(grasps.approaches, axis=1), 1.0)
    assert np.allclose(np.sum(grasps.axes * grasps.approaches, axis=1), 0.0, atol=1e-9)
    assert box.contains(grasps.centers).all()
    gripper = Gripper(config.gripper)
    opening = gripper.opening(grasps.widths)
    T = grasps.T_obj_grasp()
    approach_m = config.gripper.approach_distance_m
    assert not gripper.below_table(T, opening, approach_m).any()
    assert not gripper.collides(T, opening, [fcl_object(box)], [box.bounds], approach_m).any()
    # Each label is centred between the pads where they stop: closing it again, both jaws travel alike.
    contacts = close_jaws(box, grasps.centers, grasps.axes, grasps.approaches, opening, config.gripper)
    assert contacts.valid.all()
    assert np.allclose(contacts.widths, grasps.widths, atol=1e-7)
    assert np.allclose(contacts.travel[:, 0], contacts.travel[:, 1], atol=1e-7)
    # The 40 mm and 80 mm sides only fit the 50 mm stroke across their 30 mm and 40 mm widths.
    assert np.all(np.abs(grasps.axes[:, 2]) < 0.9)


def test_same_seed_same_labels_and_another_seed_differs():
    config = dataclasses.replace(GraspConfig(), n_stable_poses=2, n_grasps_per_pose=40)
    box = make_box((0.03, 0.04, 0.06), (0.0, 0.0, 0.03))
    a = label_object(box, np.random.default_rng(0), config).arrays()
    b = label_object(box, np.random.default_rng(0), config).arrays()
    c = label_object(box, np.random.default_rng(1), config).arrays()
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["centers"], c["centers"])
    assert len(a["pose_table_index"]) == 2 and len(a["quality"]) == 80
    assert np.all((a["quality"] >= 0) & (a["quality"] <= 1))


def _two_box_scene():
    cube = make_box((0.03, 0.03, 0.03), (0.0, 0.0, 0.015))
    T_b = np.eye(4)
    T_b[:3, 3] = (0.045, 0.0, 0.0)  # a 15 mm gap between the cubes' faces
    scene = Scene([SceneObject(1, "cube", cube, np.eye(4)), SceneObject(2, "cube", cube, T_b)])
    grasps = GraspBatch.from_grasps(
        [
            ParallelJawGrasp(np.array([0.0, 0.0, 0.02]), X, DOWN, 0.03),  # +x finger lands in the other cube
            ParallelJawGrasp(np.array([0.0, 0.0, 0.02]), Y, DOWN, 0.03),  # clear
            ParallelJawGrasp(np.array([0.0, 0.0, 0.004]), Y, DOWN, 0.03),  # fingertips below the table
            ParallelJawGrasp(np.array([0.0, 0.0, 0.02]), Y, X, 0.03),  # clear, but from the side
        ]
    )
    labels = ObjectLabels([PoseLabels(0, np.eye(4), 1.0, grasps, np.array([0.9, 0.8, 0.7, 0.6]))], 0.07)
    return scene, [labels, ObjectLabels([], 0.07)]


def test_scene_grasps_drop_collisions_with_other_objects_and_the_table():
    scene, labels = _two_box_scene()
    config = GraspConfig()
    kept = scene_grasps(scene, labels, config)
    assert kept.quality.tolist() == [0.8, 0.6] and kept.object_ids.tolist() == [1, 1]
    top = scene_grasps(scene, labels, config, top_down=True)
    assert top.quality.tolist() == [0.8]
    # A pose the labels do not cover (the cube on its side, by up direction) gives no grasps.
    on_side = Scene(
        [SceneObject(1, "cube", scene.objects[0].mesh, trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))]
    )
    assert len(scene_grasps(on_side, labels[:1], config)) == 0
    with pytest.raises(InputError, match="object labels"):
        scene_grasps(scene, labels[:1], config)


def test_project_top_down_pixels_and_angles():
    spec = HeightmapSpec(128, 0.0045)
    angles = np.radians([200.0, 20.0, 180.0, 90.0])
    axes = np.stack([np.cos(angles), np.sin(angles), np.zeros(4)], axis=1)
    centers = np.array([[0.1, -0.05, 0.03], [0.0, 0.0, 0.01], [-0.2, 0.2, 0.05], [1.0, 0.0, 0.02]])
    approaches = np.tile(DOWN, (4, 1))
    grasps = SceneGrasps(
        GraspBatch(centers, axes, approaches, np.array([0.01, 0.02, 0.03, 0.04])),
        np.array([0.5, 0.6, 0.7, 0.8]),
        np.ones(4, dtype=int),
    )
    labels, quality = project_top_down(grasps, spec)
    assert labels.shape == (3, 5) and labels.dtype == np.float32  # the last one is off the grid
    u, v = spec.world_to_pixel(centers[:3, 0], centers[:3, 1])
    assert np.allclose(labels[:, 0], u) and np.allclose(labels[:, 1], v)
    assert np.allclose(labels[:, 2], np.radians([20.0, 20.0, 0.0]), atol=1e-6)
    assert np.all((labels[:, 2] >= 0) & (labels[:, 2] < math.pi))
    assert np.allclose(labels[:, 3], centers[:3, 2]) and np.allclose(labels[:, 4], [0.01, 0.02, 0.03])
    assert np.allclose(quality, [0.5, 0.6, 0.7])
    x, y = spec.pixel_to_world(labels[0, 0], labels[0, 1])  # back to the world through the grid
    assert np.allclose([x, y], [0.1, -0.05])


def test_label_scene_gives_reproducible_top_down_labels_on_the_grid():
    objects = []
    for object_id, (kind, x) in enumerate([("tumbler", -0.08), ("wineglass", 0.08)], start=1):
        mesh = make_glassware(kind, np.random.default_rng(object_id))
        poses, _ = stable_poses(mesh, 10)
        upright = int(np.argmax(poses[:, 2, 2]))
        T_world_obj = poses[upright].copy()
        T_world_obj[:2, 3] += (x, 0.05)
        objects.append(SceneObject(object_id, kind, mesh, T_world_obj, upright))
    scene = Scene(objects)
    spec = HeightmapSpec(128, 0.0045)
    config = GraspConfig(n_grasps_per_pose=60)
    labels, quality, object_ids = label_scene(scene, TopDownLabels(config, spec.metres_per_px), spec)
    again, quality_again, _ = label_scene(scene, TopDownLabels(config, spec.metres_per_px), spec)
    assert np.array_equal(labels, again) and np.array_equal(quality, quality_again)
    assert object_ids.shape == quality.shape and set(object_ids.tolist()) <= {1, 2}
    assert labels.dtype == np.float32 and labels.shape == (len(quality), 5) and len(quality) > 0
    assert np.all((labels[:, :2] >= -0.5) & (labels[:, :2] < 127.5))
    assert np.all((labels[:, 2] >= 0) & (labels[:, 2] < math.pi))
    assert np.all((quality >= 0) & (quality <= 1))
    # Every label is near one of the objects: within its footprint radius of its centre on the grid.
    x, y = spec.pixel_to_world(labels[:, 0], labels[:, 1])
    near = np.zeros(len(labels), dtype=bool)
    for obj in scene.objects:
        world = obj.world_mesh()
        centre = world.bounds.mean(0)[:2]
        radius = np.linalg.norm(world.bounds[1, :2] - world.bounds[0, :2]) / 2
        near |= np.hypot(x - centre[0], y - centre[1]) <= radius + 1e-6
    assert near.all()


def test_cli_writes_grasps_metrics_config_and_picture(tmp_path):
    from evonerf.cli import add_config_options, config_from_args
    from evonerf.cli import grasps as command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    add_config_options(parser, command.SECTIONS)
    out = tmp_path / "run"
    args = parser.parse_args(
        [
            "--kind",
            "tumbler",
            "--out",
            str(out),
            "--no-progress",
            "--seed",
            "0",
            "--grasps.n-stable-poses",
            "2",
            "--grasps.n-grasps-per-pose",
            "30",
        ]
    )
    command.run(args, config_from_args(args))
    for name in ("grasps.npz", "metrics.json", "config.yaml", "grasps.png"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    data = np.load(out / "grasps.npz")
    assert metrics["n_grasps"] == len(data["quality"]) > 0
    assert data["centers"].shape == (metrics["n_grasps"], 3)
    bad = parser.parse_args(["--mesh", str(tmp_path / "missing.obj"), "--out", str(out)])
    with pytest.raises(InputError, match="no such mesh"):
        command.run(bad, config_from_args(bad))
