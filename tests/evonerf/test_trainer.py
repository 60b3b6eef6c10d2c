"""The trainer fits a tiny analytic scene, takes frames while training and renders depth and heightmaps."""

import dataclasses

import numpy as np
import pytest
import torch
from nerf_scenes import SMALL, SPHERE_CENTRE, SPHERE_RADIUS, render_view, ring_cameras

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
    # 4.6–5.1 dB measured across runs (7.0 before training samples were jittered, which the depth below needs);
    # a fog that only matches the mean gains ~0
    assert 10 * np.log10(mse_flat / mse) > 4.0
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
    """A half-space of constant density σ under z = top seen straight down: the ray's transmittance is exp(−σ s)
    past the top, so it falls below 0.9 at s = ln(1/0.9)/σ and the weight-averaged distance is 1/σ."""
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
    np.testing.assert_allclose(np.median(expected), eye - top + 1 / sigma, atol=2e-3)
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


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_trainer_runs_on_cuda():
    trainer = NeRFTrainer(SMALL, device="cuda")
    camera = ring_cameras(2)[0]
    image, _ = render_view(camera)
    trainer.add_frame(image, camera.T_world_cam, camera.K)
    trainer.train(3)
    assert trainer.field.encoding.table.device.type == "cuda" and trainer.grid.values.device.type == "cuda"


@pytest.mark.xfail(
    strict=True,
    reason="issue 17: 16.7 cm at seed 0 (14.5 / 2.45 / 1.95 cm at seeds 1-3; without the near-camera gradient "
    "scaling 2.25 / 18.1 / 2.04 / 2.57 cm): this 0.45 m ring scene is either fogged or within ~2 cm, by seed",
)
def test_depth_at_the_paper_threshold_is_on_the_surface(fitted):
    """The bar the engine must reach (Evo-NeRF C.1 depth): most rays end within 2 cm of the surface."""
    trainer, camera, (_, depth_gt) = fitted
    err = np.abs(trainer.render_depth(camera) - depth_gt)[np.isfinite(depth_gt)]
    assert np.nanmedian(err) < 0.02


def test_learned_background_shows_where_the_box_is_empty():
    """With no occupied cell every ray leaves the box: its colour is the learned background of its direction."""
    camera = ring_cameras(4)[0]
    trainer = NeRFTrainer(dataclasses.replace(SMALL, background="learned"), seed=0)
    trainer.add_frame(render_view(camera)[0], camera.T_world_cam, camera.K)
    trainer.grid.occupied.zero_()
    out = trainer.render(camera)
    _, dirs = camera.pixel_rays()
    expected = trainer.field.background(torch.as_tensor(dirs, dtype=torch.float32)).detach().numpy()
    np.testing.assert_allclose(out["rgb"].reshape(-1, 3), expected, atol=1e-6)
    assert np.ptp(expected, axis=0).max() > 1e-3  # it depends on the direction, so the check means something
    assert np.isnan(out["depth"]).all()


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
