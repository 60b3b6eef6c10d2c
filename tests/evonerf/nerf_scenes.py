"""Tiny analytic scenes for the NeRF tests: a textured sphere on a checkered table, ray-cast exactly."""

from __future__ import annotations

import copy
import dataclasses
import functools

import numpy as np

from evonerf.camera import Camera, look_at
from evonerf.nerf.config import NeRFConfig

SPHERE_CENTRE = np.array([0.0, 0.0, 0.08])
SPHERE_RADIUS = 0.08
TABLE_HALF_M = 0.9


def shade(points: np.ndarray, on_sphere: np.ndarray) -> np.ndarray:
    """Colour (N, 3) of surface points: checkered table, a sphere striped by latitude and longitude."""
    checker = ((np.floor(points[:, 0] / 0.05) + np.floor(points[:, 1] / 0.05)) % 2)[:, None]
    table = 0.25 + 0.5 * checker * np.array([1.0, 0.8, 0.6])
    n = (points - SPHERE_CENTRE) / SPHERE_RADIUS
    sphere = np.stack(
        [0.5 + 0.4 * np.sin(6 * np.arctan2(n[:, 1], n[:, 0])), 0.5 + 0.4 * n[:, 2], 0.3 + 0 * n[:, 0]], -1
    )
    return np.where(on_sphere[:, None], sphere, table).clip(0, 1)


def render_view(camera: Camera, with_sphere: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Exact RGB (H, W, 3) and z-depth (H, W) of the scene (NaN where a ray misses everything).

    `with_sphere=False` renders the table after the sphere was taken away.
    """
    o, d = camera.pixel_rays()
    oc = o - SPHERE_CENTRE
    b = (oc * d).sum(-1)
    disc = b * b - ((oc * oc).sum(-1) - SPHERE_RADIUS**2)
    t_sphere = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    t_sphere = np.where((t_sphere > 0) & with_sphere, t_sphere, np.inf)
    t_table = np.where(d[:, 2] < -1e-9, -o[:, 2] / np.where(d[:, 2] < -1e-9, d[:, 2], -1.0), np.inf)
    edge = o + d * np.where(np.isfinite(t_table), t_table, 0.0)[:, None]
    t_table = np.where((np.abs(edge[:, :2]) < TABLE_HALF_M).all(-1), t_table, np.inf)
    t = np.minimum(t_sphere, t_table)
    hit = np.isfinite(t)
    points = o + d * np.where(hit, t, 0.0)[:, None]
    rgb = np.where(hit[:, None], shade(points, t_sphere < t_table), 0.0)
    distance = np.where(hit, t, np.nan).reshape(camera.height, camera.width)
    return rgb.reshape(camera.height, camera.width, 3).astype(np.float32), camera.z_depth_of_ray_distance(distance)


def ring_cameras(n: int, width: int = 48, height: int = 36, radius: float = 0.45) -> list[Camera]:
    """`n` cameras on two rings looking at the sphere, K from a 60° horizontal field of view."""
    f = 0.5 * width / np.tan(np.radians(30))
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]])
    cams = []
    for i in range(n):
        az = 2 * np.pi * i / n
        el = np.radians(50 if i % 2 else 70)
        eye = radius * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        cams.append(Camera(K, look_at(eye, SPHERE_CENTRE * 0.5), width, height))
    return cams


SMALL = dataclasses.replace(
    NeRFConfig(),
    grid_resolution=32,
    grid_warmup_steps=64,
    rays_per_batch=512,
    max_samples_per_batch=12288,
    tv_points=512,
    render_chunk_rays=2048,
    tv_weight=0.0,  # at the paper's 15/N the 300 steps of test_trainer end 6.5 cm off the surface, not 2.0 (measured)
    background="black",
)
"""The paper's NeRF with a tiny batch and grid: the tests' default trainer."""

COARSE = dataclasses.replace(
    NeRFConfig(),
    num_levels=6,
    log2_table_size=12,
    finest_resolution=128,
    grid_resolution=32,
    grid_warmup_steps=64,
    rays_per_batch=256,
    max_samples_per_batch=6144,
    tv_points=512,
    render_chunk_rays=2048,
    tv_weight=0.0,
    background="black",
)
"""A NeRF small enough to fit the sphere scene and re-learn it after a reset in a few seconds each."""


def add_views(trainer, cameras: list[Camera]):
    """Add each camera's exact view of the sphere scene to `trainer` as a frame; returns the trainer."""
    for camera in cameras:
        trainer.add_frame(render_view(camera)[0], camera.T_world_cam, camera.K)
    return trainer


@functools.cache
def _fitted_sphere():
    from evonerf.nerf.trainer import NeRFTrainer

    cameras = ring_cameras(24)
    trainer = add_views(NeRFTrainer(COARSE, seed=0), cameras[::2])
    trainer.train(150)
    return trainer, cameras[1::2]


def fitted_sphere_nerf():
    """A fresh copy of one `COARSE` NeRF of the sphere scene (150 steps on the even ring cameras, fitted once per
    test session), and the odd ring cameras, which have not been trained on."""
    trainer, new_cameras = _fitted_sphere()
    return copy.deepcopy(trainer), new_cameras
