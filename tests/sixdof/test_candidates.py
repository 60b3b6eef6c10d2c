"""6-DoF candidates on a cloud: they close across what they hold, keep the hand clear, and skip solids too wide."""

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from datasets.gripper import Gripper
from datasets.scene import Scene, SceneObject
from evonerf.camera import Camera, look_at
from evonerf.pointcloud import CloudConfig, PointCloud, fuse_depths
from evonerf.rgbd import true_depth
from radnet.hand import GripperConfig
from sixdof.candidates import Candidates, context_points, hand_collides, sample_candidates
from sixdof.config import SixDofConfig

POST = (0.02, 0.02, 0.08)  # a post narrower than the 5 cm stroke
BLOCK = (0.08, 0.08, 0.04)  # a block wider than the stroke every way but its height


def box_scene(extents, centre_xy=(0.0, 0.0)) -> Scene:
    box = trimesh.creation.box(extents=extents).apply_translation((*centre_xy, extents[2] / 2))
    return Scene([SceneObject(1, "tumbler", box, np.eye(4))])


def cameras() -> list[Camera]:
    K = np.array([[200.0, 0.0, 80.0], [0.0, 200.0, 60.0], [0.0, 0.0, 1.0]])
    eyes = [(0.0, 0.0, 0.5)] + [(0.35 * np.cos(a), 0.35 * np.sin(a), 0.35) for a in np.arange(6) * np.pi / 3]
    ups = [(1.0, 0.0, 0.0)] + [(0.0, 0.0, 1.0)] * 6
    return [Camera(K, look_at(np.asarray(e), np.zeros(3), up=u), 160, 120) for e, u in zip(eyes, ups, strict=True)]


def cloud_of(scene: Scene) -> PointCloud:
    views = cameras()
    return fuse_depths([true_depth(scene, c) for c in views], views, CloudConfig())


@pytest.fixture(scope="module")
def post_candidates():
    cloud = cloud_of(box_scene(POST))
    return cloud, sample_candidates(cloud, GripperConfig(), SixDofConfig(), np.random.default_rng(0))


def test_candidates_close_across_the_post_with_the_hand_clear(post_candidates):
    cloud, found = post_candidates
    assert len(found) > 50
    T = found.T_world_grasp
    assert np.allclose(np.einsum("nji,njk->nik", T[:, :3, :3], T[:, :3, :3]), np.eye(3), atol=1e-6)
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0)
    # the jaws close across the post: never narrower than it, mostly square across it (edges give diagonals)
    assert found.widths.min() > POST[0] - 0.004 and abs(np.median(found.widths) - POST[0]) < 0.003
    # the pads centre on the post, or up to the deepest offset past the seed point along a tilted approach
    assert np.abs(T[:, :2, 3]).max() < POST[0] / 2 + max(SixDofConfig().depths_m)
    assert (T[:, 2, 3] > 0).all() and (T[:, 2, 3] < POST[2]).all()
    # approaching from above, within the tilt limit, with no cloud point inside the open hand
    assert (T[:, 2, 2] <= -np.cos(SixDofConfig().max_tilt_rad) + 1e-9).all()
    opening = Gripper(GripperConfig()).opening(found.widths)
    points = np.asarray(cloud.points, np.float64)
    assert not hand_collides(cKDTree(points), points, T, opening, GripperConfig()).any()


def test_a_hand_around_a_point_collides_and_one_beside_it_does_not():
    points = np.array([[0.0, 0.0, 0.0]])
    T = np.tile(np.eye(4), (2, 1, 1))
    T[:, :3, 2] = (0.0, 0.0, -1.0)  # approach down
    T[:, :3, 1] = np.cross(T[:, :3, 2], T[:, :3, 0])
    finger_x = 0.5 * 0.03 + 0.004  # inside the +x finger of a 3 cm opening
    T[0, :3, 3] = (-finger_x, 0.0, 0.0)
    T[1, :3, 3] = (0.0, 0.0, 0.0)  # the point midway between the pads
    hit = hand_collides(cKDTree(points), points, T, np.full(2, 0.03), GripperConfig())
    assert hit.tolist() == [True, False]


def test_a_solid_block_wider_than_the_stroke_gets_no_candidate():
    cloud = cloud_of(box_scene(BLOCK))
    found = sample_candidates(cloud, GripperConfig(), SixDofConfig(), np.random.default_rng(0))
    assert len(found) == 0


def test_an_empty_table_gets_no_candidate():
    cloud = cloud_of(Scene([]))
    assert len(cloud) > 1000
    assert len(sample_candidates(cloud, GripperConfig(), SixDofConfig(), np.random.default_rng(0))) == 0


def test_context_points_are_in_the_grasp_frame():
    cloud = PointCloud(np.array([[0.1, 0.2, 0.03]], np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # grasp x = world y, grasp y = world -x
    T[:3, 3] = (0.1, 0.19, 0.03)
    config = dataclasses.replace(SixDofConfig(), n_context_points=4, context_radius_m=0.05)
    out = context_points(cloud, Candidates(T[None], np.array([0.01])), config, np.random.default_rng(0))
    assert out.shape == (1, 4, 6)
    assert np.allclose(out[0], [0.01 / 0.05, 0.0, 0.0, 0.0, 0.0, 1.0], atol=1e-6)
    far = Candidates(T[None] + np.pad(np.array([[0, 0, 0, 1.0]]).T, ((0, 0), (3, 0)))[None] * 0, np.array([0.01]))
    far.T_world_grasp[0, 0, 3] = 1.0  # nothing within the radius
    assert not context_points(cloud, far, config, np.random.default_rng(0)).any()
