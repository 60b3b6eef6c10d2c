"""The trainer fits a tiny analytic scene, takes frames while training and renders depth and heightmaps."""

import dataclasses

import numpy as np
import pytest
import torch
from nerf_scenes import SMALL, SPHERE_CENTRE, SPHERE_RADIUS, render_view, ring_cameras
from scipy.spatial.transform import Rotation

from configs import InputError
from evonerf.camera import Camera, look_at
from evonerf.nerf.trainer import NeRFTrainer, so3_exp
from radnet.heightmap import HeightmapSpec


@pytest.fixture(scope="module")
def fitted():
    cameras = ring_cameras(24)
    views = [render_view(c) for c in cameras]
    trainer = NeRFTrainer(SMALL, seed=0)
    for camera, (image, _) in zip(cameras[:12], views[:12], strict=False):
        trainer.add_frame(image, camera.T_world_cam, camera.K)
    trainer.train(60)
    for camera, (image, _) in zip(cameras[12:], views[12:], strict=False):  # frames keep arriving while it trains
        trainer.add_frame(image, camera.T_world_cam, camera.K)
    trainer.train(240)
    return trainer, cameras[1], views[1]


def test_tiny_scene_reaches_a_psnr_floor(fitted):
    trainer, camera, (image, _) = fitted
    out = trainer.render(camera)
    mse = float(((out["rgb"] - image) ** 2).mean())
    mse_flat = float(((image.mean((0, 1)) - image) ** 2).mean())  # the best constant colour
    # 9.8 dB measured with the table known (4.6–5.1 with it learned in the box); a fog that only matches the mean
    # gains ~0
    assert 10 * np.log10(mse_flat / mse) > 8.0
    assert trainer.n_frames == 24 and trainer.step == 300


def test_depth_follows_the_surface(fitted):
    trainer, camera, (_, depth_gt) = fitted
    depth = trainer.render_depth(camera)
    assert depth.shape == (camera.height, camera.width) and depth.dtype == np.float32
    assert np.isfinite(depth).mean() > 0.9
    # 300 tiny steps leave thin fog in front of the surface, which the sensitive 0.9 threshold sees;
    # the median ray still ends where a 0.5 threshold puts it close to the surface.
    trainer.config = dataclasses.replace(trainer.config, depth_transmittance=0.5)
    try:
        err = np.abs(trainer.render_depth(camera) - depth_gt)[np.isfinite(depth_gt)]
    finally:
        trainer.config = SMALL
    assert np.nanmedian(err) < 0.2


def test_both_depth_rules_on_an_analytic_slab():
    """A slab of constant density σ from z = top down to the known table, seen straight down: the ray's transmittance
    is exp(−σ s) past the top, so it falls below 0.9 at s = ln(1/0.9)/σ, and the weight-averaged distance, with the
    table taking what the slab leaves, is (1 − exp(−σ top))/σ."""
    sigma, top, eye = 40.0, 0.06, 0.4
    trainer = NeRFTrainer(SMALL, seed=0)
    trainer.field.forward = lambda points, sh: (
        torch.where((points[:, 2] < top) & (points[:, 2] > -0.2), sigma, 0.0),
        torch.full((len(points), 3), 0.5),
    )
    trainer.grid.occupied[:] = True  # no frames: every cell may hold density
    camera = Camera(np.array([[40.0, 0, 16], [0, 40.0, 9], [0, 0, 1]]), look_at([0, 0, eye], [0, 0, 0]), 32, 18)
    transmittance, expected = trainer.render_depth(camera), trainer.render_depth(camera, rule="expected")
    assert np.isfinite(transmittance).all() and np.isfinite(expected).all()
    np.testing.assert_allclose(np.median(transmittance), eye - top + np.log(1 / 0.9) / sigma, atol=5e-4)
    np.testing.assert_allclose(np.median(expected), eye - top + (1 - np.exp(-sigma * top)) / sigma, atol=1e-3)
    with pytest.raises(InputError, match="'transmittance' or 'expected'"):
        trainer.render_depth(camera, rule="median")


