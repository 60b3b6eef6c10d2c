"""The pybullet simulator: grasps that must lift, grasps that must miss, settling, caching, determinism."""

import dataclasses
import math
import os

import numpy as np
import pybullet
import pytest
import trimesh

from configs import ConfigError, InputError
from datasets.gripper import Gripper as HandGeometry
from datasets.gripper import GripperConfig
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject
from evonerf.sim import SimConfig, World, convex_decomposition
from evonerf.sim.decomposition import read_parts, redirect_c_stdout
from radnet.heightmap import TopDownGrasp

BOX_XY = (0.05, 0.02)
BOX_YAW = 0.3
BOX_SIZE = (0.04, 0.04, 0.08)


@pytest.fixture(scope="module")
def config(tmp_path_factory) -> SimConfig:
    return SimConfig(cache_dir=str(tmp_path_factory.mktemp("vhacd")))


def _pose(x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)


def _box() -> trimesh.Trimesh:
    """A 4 × 4 × 8 cm box standing on z = 0 in its own frame."""
    return trimesh.creation.box(extents=BOX_SIZE).apply_translation((0.0, 0.0, BOX_SIZE[2] / 2))


def _box_scene() -> Scene:
    return Scene([SceneObject(1, "box", _box(), _pose(*BOX_XY, BOX_YAW))])


def _tumbler() -> trimesh.Trimesh:
    return make_glassware("tumbler", np.random.default_rng(0))


def _box_grasp(offset_m: float = 0.0, turn: float = 0.0) -> TopDownGrasp:
    """A top-down grasp closing across the box's faces, shifted `offset_m` along the closing axis."""
    theta = BOX_YAW + turn
    x = BOX_XY[0] + offset_m * math.cos(theta)
    y = BOX_XY[1] + offset_m * math.sin(theta)
    return TopDownGrasp(x, y, 0.06, theta % math.pi, BOX_SIZE[0], 1.0)


@pytest.mark.parametrize("turn", [0.0, math.pi / 2])
def test_top_down_grasp_at_box_centre_lifts_and_removes_it(config, turn):
    with World.from_scene(_box_scene(), config) as world:
        outcome = world.execute_grasp(_box_grasp(turn=turn))
        assert outcome.success and outcome.reason == "success" and outcome.object_id == 1
        assert outcome.collided_with is None and outcome.collision_z_m is None
        assert outcome.closed_width_m == pytest.approx(BOX_SIZE[0], abs=0.002)  # the fingers stopped on the box
        assert world.object_poses() == {}
        assert outcome.sim_seconds > config.close_s + config.hold_s


@pytest.mark.parametrize("force_n", [10.0, 20.0, 40.0])
def test_the_hand_squeezes_a_held_box_with_the_configured_force(config, force_n):
    """The velocity motor alone stalls near 5 N whatever its limit; the squeeze must be what the labels assume."""
    dynamics = dataclasses.replace(config.gripper, finger_force_n=force_n)
    with World.from_scene(_box_scene(), dataclasses.replace(config, gripper=dynamics)) as world:
        box = world.bodies[1].uid
        T_world_grasp = _box_grasp().T_world_grasp()
        world.gripper.teleport(T_world_grasp, BOX_SIZE[0] + 0.01)
        world.gripper.close()
        world.step_for(config.close_s)
        assert world.gripper.squeezing
        np.testing.assert_allclose(world.gripper.finger_normal_forces(box), force_n, rtol=0.1)
        T_world_grasp[2, 3] += config.lift_height_m
        world.move_hand(T_world_grasp)
        world.step_for(config.hold_s)
        assert world.bodies[1].centre_world()[2] > BOX_SIZE[2] / 2 + 0.9 * config.lift_height_m
        np.testing.assert_allclose(world.gripper.finger_normal_forces(box), force_n, rtol=0.1)


def test_grasp_beside_box_closes_on_air_and_leaves_it(config):
    with World.from_scene(_box_scene(), config) as world:
        before = world.object_poses()[1]
        outcome = world.execute_grasp(_box_grasp(offset_m=0.06))
        assert not outcome.success and outcome.reason == "nothing_between_fingers" and outcome.object_id is None
        assert outcome.closed_width_m < 0.005  # the jaws met
        after = world.object_poses()[1]
        np.testing.assert_allclose(after[:3, 3], before[:3, 3], atol=1e-3)


def test_box_grasps_hold_anywhere_on_the_table(config):
    """Centre grasps lift and beside grasps miss for boxes at random poses and random pad heights."""
    rng = np.random.default_rng(0)
    for _ in range(6):
        x, y = rng.uniform(-0.2, 0.2, size=2)
        yaw, z = rng.uniform(-math.pi, math.pi), rng.uniform(0.05, 0.07)
        scene = Scene([SceneObject(1, "box", _box(), _pose(x, y, yaw))])
        for turn in (0.0, math.pi / 2):
            theta = (yaw + turn) % math.pi
            with World.from_scene(scene, config) as world:
                assert world.execute_grasp(TopDownGrasp(x, y, z, theta, 0.04, 1.0)).success
            beside = TopDownGrasp(x + 0.06 * math.cos(theta), y + 0.06 * math.sin(theta), z, theta, 0.04, 1.0)
            with World.from_scene(scene, config) as world:
                assert world.execute_grasp(beside).reason == "nothing_between_fingers"


