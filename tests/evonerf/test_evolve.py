"""The evolving NeRF: occupancy-masked reset, frames added mid-training, change detection, depth rank."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from nerf_scenes import SMALL, SPHERE_CENTRE, SPHERE_RADIUS, add_views, fitted_sphere_nerf, render_view, ring_cameras

from configs import InputError
from evonerf.declutter.config import DeclutterConfig
from evonerf.declutter.loop import reset_boxes
from evonerf.nerf.config import EvolveConfig
from evonerf.nerf.depth_prior import distorted_gt_depth
from evonerf.nerf.evolve import detect_changes, removal_box
from evonerf.nerf.losses import depth_rank_loss
from evonerf.nerf.occupancy import UNSEEN
from evonerf.nerf.trainer import NeRFTrainer
from radnet.heightmap import HeightmapSpec, TopDownGrasp

EVOLVE = EvolveConfig()
SPHERE_FOOTPRINT = SPHERE_CENTRE[:2] + SPHERE_RADIUS * np.array([[-1, -1], [1, 1]])


def _box():
    return removal_box(SPHERE_FOOTPRINT, EVOLVE)


@pytest.fixture(scope="module")
def fitted():
    """A NeRF of the sphere scene, the sphere then taken away: the new frames and cameras."""
    trainer, new_cameras = fitted_sphere_nerf()
    new_images = [render_view(c, with_sphere=False)[0] for c in new_cameras]
    return trainer, new_images, new_cameras


def test_removal_box_holds_the_footprint_and_the_open_jaws():
    grasp = TopDownGrasp(0.3, 0.0, 0.02, 0.0, 0.1)  # jaws open to x = 0.25 and 0.35
    before = {1: np.array([[*SPHERE_FOOTPRINT[0], 0.0], [*SPHERE_FOOTPRINT[1], 0.16]])}
    config = SimpleNamespace(evolve=EVOLVE, declutter=DeclutterConfig())
    [(box_min, box_max)] = reset_boxes(before, {}, config, grasp)  # the loop knows where the jaws swept
    assert box_max[0] == pytest.approx(0.35 + EVOLVE.reset_margin_m)
    box_min, box_max = removal_box(np.concatenate([SPHERE_FOOTPRINT, [[0.25, 0.0], [0.35, 0.0]]]), EVOLVE, 0.01)
    m = EVOLVE.reset_margin_m
    np.testing.assert_allclose(box_min, [SPHERE_FOOTPRINT[0, 0] - m, SPHERE_FOOTPRINT[0, 1] - m, 0.01 - 0.02])
    np.testing.assert_allclose(box_max, [0.35 + m, SPHERE_FOOTPRINT[1, 1] + m, 0.01 + EVOLVE.reset_height_m])
    with pytest.raises(InputError):
        removal_box(np.zeros((0, 2)), EVOLVE)


def test_reset_region_changes_exactly_the_cells_in_the_box():
    cameras = ring_cameras(4)
    trainer = add_views(NeRFTrainer(SMALL, seed=0), cameras[:3])
    trainer.train(20)
    trainer.grid.values[trainer.grid.values != UNSEEN] += 0.5  # every seen cell occupied, so a reset shows
    trainer.grid.refresh()
    before, occupied_before = trainer.grid.values.clone(), trainer.grid.occupied.clone()
    box_min, box_max = _box()
    n = trainer.reset_region(box_min, box_max)
    centres = trainer.grid.cell_centres().numpy()
    inside = ((centres >= box_min) & (centres <= box_max)).all(-1).reshape(before.shape)
    inside = torch.as_tensor(inside)
    seen = before != UNSEEN
    assert n == int((inside & seen).sum()) > 0
    assert (trainer.grid.values[inside & seen] == 0).all()
    assert (trainer.grid.values[inside & ~seen] == UNSEEN).all()
    torch.testing.assert_close(trainer.grid.values[~inside], before[~inside], rtol=0, atol=0)
    assert torch.equal(trainer.grid.occupied[~inside], occupied_before[~inside])
    assert trainer.grid.occupied[inside & seen].all()  # held open for the new frames
    # The old frames' pixels that look through the box stop training; the rest still train.
    camera = cameras[0]
    uv, _ = camera.project(np.array([SPHERE_CENTRE, [0.8, 0.8, 0.0]]))
    (u0, v0), (u1, v1) = np.floor(uv).astype(int)
    mask = trainer.trainable_pixels(0)
    assert not mask[v0, u0] and 0.05 < mask.float().mean() < 0.95
    if 0 <= u1 < camera.width and 0 <= v1 < camera.height:
        assert mask[v1, u1]
    with pytest.raises(InputError, match="box_min < box_max"):
        trainer.reset_region(box_max, box_min)


def test_adding_frames_mid_training_keeps_poses_and_optimiser_state():
    cameras = ring_cameras(6)
    trainer = add_views(NeRFTrainer(SMALL, seed=0), cameras[:4])
    trainer.train(30)
    poses = [trainer.refined_pose(i) for i in range(4)]
    assert not np.allclose(poses[0], cameras[0].T_world_cam, atol=1e-7)  # refinement did move it
    table = trainer.field.encoding.table
    state = {k: v.clone() if torch.is_tensor(v) else v for k, v in trainer.optimizer.state[table].items()}
    camera_state = trainer.camera_optimizer.state[trainer.pose_deltas[0]]["exp_avg"].clone()
    add_views(trainer, cameras[4:])
    for i in range(4):
        np.testing.assert_array_equal(trainer.refined_pose(i), poses[i])
    for key in ("exp_avg", "exp_avg_sq"):
        assert torch.equal(trainer.optimizer.state[table][key], state[key])
    assert trainer.optimizer.state[table]["step"] == state["step"] == 30
    assert torch.equal(trainer.camera_optimizer.state[trainer.pose_deltas[0]]["exp_avg"], camera_state)
    # Least seen first: the new frames, drawn from 0 times, are favoured by 1 / (1 + epochs).
    weights = trainer.frame_weights()
    epochs = trainer.rays_drawn / (36 * 48)
    expected = 1 / (1 + epochs)
    torch.testing.assert_close(weights, expected / expected.sum())
    assert weights[4] > 2 * weights[0]
    trainer.train(1)
    assert trainer.optimizer.state[table]["step"] == 31


def test_frames_after_a_reset_draw_more_rays_while_its_cells_are_held_open():
    cameras = ring_cameras(6)
    config = dataclasses.replace(SMALL, reset_open_steps=5, reset_frame_weight=4.0)
    trainer = add_views(NeRFTrainer(config, seed=0), cameras[:4])
    trainer.train(10)
    trainer.reset_region(*_box())
    add_views(trainer, cameras[4:])

    def least_seen():
        pixels = torch.stack([trainer.trainable_pixels(i) for i in range(6)]).reshape(6, -1).sum(1)
        w = 1 / (1 + trainer.rays_drawn / pixels)
        return w / w.sum()

    rule, weights = least_seen(), trainer.frame_weights()
    torch.testing.assert_close(weights[4:] / weights[:4].sum(), 4 * rule[4:] / rule[:4].sum())
    trainer.train(5)  # the cells close: every frame by the rule alone
    torch.testing.assert_close(trainer.frame_weights(), least_seen())


def test_training_rays_come_from_trainable_pixels_uniformly_and_from_frames_by_their_weights():
    cameras = ring_cameras(4)
    trainer = add_views(NeRFTrainer(SMALL, seed=0), cameras)
    trainer.reset_region(*_box())  # frames lose the pixels that look through the box, each its own
    trainable = torch.stack([trainer.trainable_pixels(i) for i in range(4)])
    assert (trainable.reshape(4, -1).sum(1) < trainable[0].numel()).all()
    weights = trainer.frame_weights()
    frames, cols, rows = trainer._sample_pixels(200_000)
    assert trainable[frames, rows, cols].all()
    torch.testing.assert_close(torch.bincount(frames, minlength=4) / 200_000, weights, atol=0.005, rtol=0)
    for f in range(4):  # uniform over the frame's trainable pixels: their mean row and column
        rows_f, cols_f = trainable[f].nonzero(as_tuple=True)
        drawn = frames == f
        assert abs(rows[drawn].float().mean() - rows_f.float().mean()) < 0.3
        assert abs(cols[drawn].float().mean() - cols_f.float().mean()) < 0.3


@pytest.mark.slow
def test_after_a_reset_the_removed_objects_footprint_renders_as_table(fitted):
    trainer, new_images, new_cameras = fitted
    spec = HeightmapSpec(24, 0.01)
    x, y = spec.pixel_centres_world()
    under = np.hypot(x - SPHERE_CENTRE[0], y - SPHERE_CENTRE[1]) < 0.5 * SPHERE_RADIUS
    assert (
        np.nanmedian(trainer.render_heightmap(spec.pixel_centres_world())[under]) > SPHERE_RADIUS
    )  # the sphere is in the NeRF
    changes = detect_changes(trainer, new_images, new_cameras, spec.pixel_centres_world(), EVOLVE)
    # The change is found over the sphere and nowhere far from it.
    far = np.hypot(x - SPHERE_CENTRE[0], y - SPHERE_CENTRE[1]) > 0.2
    assert changes.changed_xy[under].mean() > 0.8 and not changes.changed_xy[far].any()
    assert len(changes.boxes) == 1
    trainer.reset_region(*removal_box(SPHERE_FOOTPRINT, EVOLVE))
    for image, camera in zip(new_images, new_cameras, strict=True):
        trainer.add_frame(image, camera.T_world_cam, camera.K)
    trainer.train(300)
    heights = trainer.render_heightmap(spec.pixel_centres_world())
    assert np.nanmedian(np.abs(heights[under])) < 0.02  # the table, not a ghost of the 16 cm sphere


def test_depth_rank_loss_penalises_only_the_wrong_order():
    prior_a = torch.tensor([0.1, 0.9, 0.3])
    prior_b = torch.tensor([0.2, 0.4, 0.7])  # the prior says a, b, a is the nearer
    agree_a = torch.tensor([0.50, 0.80, 0.30])
    agree_b = torch.tensor([0.60, 0.70, 0.45])
    assert float(depth_rank_loss(agree_a, agree_b, prior_a, prior_b, 0.001)) == 0.0
    # The second pair the wrong way round by 5 cm: its hinge is 0.85 − 0.80 + 0.001, the mean a third of it.
    wrong_b = torch.tensor([0.60, 0.85, 0.45])
    loss = depth_rank_loss(agree_a, wrong_b, prior_a, prior_b, 0.001)
    assert float(loss) == pytest.approx((0.85 - 0.80 + 0.001) / 3)
    # Within the margin counts as wrong too; ties in the prior count not at all.
    close_b = torch.tensor([0.5005, 0.70, 0.45])
    assert float(depth_rank_loss(agree_a, close_b, prior_a, prior_b, 0.001)) > 0
    assert float(depth_rank_loss(agree_a, wrong_b, prior_a, prior_a, 0.001)) == 0.0


def test_a_depth_prior_callable_feeds_the_depth_rank_term():
    camera = ring_cameras(3)[0]
    image, depth = render_view(camera)
    prior = distorted_gt_depth(depth, np.random.default_rng(0), noise=0.0)
    finite = np.isfinite(depth)
    assert (np.diff(prior[finite][np.argsort(depth[finite])]) >= 0).all()  # a monotone map keeps the order
    assert (prior[~finite] == 1.0).all() and prior[finite].max() <= 1.0  # the sky is the farthest
    trainer = NeRFTrainer(dataclasses.replace(SMALL, depth_rank_weight=1.0), seed=0)
    trainer.depth_prior = lambda img: prior
    trainer.add_frame(image, camera.T_world_cam, camera.K)
    assert torch.equal(trainer.relative_depths[0], torch.from_numpy(prior))
    trainer.train(2)
    with pytest.raises(InputError, match="relative depth"):
        trainer.add_frame(image, camera.T_world_cam, camera.K, relative_depth=prior[:10])


def test_distortion_loss_is_mip_nerf_360s_double_sum_and_prefers_one_surface():
    from evonerf.nerf.losses import distortion_loss

    t_starts = torch.tensor([0.0, 0.1, 0.2, 0.3, 0.0, 0.1])
    t_ends = t_starts + 0.1
    rays = torch.tensor([0, 0, 0, 0, 1, 1])
    weights = torch.tensor([0.1, 0.0, 0.0, 0.8, 0.5, 0.5])
    mids = 0.5 * (t_starts + t_ends)
    expected = 0.0
    for r in (0, 1):
        w, m, dt = weights[rays == r], mids[rays == r], (t_ends - t_starts)[rays == r]
        expected += float((w[:, None] * w[None] * (m[:, None] - m[None]).abs()).sum() + (w**2 * dt).sum() / 3)
    assert distortion_loss(weights, t_starts, t_ends, rays, 2).item() == pytest.approx(expected / 2, rel=1e-6)
    fog_in_front = distortion_loss(torch.tensor([0.1, 0.0, 0.0, 0.8]), t_starts[:4], t_ends[:4], rays[:4], 1)
    one_surface = distortion_loss(torch.tensor([0.0, 0.0, 0.0, 0.9]), t_starts[:4], t_ends[:4], rays[:4], 1)
    assert one_surface < fog_in_front


def test_training_on_after_a_restored_state_equals_training_on_without_one(tmp_path):
    cameras = ring_cameras(6)
    config = dataclasses.replace(SMALL, tv_weight=15.0, depth_rank_weight=0.1)
    trainer = NeRFTrainer(config, seed=3)
    add_views(trainer, cameras[:4])
    trainer.train(12)
    trainer.reset_region(*_box())
    add_views(trainer, cameras[4:])
    trainer.train(3)
    torch.save(trainer.state_dict(), tmp_path / "state.pt")
    restored = NeRFTrainer(config, seed=99)  # a different seed: the saved random state must win
    restored.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=True))
    trainer.train(8)
    restored.train(8)
    for a, b in zip(trainer.field.parameters(), restored.field.parameters(), strict=True):
        assert torch.equal(a, b)
    assert torch.equal(trainer.grid.values, restored.grid.values)
    assert np.array_equal(trainer.refined_pose(5), restored.refined_pose(5))
    assert torch.equal(trainer.trainable_pixels(0), restored.trainable_pixels(0))
    assert not trainer.trainable_pixels(0).all()  # the reset history came along


def test_a_state_is_a_snapshot_that_seeds_any_number_of_trainers_alike():
    cameras = ring_cameras(6)
    trainer = add_views(NeRFTrainer(SMALL, seed=3), cameras[:4])
    trainer.train(6)
    trainer.reset_region(*_box())
    add_views(trainer, cameras[4:])
    state = trainer.state_dict()
    trainer.train(8)  # the trainer, then each twin, trains on: none of them may change the state
    twins = []
    for _ in range(2):
        twin = NeRFTrainer(SMALL, seed=0)
        twin.load_state_dict(state)
        twin.train(8)
        twins.append(twin)
    for a, b, c in zip(*(t.field.parameters() for t in (trainer, *twins)), strict=True):
        assert torch.equal(a, b) and torch.equal(a, c)
    assert torch.equal(trainer.rays_drawn, twins[1].rays_drawn)


def test_a_state_loads_only_into_a_new_trainer_of_its_config():
    trainer = NeRFTrainer(SMALL, seed=0)
    add_views(trainer, ring_cameras(2))
    state = trainer.state_dict()
    with pytest.raises(InputError, match="different nerf config"):
        NeRFTrainer(dataclasses.replace(SMALL, lr=0.5)).load_state_dict(state)
    with pytest.raises(InputError, match="already has frames"):
        trainer.load_state_dict(state)