def test_heightmap_is_top_down_height_above_the_table(fitted):
    trainer, _, _ = fitted
    spec = HeightmapSpec(16, 0.01)
    heights = trainer.render_heightmap(spec.pixel_centres_world())
    x, y = spec.pixel_centres_world()
    r = np.hypot(x - SPHERE_CENTRE[0], y - SPHERE_CENTRE[1])
    centre = heights[r < 0.02]
    assert heights.shape == spec.shape and heights.dtype == np.float32
    assert np.nanmax(heights) <= SMALL.depth_max_height_m + 1e-6  # nothing above 0.35 m counts
    assert np.nanmedian(centre) > SPHERE_RADIUS  # the sphere stands out of the table


def test_heightmap_drops_what_floats_and_keeps_what_stands():
    """Analytic density seen top-down: a box on the table, a cap on a thin stem (supported only under its middle) and
    a box floating 20 cm up. Rays cast up from the table meet the floater's underside 20 cm up: it reads as no
    surface, while the other two keep their heights."""

    def inside(p, x, y, half, z0, z1):
        return (abs(p[:, 0] - x) < half) & (abs(p[:, 1] - y) < half) & (p[:, 2] >= z0) & (p[:, 2] < z1)

    def density(p, sh):
        solid = inside(p, -0.08, 0.0, 0.03, 0.0, 0.08) | inside(p, 0.0, 0.08, 0.04, 0.12, 0.14)
        solid |= inside(p, 0.0, 0.08, 0.006, 0.0, 0.12) | inside(p, 0.08, -0.06, 0.03, 0.2, 0.24)
        return torch.where(solid, 200.0, 0.0), torch.full((len(p), 3), 0.5)

    trainer = NeRFTrainer(SMALL, seed=0)
    trainer.field.forward = density
    trainer.grid.occupied[:] = True  # no frames: every cell may hold density
    spec = HeightmapSpec(32, 0.01)
    x, y = spec.pixel_centres_world()

    def near(cx, cy, half):
        return (abs(x - cx) < half) & (abs(y - cy) < half)

    heights = trainer.render_heightmap((x, y))
    np.testing.assert_allclose(heights[near(-0.08, 0.0, 0.02)], 0.08, atol=0.003)
    np.testing.assert_allclose(heights[near(0.0, 0.08, 0.03)], 0.14, atol=0.003)  # the whole cap, not the stem alone
    assert np.isnan(heights[near(0.08, -0.06, 0.03)]).all()
    table = ~(near(-0.08, 0.0, 0.04) | near(0.0, 0.08, 0.05) | near(0.08, -0.06, 0.04))
    np.testing.assert_array_equal(heights[table], 0.0)
    trainer.config = dataclasses.replace(SMALL, floater_gap_m=0.0)
    np.testing.assert_allclose(trainer.render_heightmap((x, y))[near(0.08, -0.06, 0.02)], 0.24, atol=0.003)


def test_add_frame_rejects_a_wrong_image():
    trainer = NeRFTrainer(SMALL)
    camera = ring_cameras(2)[0]
    trainer.add_frame(np.zeros((36, 48, 3), np.float32), camera.T_world_cam, camera.K)
    from configs import InputError

    with pytest.raises(InputError, match="shape"):
        trainer.add_frame(np.zeros((10, 48, 3), np.float32), camera.T_world_cam, camera.K)
    speck = np.zeros((36, 48, 3), np.float32)
    speck[5, 7, 1] = np.nan
    with pytest.raises(InputError, match="1 non-finite pixel"):
        trainer.add_frame(speck, camera.T_world_cam, camera.K)
    assert trainer.n_frames == 1


def test_extrinsic_refinement_starts_at_the_given_pose():
    trainer = NeRFTrainer(SMALL)
    camera = ring_cameras(2)[1]
    trainer.add_frame(np.zeros((36, 48, 3), np.float32), camera.T_world_cam, camera.K)
    np.testing.assert_allclose(trainer.refined_pose(0), camera.T_world_cam, atol=1e-6)
    R = so3_exp(torch.tensor([0.0, 0.0, np.pi / 2]))
    torch.testing.assert_close(R, torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), atol=1e-6, rtol=0)


