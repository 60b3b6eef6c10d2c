"""Packed-sample rendering: analytic transmittance depth, weights, marching rules, camera rays."""

import math

import numpy as np
import pytest
import torch

from evonerf.camera import Camera, look_at
from evonerf.nerf.render import (
    accumulate_along_rays,
    depth_at_transmittance,
    march_rays,
    render_weights,
    step_boundaries,
)


def _uniform_samples(n_rays, n_steps, dt):
    t = torch.arange(n_steps, dtype=torch.float32) * dt
    t_starts = t.repeat(n_rays)
    return t_starts, t_starts + dt, torch.arange(n_rays).repeat_interleave(n_steps)


def test_depth_in_a_slab_of_known_density_is_analytic():
    # Ray 0 meets a slab of σ = 5 /m starting at 0.3 m, ray 1 a slab of σ = 50 /m at 0.55 m, ray 2 nothing.
    dt = 0.01
    t_starts, t_ends, ray_idx = _uniform_samples(3, 100, dt)
    sigmas = torch.zeros_like(t_starts)
    sigmas[(ray_idx == 0) & (t_starts >= 0.3 - 1e-6)] = 5.0
    sigmas[(ray_idx == 1) & (t_starts >= 0.55 - 1e-6)] = 50.0
    depth = depth_at_transmittance(t_starts, t_ends, sigmas, ray_idx, 3, threshold=0.9)
    assert depth[0].item() == pytest.approx(0.3 + math.log(1 / 0.9) / 5.0, abs=1e-5)
    assert depth[1].item() == pytest.approx(0.55 + math.log(1 / 0.9) / 50.0, abs=1e-5)
    assert math.isnan(depth[2].item())


def test_staged_depth_continues_from_the_incoming_transmittance():
    t_starts, t_ends, ray_idx = _uniform_samples(1, 10, 0.01)
    sigmas = torch.full_like(t_starts, 2.0)
    depth = depth_at_transmittance(t_starts, t_ends, sigmas, ray_idx, 1, 0.9, transmittance_init=torch.tensor([0.95]))
    assert depth[0].item() == pytest.approx(math.log(0.95 / 0.9) / 2.0, abs=1e-6)


def test_weights_sum_to_opacity_of_a_uniform_medium():
    t_starts, t_ends, ray_idx = _uniform_samples(2, 50, 0.02)
    sigmas = torch.where(ray_idx == 0, 1.0, 3.0)
    weights = render_weights(t_starts, t_ends, sigmas, ray_idx, 2)
    opacity = accumulate_along_rays(weights, ray_idx, 2)[:, 0]
    expected = 1 - torch.exp(-torch.tensor([1.0, 3.0]))
    torch.testing.assert_close(opacity, expected, atol=1e-5, rtol=1e-5)


def test_step_schedule_grows_by_the_cone_angle():
    b = step_boundaries(0.0, 3.0, 0.04, 0.005, 0.05).numpy()
    dt = np.diff(b)
    assert dt[0] == pytest.approx(0.005)
    mid = np.argmax(b[:-1] > 0.5)
    assert dt[mid] == pytest.approx(0.04 * b[mid], rel=1e-6)
    assert dt.max() == pytest.approx(0.05) and b[-1] >= 3.0


@pytest.mark.parametrize("occupied_fraction", [0.5, 0.03])
def test_numba_and_torch_marching_pick_the_same_samples(occupied_fraction):
    g = torch.Generator().manual_seed(0)
    occupied = torch.rand(16, 16, 16, generator=g) < occupied_fraction
    o = torch.rand(200, 3, generator=g) * 3.2 - 1.6  # inside the box and outside it: marches start where rays enter
    d = torch.nn.functional.normalize(torch.randn(200, 3, generator=g), dim=-1)
    b = step_boundaries(0.0, 7.0, 0.004, 0.0034, 0.05)
    lo = torch.tensor([-1.0, -1.0, -1.0])
    t_stop = torch.where(torch.rand(200, generator=g) < 0.5, torch.rand(200, generator=g) * 2, torch.inf)
    for window in ((0, None), (5, 400)):
        for stop in (None, t_stop):
            fast = march_rays(o, d, occupied, lo, 2.0, b, *window, t_stop=stop)
            ref = march_rays(o, d, occupied, lo, 2.0, b, *window, t_stop=stop, force_reference=True)
            assert fast[0].numel() > 100
            for a, r in zip(fast, ref, strict=True):
                assert torch.equal(a, r)


def test_marching_skips_empty_cells_and_stops_at_the_box():
    occupied = torch.zeros(4, 4, 4, dtype=torch.bool)
    occupied[2, 1, 1] = True  # the cell x in [0, 0.5) of a 2 m box centred on the origin
    o = torch.tensor([[-0.99, -0.25, -0.25]])
    d = torch.tensor([[1.0, 0.0, 0.0]])
    t_starts, t_ends, idx = march_rays(
        o, d, occupied, torch.tensor([-1.0, -1.0, -1.0]), 2.0, step_boundaries(0, 4, 0, 0.01, 0.01)
    )
    mids = 0.5 * (t_starts + t_ends) + o[0, 0]
    assert (mids >= 0.0).all() and (mids < 0.5).all() and mids.numel() >= 49


def test_a_pixel_ray_hits_the_point_that_projects_onto_it():
    K = np.array([[80.0, 0, 40], [0, 80.0, 30], [0, 0, 1]])
    camera = Camera(K, look_at(np.array([0.4, -0.3, 0.5]), np.zeros(3)), 80, 60)
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.1, 0.1, (20, 3))
    uv, z = camera.project(points)
    o, d = camera.rays(uv[:, 0], uv[:, 1])
    t = np.linalg.norm(points - o, axis=-1)
    np.testing.assert_allclose(o + d * t[:, None], points, atol=1e-9)
    # The trainer's ray formula (pixel centres at +0.5, unit directions) is the same one.
    o_all, d_all = camera.pixel_rays()
    np.testing.assert_allclose(d_all[80 + 21], camera.rays(np.array([21.5]), np.array([1.5]))[1][0])
