"""Grasp planners: known answers of the analytic planner on synthetic heightmaps, Rad-Net behind the protocol."""

import math

import numpy as np
import pytest

from configs import InputError
from datasets.grasps import GraspConfig
from datasets.heightmap import gt_heightmap
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject
from evonerf.config import Config
from evonerf.planners import AnalyticConfig, AnalyticPlanner, Planner, RadNetPlanner
from radnet.heightmap import HeightmapSpec

SPEC = HeightmapSpec(64, 0.0045, (0.01, -0.02))
BLOCK = dict(cx=0.03, cy=-0.03, length=0.10, width=0.03, yaw=math.radians(30), height=0.05)


def _block(cx, cy, length, width, yaw, height, spec=SPEC):
    """Heightmap of a box `length` (along yaw) × `width` × `height` on the table."""
    x, y = spec.pixel_centres_world()
    c, s = math.cos(yaw), math.sin(yaw)
    along = (x - cx) * c + (y - cy) * s
    across = -(x - cx) * s + (y - cy) * c
    inside = (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
    return np.where(inside, height, 0.0).astype(np.float32), inside


def _angle_error(a: float, b: float) -> float:
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


def test_grasps_across_the_short_side_of_a_rotated_block():
    heightmap, _ = _block(**BLOCK)
    grasps, scores = AnalyticPlanner().plan(heightmap, SPEC)
    assert grasps and isinstance(AnalyticPlanner(), Planner)
    best = grasps[0]
    assert _angle_error(best.theta, BLOCK["yaw"] + math.pi / 2) < math.radians(12)
    assert math.hypot(best.x - BLOCK["cx"], best.y - BLOCK["cy"]) < 0.01
    assert abs(best.width - BLOCK["width"]) < 0.006
    g, fit = GraspConfig().gripper, GraspConfig().fit
    levels = math.ceil(
        (BLOCK["height"] - g.finger_length_m + fit.clearance_m - fit.table_clearance_m) / fit.level_step_m
    )
    lowest_tip = fit.table_clearance_m + levels * fit.level_step_m  # the palm just clears the block's top
    assert best.z == pytest.approx(lowest_tip + g.pad_length_m / 2, abs=1e-9)
    assert 0 <= best.theta < math.pi
    assert np.all(np.diff(scores) <= 0) and np.all((scores > 0) & (scores <= 1))
    assert [g.confidence for g in grasps] == pytest.approx(scores.tolist())


def test_flat_or_unseen_table_gives_no_grasp():
    planner = AnalyticPlanner()
    for heightmap in (np.zeros(SPEC.shape, np.float32), np.full(SPEC.shape, np.nan, np.float32)):
        grasps, scores = planner.plan(heightmap, SPEC)
        assert grasps == [] and scores.shape == (0,)


def test_a_pillar_wider_than_the_stroke_is_not_grasped():
    pillar, _ = _block(0.0, 0.0, 0.07, 0.07, 0.3, 0.08)
    assert AnalyticPlanner().plan(pillar, SPEC)[0] == []
    block, inside = _block(**BLOCK)
    both = np.maximum(pillar, _block(-0.04, 0.05, 0.10, 0.035, 0.0, 0.05)[0])
    grasps, _ = AnalyticPlanner().plan(both, SPEC)
    assert grasps
    for g in grasps:  # every grasp is on the narrow block, closing across it (along y)
        assert abs(g.x + 0.04) < 0.05 and abs(g.y - 0.05) < 0.02
        assert _angle_error(g.theta, math.pi / 2) < math.radians(12)
        assert g.width <= AnalyticPlanner().grasps.gripper.max_width_m


def test_fingers_do_not_land_on_taller_neighbours():
    low, inside = _block(0.0, 0.0, 0.10, 0.04, 0.0, 0.04)
    walls = np.maximum(_block(0.0, 0.03, 0.12, 0.01, 0.0, 0.15)[0], _block(0.0, -0.03, 0.12, 0.01, 0.0, 0.15)[0])
    grasps, _ = AnalyticPlanner().plan(np.maximum(low, walls), SPEC)
    on_low = [g for g in grasps if abs(g.x) < 0.05 and abs(g.y) < 0.015]
    assert on_low == []  # the fingers would come down on the 15 cm walls 1 cm away
    assert grasps  # the thin walls themselves are grasped across their thickness
    assert all(g.width < 0.02 and g.z > 0.1 for g in grasps)


def test_nan_holes_like_nerf_depth():
    heightmap, inside = _block(**BLOCK)
    holes = np.random.default_rng(3).random(SPEC.shape) < 0.1
    heightmap[holes & ~inside] = np.nan  # unseen table around the object, as in NeRF depth
    grasps, _ = AnalyticPlanner().plan(heightmap, SPEC)
    assert grasps
    assert _angle_error(grasps[0].theta, BLOCK["yaw"] + math.pi / 2) < math.radians(12)
    assert math.hypot(grasps[0].x - BLOCK["cx"], grasps[0].y - BLOCK["cy"]) < 0.015


def test_unseen_ground_is_free_table_as_radnet_reads_it():
    heightmap, inside = _block(**BLOCK)
    heightmap[~inside] = np.nan  # nothing but the block was seen
    assert AnalyticPlanner().plan(heightmap, SPEC)[0]


def test_pinches_the_rim_of_a_tumbler_too_wide_for_the_stroke():
    mesh = make_glassware("tumbler", np.random.default_rng(0))
    T = np.eye(4)
    T[:3, 3] = (0.01, -0.02, 0.0)
    spec = HeightmapSpec(48, 0.0045, (0.01, -0.02))
    heightmap = gt_heightmap(Scene([SceneObject(1, "tumbler", mesh, T)]), spec)
    grasps, _ = AnalyticPlanner().plan(heightmap, spec)
    assert grasps
    rim_r = float(np.hypot(*mesh.vertices[:, :2].T).max())
    for g in grasps:
        radius = math.hypot(g.x - 0.01, g.y + 0.02)
        assert abs(radius - rim_r) < 0.006 and g.width < 0.02
        radial = math.atan2(g.y + 0.02, g.x - 0.01)
        assert _angle_error(g.theta, radial) < math.radians(15)
        top, gripper = mesh.bounds[1, 2], GraspConfig().gripper
        assert top - gripper.finger_length_m + gripper.pad_length_m / 2 < g.z < top  # palm clear, pads on the rim


def test_deterministic_with_subsampling():
    heightmap, _ = _block(**BLOCK)
    config = AnalyticConfig(max_candidates=300)
    a = AnalyticPlanner(config, seed=0).plan(heightmap, SPEC)
    b = AnalyticPlanner(config, seed=0).plan(heightmap.copy(), SPEC)
    planner = AnalyticPlanner(config, seed=0)
    c = planner.plan(heightmap, SPEC)
    d = planner.plan(heightmap, SPEC)
    assert a[0] and a[0] == b[0] == c[0] == d[0]
    assert AnalyticPlanner.from_config(Config()).plan(heightmap, SPEC)[0] == AnalyticPlanner().plan(heightmap, SPEC)[0]
    np.testing.assert_array_equal(a[1], b[1])


def test_bad_inputs_are_clear_errors():
    with pytest.raises(InputError, match="shape"):
        AnalyticPlanner().plan(np.zeros((10, 10), np.float32), SPEC)
    with pytest.raises(InputError, match="k must be"):
        AnalyticPlanner(k=0)
    with pytest.raises(InputError, match="n_angles"):
        AnalyticPlanner(AnalyticConfig(n_angles=0))


def test_radnet_planner_smoke():
    import radnet

    config = Config()
    config.planner.min_confidence = 0.0  # an untrained net is unsure of everything
    net = radnet.RadNet(config.radnet)
    planner = RadNetPlanner.from_config(net, config)
    assert isinstance(planner, Planner) and planner.net.exported
    spec = HeightmapSpec(64, 0.0045, (0.1, -0.05))
    heightmap, _ = _block(0.12, -0.04, 0.025, 0.025, 0.5, 0.06, spec)  # the hand fits it at any angle
    heightmap[:4] = np.nan
    grasps, scores = planner.plan(heightmap, spec)
    assert 1 <= len(grasps) <= config.planner.k
    assert np.all(np.diff(scores) <= 0) and np.all((scores >= 0) & (scores <= 1))
    x_lo, y_hi = spec.pixel_to_world(-0.5, -0.5)
    x_hi, y_lo = spec.pixel_to_world(spec.size_px - 0.5, spec.size_px - 0.5)
    for g in grasps:
        assert x_lo <= g.x <= x_hi and y_lo <= g.y <= y_hi and 0 <= g.theta < math.pi
    same = radnet.predict(planner.net, heightmap, spec.metres_per_px, k=config.planner.k, centre_xy=spec.centre_xy)
    assert sorted(same, key=lambda g: -g.confidence) == grasps
    assert planner.plan(np.zeros(spec.shape, np.float32), spec)[0] == []
    planner.min_confidence = max(g.confidence for g in grasps) + 1e-6  # more than it has for any
    assert planner.plan(heightmap, spec)[0] == []