def test_extrinsic_refinement_moves_no_camera_of_all_together(fitted):
    # Every camera drifting together moves the scene with it, which no image can tell: the loop's streamed
    # frames drifted ~1 cm so. Without the gauge held these frames' mean centre ends 0.9 mm off (measured).
    trainer, _, _ = fitted
    cameras = ring_cameras(24)
    refined = np.stack([trainer.refined_pose(i) for i in range(len(cameras))])
    given = np.stack([c.T_world_cam for c in cameras])
    assert np.abs(refined[:, :3, 3] - given[:, :3, 3]).max() > 1e-4  # each frame is refined ...
    assert np.linalg.norm((refined[:, :3, 3] - given[:, :3, 3]).mean(0)) < 1e-5  # ... none of all together
    turns = [Rotation.from_matrix(r[:3, :3] @ g[:3, :3].T).as_rotvec() for r, g in zip(refined, given, strict=True)]
    assert np.linalg.norm(np.mean(turns, 0)) < 1e-5


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_trainer_runs_on_cuda():
    trainer = NeRFTrainer(SMALL, device="cuda")
    camera = ring_cameras(2)[0]
    image, _ = render_view(camera)
    trainer.add_frame(image, camera.T_world_cam, camera.K)
    trainer.train(3)
    assert trainer.field.encoding.table.device.type == "cuda" and trainer.grid.values.device.type == "cuda"


def test_depth_at_the_paper_threshold_is_on_the_surface(fitted):
    """The bar the engine must reach (Evo-NeRF C.1 depth): most rays end within 2 cm of the surface, on the sphere
    as on the table (3 mm on the sphere measured; 4.7 cm with the table learned in the box)."""
    trainer, camera, (_, depth_gt) = fitted
    err = np.abs(trainer.render_depth(camera) - depth_gt)
    _, table_depth = render_view(camera, with_sphere=False)
    on_sphere = np.isfinite(depth_gt) & ~(np.abs(depth_gt - table_depth) < 1e-4)
    assert on_sphere.sum() > 100
    assert np.median(np.nan_to_num(err[np.isfinite(depth_gt)], nan=np.inf)) < 0.02
    assert np.median(np.nan_to_num(err[on_sphere], nan=np.inf)) < 0.02


def test_learned_background_shows_where_the_box_is_empty():
    """With no occupied cell every ray leaves the box: its colour is the learned background of its direction."""
    camera = ring_cameras(4)[0]
    trainer = NeRFTrainer(dataclasses.replace(SMALL, background="learned", table="learned"), seed=0)
    trainer.add_frame(render_view(camera)[0], camera.T_world_cam, camera.K)
    trainer.grid.occupied.zero_()
    out = trainer.render(camera)
    _, dirs = camera.pixel_rays()
    expected = trainer.field.background(torch.as_tensor(dirs, dtype=torch.float32)).detach().numpy()
    np.testing.assert_allclose(out["rgb"].reshape(-1, 3), expected, atol=1e-6)
    assert np.ptp(expected, axis=0).max() > 1e-3  # it depends on the direction, so the check means something
    assert np.isnan(out["depth"]).all()