def test_grasp_onto_box_top_is_a_collision(config):
    """A grasp turned 45° needs 5.7 cm across the box's diagonal, more than the 5 cm stroke: a finger lands on it."""
    with World.from_scene(_box_scene(), config) as world:
        outcome = world.execute_grasp(_box_grasp(turn=math.pi / 4))
        assert not outcome.success and outcome.reason == "approach_collision"
        assert outcome.collided_with == "object 1"  # what it met, and where: the box's top face
        assert outcome.collision_z_m == pytest.approx(BOX_SIZE[2], abs=0.003)
        assert 1 in world.object_poses()


def test_a_grasp_below_the_table_meets_the_table_on_the_approach(config):
    with World.from_scene(_box_scene(), config) as world:
        outcome = world.execute_grasp(TopDownGrasp(-0.15, -0.15, -0.01, 0.0, 0.02, 1.0))
    assert outcome.reason == "approach_collision" and outcome.collided_with == "table"
    assert outcome.collision_z_m == pytest.approx(0.0, abs=0.002)


def test_matrix_grasp_along_plus_z_matches_top_down_grasp(config):
    grasp = _box_grasp()
    with World.from_scene(_box_scene(), config) as a, World.from_scene(_box_scene(), config) as b:
        assert a.execute_grasp(grasp) == b.execute_grasp(grasp.T_world_grasp(), width_m=grasp.width)


def test_box_mass_is_volume_times_density(config):
    with World.from_scene(_box_scene(), config) as world:
        body = world.bodies[1]
        expected = np.prod(BOX_SIZE) * config.density_kg_m3  # 0.32 kg
        assert body.mass.mass_kg == pytest.approx(expected, rel=1e-6)
        assert world.client.getDynamicsInfo(body.uid, -1)[0] == pytest.approx(expected, rel=1e-6)
        np.testing.assert_allclose(body.mass.centre_obj, (0, 0, BOX_SIZE[2] / 2), atol=1e-9)


def test_objects_settle_on_the_table_without_sinking(config):
    tumbler = _tumbler()
    scene = Scene(
        [
            SceneObject(1, "box", _box(), _pose(*BOX_XY, BOX_YAW)),
            SceneObject(2, "tumbler", tumbler, _pose(-0.1, -0.05, 1.0)),
        ]
    )
    with World.from_scene(scene, config) as world:
        world.step_for(2.0)
        for object_id, T_world_obj in world.object_poses().items():
            obj = scene.objects[object_id - 1]
            z_lowest = (obj.mesh.vertices @ T_world_obj[:3, :3].T + T_world_obj[:3, 3])[:, 2].min()
            assert -1e-3 < z_lowest < 2e-3, (obj.kind, z_lowest)
            np.testing.assert_allclose(T_world_obj[:3, 3], obj.T_world_obj[:3, 3], atol=2e-3)
            assert T_world_obj[2, 2] > 0.999  # still upright


def test_rim_grasp_across_an_upright_tumbler_wall_lifts_it(config):
    tumbler = _tumbler()
    height = tumbler.bounds[1, 2]
    rim = np.linalg.norm(tumbler.vertices[tumbler.vertices[:, 2] > height - 1e-6, :2], axis=1)
    r_out, r_in = rim.max(), rim.min()
    scene = Scene([SceneObject(1, "tumbler", tumbler, _pose())])
    with World.from_scene(scene, config) as world:
        outcome = world.execute_grasp(TopDownGrasp((r_out + r_in) / 2, 0.0, height - 0.012, 0.0, r_out - r_in, 1.0))
        assert outcome.success and outcome.object_id == 1


def test_decomposition_is_cached_per_mesh(tmp_path, monkeypatch):
    calls = []
    vhacd = pybullet.vhacd
    monkeypatch.setattr(pybullet, "vhacd", lambda *a, **k: calls.append(a) or vhacd(*a, **k))
    tumbler = _tumbler()
    first = convex_decomposition(tumbler, tmp_path)
    mtime = first.stat().st_mtime_ns
    second = convex_decomposition(tumbler.copy(), tmp_path)
    assert first == second and second.stat().st_mtime_ns == mtime and len(calls) == 1
    parts = read_parts(first)
    assert len(parts) > 1  # a glass is concave: more than one convex part
    assert not any(trimesh.convex.convex_hull(p).contains([[0.0, 0.0, 0.05]])[0] for p in parts)  # the cavity is free
    other = convex_decomposition(make_glassware("tumbler", np.random.default_rng(1)), tmp_path)
    assert other != first and len(calls) == 2


