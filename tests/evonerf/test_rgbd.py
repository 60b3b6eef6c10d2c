"""The simulated RGB-D sensor: opaque surfaces read true, glass reads the table behind it or nothing."""

import math

import numpy as np
import pytest
import trimesh

from configs import InputError
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject
from evonerf.camera import Camera, look_at
from evonerf.rgbd import RGBDConfig, depth_to_heightmap, fuse_heightmaps, rgbd_depth, rgbd_heightmap
from radnet.heightmap import HeightmapSpec

BOX_XY, GLASS_XY = (0.05, 0.0), (-0.05, 0.0)
BOX_SIZE = (0.04, 0.04, 0.06)
CAMERA_Z = 0.5
SPEC = HeightmapSpec(48, 0.0045)
EXACT = RGBDConfig(p_missing=0.0, p_specular=0.0, noise_coefficient_per_m=0.0)


def _pose(x: float, y: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = (x, y)
    return T


@pytest.fixture(scope="module")
def tumbler() -> trimesh.Trimesh:
    return make_glassware("tumbler", np.random.default_rng(0))


@pytest.fixture(scope="module")
def scene(tumbler) -> Scene:
    box = trimesh.creation.box(extents=BOX_SIZE).apply_translation((0.0, 0.0, BOX_SIZE[2] / 2))
    return Scene(
        [
            SceneObject(1, "tape_dispenser", box, _pose(*BOX_XY)),  # an opaque kind
            SceneObject(2, "tumbler", tumbler, _pose(*GLASS_XY)),
        ]
    )


def _camera(eye=(0.0, 0.0, CAMERA_Z)) -> Camera:
    K = np.array([[220.0, 0.0, 80.0], [0.0, 220.0, 60.0], [0.0, 0.0, 1.0]])
    return Camera(K, look_at(np.asarray(eye), np.zeros(3)), 160, 120)


def _cells_within(xy, radius):
    x, y = SPEC.pixel_centres_world()
    return np.hypot(x - xy[0], y - xy[1]) < radius


def _glass_pixels(scene, camera):
    """(H, W) bool: pixels whose ray meets the tumbler before anything else (glass read as opaque)."""
    as_opaque = RGBDConfig(
        p_missing=0.0, p_specular=0.0, noise_coefficient_per_m=0.0, opaque_kinds=("tape_dispenser", "tumbler")
    )
    seen = rgbd_depth(scene, camera, as_opaque, np.random.default_rng(0))
    through = rgbd_depth(scene, camera, EXACT, np.random.default_rng(0))
    return ~np.isclose(seen, through)


def test_opaque_box_reads_its_top_and_the_table_reads_zero(scene):
    heightmap = depth_to_heightmap(rgbd_depth(scene, _camera(), EXACT, np.random.default_rng(0)), _camera(), SPEC)
    x, y = SPEC.pixel_centres_world()
    top = (np.abs(x - BOX_XY[0]) < 0.015) & (np.abs(y - BOX_XY[1]) < 0.015)
    np.testing.assert_allclose(heightmap[top], BOX_SIZE[2], atol=1e-5)
    table = ~_cells_within(BOX_XY, 0.05) & ~_cells_within(GLASS_XY, 0.08) & np.isfinite(heightmap)
    assert table.sum() > 100
    np.testing.assert_allclose(heightmap[table], 0.0, atol=1e-5)


def test_glass_reads_the_table_behind_it_when_nothing_is_missing(scene, tumbler):
    camera = _camera()
    heightmap = depth_to_heightmap(rgbd_depth(scene, camera, EXACT, np.random.default_rng(0)), camera, SPEC)
    under = _cells_within(GLASS_XY, 0.03)
    assert np.isfinite(heightmap[under]).all()
    np.testing.assert_allclose(heightmap[under], 0.0, atol=1e-5)  # a 9 cm tumbler is invisible
    assert tumbler.bounds[1, 2] > 0.07


def test_glass_reads_nothing_when_always_missing(scene):
    camera = _camera()
    config = RGBDConfig(p_missing=1.0, p_specular=0.0, noise_coefficient_per_m=0.0)
    depth = rgbd_depth(scene, camera, config, np.random.default_rng(0))
    glass = _glass_pixels(scene, camera)
    assert glass.sum() > 500
    assert np.isnan(depth[glass]).all() and np.isfinite(depth[~glass]).all()
    heightmap = depth_to_heightmap(depth, camera, SPEC)
    assert np.isnan(heightmap[_cells_within(GLASS_XY, 0.03)]).all()


def test_missing_fraction_and_specular_returns(scene, tumbler):
    camera = _camera()
    glass = _glass_pixels(scene, camera)
    half = rgbd_depth(scene, camera, RGBDConfig(p_missing=0.5, p_specular=0.0), np.random.default_rng(1))
    assert np.isnan(half[glass]).mean() == pytest.approx(0.5, abs=0.05)
    assert np.isfinite(half[~glass]).all()
    mirror = RGBDConfig(p_missing=1.0, p_specular=1.0, specular_angle_rad=math.pi / 2, noise_coefficient_per_m=0.0)
    seen = rgbd_depth(scene, camera, mirror, np.random.default_rng(1))
    assert np.isfinite(seen).all()  # every glass pixel is a specular return: glass read like an opaque object
    heightmap = depth_to_heightmap(seen, camera, SPEC)
    assert np.nanmax(heightmap[_cells_within(GLASS_XY, 0.05)]) == pytest.approx(tumbler.bounds[1, 2], abs=0.002)


def test_depth_noise_grows_as_z_squared():
    camera = _camera()
    config = RGBDConfig(noise_coefficient_per_m=0.01)
    depth = rgbd_depth(Scene([]), camera, config, np.random.default_rng(2))
    assert np.nanstd(depth - CAMERA_Z) == pytest.approx(0.01 * CAMERA_Z**2, rel=0.05)  # a flat table, z = 0.5 m
    again = rgbd_depth(Scene([]), camera, config, np.random.default_rng(2))
    np.testing.assert_array_equal(depth, again)


def test_fused_views_fill_the_shadows(scene):
    cameras = [_camera((0.15, 0.0, 0.45)), _camera((-0.15, 0.0, 0.45)), _camera((0.0, 0.15, 0.45))]
    singles = [depth_to_heightmap(rgbd_depth(scene, c, EXACT, np.random.default_rng(0)), c, SPEC) for c in cameras]
    fused = rgbd_heightmap(scene, cameras, SPEC, EXACT, np.random.default_rng(0))
    np.testing.assert_array_equal(fused, fuse_heightmaps(singles))
    assert np.isnan(fused).sum() < min(np.isnan(s).sum() for s in singles)
    np.testing.assert_allclose(fuse_heightmaps([np.array([[np.nan, 1.0]]), np.array([[np.nan, 2.0]])]), [[np.nan, 2.0]])


def test_bad_inputs_are_clear_errors(scene):
    camera = _camera()
    with pytest.raises(InputError, match="rng"):
        rgbd_depth(scene, camera, EXACT)
    with pytest.raises(InputError, match="p_missing"):
        rgbd_depth(scene, camera, RGBDConfig(p_missing=1.5), np.random.default_rng(0))
    with pytest.raises(InputError, match="shape"):
        depth_to_heightmap(np.zeros((10, 10), np.float32), camera, SPEC)