def test_a_known_table_is_an_opaque_texture_with_free_space_below(monkeypatch):
    """With no density, a ray that reaches the table top ends there: its depth is the table's, its colour the table
    texture's at the point it meets (the same from any view) inside the scene box and the background past it, and a
    ray that looks up sees the background; the heightmap reads the bare table; training never asks the field about a
    point below the table, even where the occupancy grid would let it."""
    trainer = NeRFTrainer(dataclasses.replace(SMALL, background="learned", occupiable="box"), seed=0)
    with torch.no_grad():  # a texture that varies over the table, so the colour check means something
        trainer.field.table_texture.encoding.table.uniform_(-1.0, 1.0)
    trainer.grid.occupied.zero_()
    K = np.array([[40.0, 0, 32], [0, 40.0, 24], [0, 0, 1]])
    camera = Camera(K, look_at([0.1, 0.2, 0.3], [1.0, 0.6, 0.25]), 64, 48)  # the table, far past the box, the sky
    out = trainer.render(camera)
    o, d = camera.pixel_rays()
    down = d[:, 2] < 0
    t = np.where(down, -o[:, 2] / np.where(down, d[:, 2], -1.0), np.nan)
    hit = o + d * np.nan_to_num(t)[:, None]
    inside = down & (np.abs(hit[:, :2]) <= 1.0).all(-1)
    assert 100 < inside.sum() < down.sum() < d.shape[0]  # every case is in view
    z = camera.z_depth_of_ray_distance(t.reshape(48, 64))
    np.testing.assert_allclose(out["depth"], z, rtol=1e-5, equal_nan=True)
    with torch.no_grad():
        texture = trainer.field.table_texture(torch.as_tensor(hit[inside, :2], dtype=torch.float32)).numpy()
        background = trainer.field.background(torch.as_tensor(d, dtype=torch.float32)).numpy()
    rgb = out["rgb"].reshape(-1, 3)
    np.testing.assert_allclose(rgb[inside], texture, atol=1e-4)  # float32 hit points on a rough texture
    np.testing.assert_allclose(rgb[~inside], background[~inside], atol=1e-5)
    assert np.ptp(texture, axis=0).max() > 0.05
    spec = HeightmapSpec(16, 0.01)
    np.testing.assert_array_equal(trainer.render_heightmap(spec.pixel_centres_world()), 0.0)

    lowest = []
    forward = trainer.field.forward
    monkeypatch.setattr(
        trainer.field, "forward", lambda x, *a, **k: lowest.append(float(x[:, 2].min())) or forward(x, *a, **k)
    )
    ring = ring_cameras(2)[0]
    trainer.add_frame(render_view(ring)[0], ring.T_world_cam, ring.K)
    trainer.grid.occupied[:] = True  # every cell of the box, those below the table too
    trainer._train_step()
    assert lowest and min(lowest) >= -1e-6


def test_tv_points_are_drawn_only_while_tv_acts(monkeypatch):
    import evonerf.nerf.trainer as trainer_module

    drawn = []
    monkeypatch.setattr(trainer_module, "sample_tv_points", lambda *args: drawn.append(1))
    camera = ring_cameras(2)[0]
    for weight, start, expected in ((0.0, 0, 0), (15.0, 3, 2), (15.0, 0, 5)):
        trainer = NeRFTrainer(dataclasses.replace(SMALL, tv_weight=weight, tv_start_step=start), seed=0)
        trainer.add_frame(render_view(camera)[0], camera.T_world_cam, camera.K)
        drawn.clear()
        trainer.train(5)
        assert len(drawn) == expected, (weight, start)


def test_the_photometric_loss_turns_robust_after_the_grids_warm_up(monkeypatch):
    import evonerf.nerf.trainer as trainer_module

    deltas = []
    real_huber = trainer_module.huber
    monkeypatch.setattr(trainer_module, "huber", lambda p, t, delta: deltas.append(delta) or real_huber(p, t, delta))
    camera = ring_cameras(2)[0]
    config = dataclasses.replace(SMALL, grid_warmup_steps=3, huber_delta_warmup=0.1, huber_delta=0.01)
    trainer = NeRFTrainer(config, seed=0)
    trainer.add_frame(render_view(camera)[0], camera.T_world_cam, camera.K)
    trainer.train(5)
    assert deltas == [0.1, 0.1, 0.1, 0.01, 0.01]


def test_the_grid_prunes_no_cell_until_the_field_has_trained_on_it():
    camera = ring_cameras(2)[0]
    config = dataclasses.replace(SMALL, grid_open_steps=3, grid_update_every=1)
    trainer = NeRFTrainer(config, seed=0)
    trainer.add_frame(render_view(camera)[0], camera.T_world_cam, camera.K)
    grid = trainer.grid
    seen = grid.values != -1.0

    def by_the_rule():
        return seen & (grid.values > min(grid.threshold, float(grid.values[seen].mean())))

    for _ in range(3):  # each step's update is held open: every seen cell, though the rule would prune some
        trainer.train(1)
        assert torch.equal(grid.occupied, seen)
        assert not torch.equal(by_the_rule(), seen)
    trainer.train(2)  # then the grid's own rule
    assert torch.equal(grid.occupied, by_the_rule())
    assert grid.occupied.sum() < seen.sum()
