import filecmp

import numpy as np
import pytest
import trimesh

from datasets.capture import capture_scene
from datasets.render import RenderConfig, SceneRenderer, finite_pixels, sample_look
from datasets.scene import SceneConfig, compose_scene
from datasets.trajectory import TrajectoryConfig, capture_poses, intrinsics
from evonerf.camera import Camera, read_capture

TINY_TRAJECTORY = TrajectoryConfig(n_views=3, width_px=64, height_px=36)
TINY_RENDER = RenderConfig(spp=4, texture_px=64)


@pytest.fixture(scope="module")
def rendered():
    rng = np.random.default_rng(0)
    scene = compose_scene(SceneConfig(), rng, n_objects=3)
    look = sample_look(scene, TINY_RENDER, rng)
    K = intrinsics(TINY_TRAJECTORY)
    cameras = [Camera(K, T, 64, 36) for T in capture_poses(TINY_TRAJECTORY)]
    renderer = SceneRenderer(scene, look, TINY_RENDER)
    return scene, [renderer.render(c, i) for i, c in enumerate(cameras)]


def _ray_cast(scene, camera, table_half_m):
    """z-depth and object id per pixel centre, by embree ray casts against the scene meshes."""
    table = trimesh.Trimesh(
        [
            [-table_half_m, -table_half_m, 0],
            [table_half_m, -table_half_m, 0],
            [table_half_m, table_half_m, 0],
            [-table_half_m, table_half_m, 0],
        ],
        [[0, 1, 2], [0, 2, 3]],
    )
    meshes = [table] + scene.world_meshes()
    everything = trimesh.util.concatenate(meshes)
    owner = np.concatenate([np.full(len(m.faces), i) for i, m in enumerate(meshes)])
    origins, directions = camera.pixel_rays()
    locations, rays, faces = everything.ray.intersects_location(origins, directions, multiple_hits=False)
    distance = np.full(len(origins), np.nan)
    distance[rays] = np.linalg.norm(locations - origins[rays], axis=1)
    ids = np.zeros(len(origins), dtype=np.int64)
    ids[rays] = owner[faces]
    shape = (camera.height, camera.width)
    return camera.z_depth_of_ray_distance(distance.reshape(shape)), ids.reshape(shape)


def test_rendered_depth_and_mask_agree_with_ray_casts(rendered):
    scene, views = rendered
    for view in views:
        depth, ids = _ray_cast(scene, view.camera, TINY_RENDER.table_size_m / 2)
        assert (view.mask > 0).sum() > 20  # the objects are in view
        assert np.mean(np.isfinite(depth) == np.isfinite(view.depth)) > 0.98  # the same rays escape
        both = np.isfinite(depth) & np.isfinite(view.depth)
        # Silhouette pixels may see different surfaces by a hair; the bulk agrees to 1 mm.
        assert np.mean(np.abs(depth[both] - view.depth[both]) < 1e-3) > 0.97
        assert np.mean(ids == view.mask) > 0.98


def test_objects_of_one_material_keep_their_own_ids_in_the_mask(rendered):
    """Mitsuba merges shapes of identical material unless told not to; the mask must still tell them apart."""
    scene, views = rendered
    clear = {"type": "glass", "roughness": 0.0, "scratch_seed": None}
    look = sample_look(scene, TINY_RENDER, np.random.default_rng(0))
    look.materials = {obj.object_id: dict(clear) for obj in scene.objects}
    cast = [_ray_cast(scene, v.camera, TINY_RENDER.table_size_m / 2)[1] for v in views]
    best = max(range(len(views)), key=lambda i: len(np.unique(cast[i])))
    mask = SceneRenderer(scene, look, TINY_RENDER).render(views[best].camera).mask
    assert len(np.unique(cast[best])) == 4  # the table and three objects in view
    assert np.mean(cast[best] == mask) > 0.98


def test_depth_is_nan_where_rays_escape(rendered):
    _, views = rendered
    depth = views[0].depth
    assert np.isnan(depth[0]).all()  # the sky above the far edge of the table at 15° elevation
    assert np.isfinite(depth[-1]).all()
    assert views[0].rgb.dtype == np.float32 and views[0].rgb.min() >= 0 and views[0].rgb.max() <= 1


def test_same_seed_gives_byte_identical_scene_folders(tmp_path):
    for name in ("a", "b"):
        capture_scene(tmp_path / name, 7, SceneConfig(), TINY_TRAJECTORY, TINY_RENDER, n_objects=2, progress=False)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert any(str(f).startswith("images/") for f in files)
    for f in files:
        if f.suffix == ".png" and f.name == "contact_sheet.png":
            continue  # matplotlib stamps its version in the PNG metadata, not the pixels we compare
        assert filecmp.cmp(tmp_path / "a" / f, tmp_path / "b" / f, shallow=False), f
    capture = read_capture(tmp_path / "a")
    assert len(capture.frames) == 3


def test_viewpoints_are_randomised_and_recorded_but_the_pose_error_is_not(tmp_path):
    capture_scene(tmp_path, 1, SceneConfig(), TINY_TRAJECTORY, TINY_RENDER, n_objects=1, progress=False)
    capture = read_capture(tmp_path)
    planned = capture_poses(TINY_TRAJECTORY)
    for frame, T_planned in zip(capture.frames, planned):
        jitter = np.abs(frame.T_world_cam[:3, 3] - T_planned[:3, 3])
        assert 0 < jitter.max() <= TINY_TRAJECTORY.jitter_translation_m + 1e-12
        T_true = np.asarray(frame.extra["T_world_cam_true"]) @ np.diag([1.0, -1, -1, 1])
        error = np.abs(T_true[:3, 3] - frame.T_world_cam[:3, 3])
        assert 0 < error.max() <= TINY_TRAJECTORY.pose_error_translation_m + 1e-12


@pytest.mark.skipif(
    not __import__("datasets.render", fromlist=["_llvm_works"])._llvm_works(),
    reason="Mitsuba's LLVM variant needs libLLVM >= 16",
)
def test_llvm_variant_agrees_with_scalar(rendered):
    scene, views = rendered
    rng = np.random.default_rng(0)
    compose_scene(SceneConfig(), rng, n_objects=3)
    look = sample_look(scene, TINY_RENDER, rng)
    camera = views[1].camera
    import dataclasses

    scalar = SceneRenderer(scene, look, TINY_RENDER).render(camera, 0)
    llvm = SceneRenderer(scene, look, dataclasses.replace(TINY_RENDER, variant="llvm_ad_rgb")).render(camera, 0)
    SceneRenderer(scene, look, TINY_RENDER)  # back to the scalar variant for the other tests
    assert np.array_equal(scalar.mask, llvm.mask)
    assert np.nanmax(np.abs(scalar.depth - llvm.depth)) < 1e-4


def test_a_render_never_hands_on_a_nan_pixel():
    rgb = np.tile(np.linspace(0.0, 1.0, 6, dtype=np.float32)[None, :, None], (5, 1, 3))  # a ramp along u
    broken = rgb.copy()
    broken[2, 2] = np.nan  # a lone NaN: the mean of its 8 neighbours, the ramp's value there
    broken[0:2, 4:6] = [np.inf, np.nan, 0.0]  # a 2×2 corner cluster: filled from the outside in
    fixed = finite_pixels(broken)
    assert np.isfinite(fixed).all()
    np.testing.assert_allclose(fixed[2, 2], rgb[2, 2], atol=1e-6)
    assert np.array_equal(fixed[3:], rgb[3:]) and 0.4 < fixed[0, 5, 0] < 1.0
    assert finite_pixels(rgb) is rgb  # a clean image passes untouched