def test_convex_mesh_needs_no_vhacd(tmp_path, monkeypatch):
    monkeypatch.setattr(pybullet, "vhacd", lambda *a, **k: pytest.fail("V-HACD called on a convex mesh"))
    assert len(read_parts(convex_decomposition(_box(), tmp_path))) == 1


def test_native_stdout_goes_where_it_is_sent_and_comes_back(tmp_path, capfd):
    with redirect_c_stdout(tmp_path / "native.txt"):
        os.write(1, b"into the file\n")
    with redirect_c_stdout(2):  # bench.depth: native logs onto stderr, stdout kept for its JSON
        os.write(1, b"onto stderr\n")
    os.write(1, b"back on stdout\n")
    out, err = capfd.readouterr()
    assert (tmp_path / "native.txt").read_text() == "into the file\n"
    assert out == "back on stdout\n" and err == "onto stderr\n"


def _tipping_grasp() -> TopDownGrasp:
    """Pads centred 2 mm below the box's top edge (12 mm of pad on it): a weak grip tips the box over on the lift."""
    grasp = _box_grasp()
    return TopDownGrasp(grasp.x, grasp.y, BOX_SIZE[2] - 0.002, grasp.theta, grasp.width, 1.0)


def test_knocked_over_object_stays_where_physics_leaves_it(config):
    weak = dataclasses.replace(config, gripper=dataclasses.replace(config.gripper, finger_force_n=5.0))
    with World.from_scene(_box_scene(), weak) as world:
        outcome = world.execute_grasp(_tipping_grasp())
        assert not outcome.success and outcome.reason == "not_lifted" and outcome.object_id == 1
        T_world_obj = world.object_poses()[1]
        assert abs(T_world_obj[2, 2]) < 0.1  # lying on a side
        z_lowest = (_box().vertices @ T_world_obj[:3, :3].T + T_world_obj[:3, 3])[:, 2].min()
        assert -1e-3 < z_lowest < 2e-3  # on the table, not in it
        linear, angular = world.client.getBaseVelocity(world.bodies[1].uid)
        assert np.linalg.norm(linear) < 0.01 and np.linalg.norm(angular) < 0.1  # at rest after the settling


def test_same_scene_and_grasp_give_the_same_outcome(config):
    scene = Scene(
        [
            SceneObject(1, "box", _box(), _pose(*BOX_XY, BOX_YAW)),
            SceneObject(2, "tumbler", _tumbler(), _pose(-0.1, -0.05, 1.0)),
        ]
    )
    grasps = [_tipping_grasp(), TopDownGrasp(-0.1, -0.05, 0.05, 0.4, 0.05, 1.0), _box_grasp(0.01)]
    results = []
    for _ in range(2):
        with World.from_scene(scene, config) as world:
            results.append(([world.execute_grasp(g) for g in grasps], world.object_poses()))
    (outcomes_a, poses_a), (outcomes_b, poses_b) = results
    assert outcomes_a == outcomes_b and poses_a.keys() == poses_b.keys()
    for object_id in poses_a:
        np.testing.assert_array_equal(poses_a[object_id], poses_b[object_id])


def test_sim_hand_has_the_labelling_gripper_geometry(config):
    geometry = GripperConfig(finger_length_m=0.05)
    extents, centres = HandGeometry(geometry).boxes(0.0)
    with World(config, geometry) as world:
        for link, (size, centre) in enumerate(zip(extents, centres, strict=True)):
            shape = world.client.getCollisionShapeData(world.gripper.uid, link - 1)[0]
            np.testing.assert_allclose(shape[3], size, atol=1e-9)
            np.testing.assert_allclose(shape[5], centre, atol=1e-9)


def test_broken_meshes_are_clear_input_errors(config):
    open_box = _box()
    open_box.update_faces(np.arange(len(open_box.faces)) > 0)
    inverted = _box()
    inverted.invert()
    with World(config) as world:
        with pytest.raises(InputError, match="object 1.*not watertight"):
            world.add(1, open_box, _pose())
        with pytest.raises(InputError, match="object 2.*no volume"):
            world.add(2, inverted, _pose())
        assert world.object_poses() == {}
    with World(SimConfig(cache_dir=config.cache_dir, density_kg_m3=0.0)) as world:
        with pytest.raises(ConfigError, match="density"):
            world.add(1, _box(), _pose())


def test_bad_grasps_are_clear_input_errors(config):
    with World.from_scene(_box_scene(), config) as world:
        with pytest.raises(InputError, match="needs its width"):
            world.execute_grasp(np.eye(4))
        with pytest.raises(InputError, match="finite"):
            world.execute_grasp(np.full((4, 4), np.nan), width_m=0.02)
        with pytest.raises(InputError, match="rigid"):
            world.execute_grasp(np.diag([2.0, 1.0, 1.0, 1.0]), width_m=0.02)
        with pytest.raises(InputError, match="width"):
            world.execute_grasp(_box_grasp(), width_m=-0.01)
