"""Wrench resistance on shapes whose answer is known: boxes, bars, spheres; and clear errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog
from shapes import DOWN, X, Y, Z, make_box

from configs import InputError
from datasets.grasps import GraspConfig, ParallelJawGrasp
from datasets.quality import (
    _targets,
    object_mass,
    resists,
    robust_wrench_resistance,
    wrench_basis,
    wrench_resistance,
)


@pytest.fixture
def config() -> GraspConfig:
    return GraspConfig()


@pytest.fixture
def cube() -> trimesh.Trimesh:
    return make_box((0.03, 0.03, 0.03), (0.0, 0.0, 0.015))


def test_box_through_centre_of_mass_resists_and_scores_one(cube, config):
    grasp = ParallelJawGrasp(np.array([0.0, 0.0, 0.015]), X, DOWN, 0.03)
    assert wrench_resistance(cube, grasp, config)
    assert robust_wrench_resistance(cube, grasp, np.random.default_rng(0), config) == 1.0


def test_same_grasp_without_friction_fails(cube, config):
    frictionless = dataclasses.replace(config, friction_coefficient=0.0)
    grasp = ParallelJawGrasp(np.array([0.0, 0.0, 0.015]), X, DOWN, 0.03)
    assert not wrench_resistance(cube, grasp, frictionless)
    assert robust_wrench_resistance(cube, grasp, np.random.default_rng(0), frictionless) == 0.0


def test_without_friction_a_vertical_squeeze_still_carries_the_weight(cube, config):
    # Gravity along the closing axis: the lower jaw's normal force alone holds the box.
    frictionless = dataclasses.replace(config, friction_coefficient=0.0)
    grasp = ParallelJawGrasp(np.array([0.0, 0.0, 0.015]), Z, X, 0.03)
    assert wrench_resistance(cube, grasp, frictionless)


def test_finger_force_limit_below_the_needed_squeeze_fails(cube, config):
    # Holding the weight m g by friction needs a normal force of about m g / (2 μ) per finger.
    weight = object_mass(cube, config) * config.gravity_m_s2
    grasp = ParallelJawGrasp(np.array([0.0, 0.0, 0.015]), X, DOWN, 0.03)
    weak = dataclasses.replace(config, finger_force_limit_n=0.5 * weight / (2 * config.friction_coefficient))
    strong = dataclasses.replace(config, finger_force_limit_n=2.0 * weight / (2 * config.friction_coefficient))
    assert not wrench_resistance(cube, grasp, weak)
    assert wrench_resistance(cube, grasp, strong)


def test_grasp_far_out_on_a_long_bar_scores_lower_than_at_its_centre(config):
    bar = make_box((0.3, 0.02, 0.02), (0.0, 0.0, 0.01))
    centre = ParallelJawGrasp(np.array([0.0, 0.0, 0.01]), Y, DOWN, 0.02)
    far = ParallelJawGrasp(np.array([0.13, 0.0, 0.01]), Y, DOWN, 0.02)
    q_centre = robust_wrench_resistance(bar, centre, np.random.default_rng(0), config)
    q_far = robust_wrench_resistance(bar, far, np.random.default_rng(0), config)
    assert q_centre == 1.0
    assert q_far < q_centre
    assert q_far == 0.0


@pytest.mark.parametrize("offset_m, expected", [(0.0, True), (0.012, False), (0.016, False)])
def test_sphere_grasp_resists_only_when_antipodal(offset_m, expected, config):
    # Point fingertips isolate the antipodal condition: the contact normals make asin(offset / r) with the
    # axis, inside the friction cone atan(0.5) = 26.6° only for the centred grasp.
    point_fingers = dataclasses.replace(config, gripper=dataclasses.replace(config.gripper, pad_points=1))
    r = 0.02
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=r)
    half = math.sqrt(r**2 - offset_m**2)
    grasp = ParallelJawGrasp(np.array([0.0, offset_m, 0.0]), X, DOWN, 2 * half)
    assert expected == (math.asin(offset_m / r) < math.atan(config.friction_coefficient))  # the known answer
    assert wrench_resistance(sphere, grasp, point_fingers) is expected


def test_gravity_direction_is_taken_in_the_object_frame(config):
    # The bar grasped far out fails under gravity along −z, but holds when gravity runs along the bar:
    # the weight then points through the grasp and exerts no torque about it, friction carries it.
    bar = make_box((0.3, 0.02, 0.02), (0.0, 0.0, 0.01))
    far = ParallelJawGrasp(np.array([0.13, 0.0, 0.01]), Y, DOWN, 0.02)
    assert not wrench_resistance(bar, far, config)
    assert wrench_resistance(bar, far, config, gravity_obj=-X)


def test_nnls_feasibility_agrees_with_a_linear_program(cube, config):
    """The NNLS-with-slacks test and an LP feasibility test reach the same verdicts."""
    rng = np.random.default_rng(1)
    _, com, length, _ = _targets(cube, config, None)
    ys = np.linspace(-0.01, 0.01, 3)
    pad = np.array([(0.0, y, z) for y in ys for z in ys]) + [0.0, 0.0, 0.015]
    problems, jaws, points, normals = [], [], [], []
    n = 40
    for i in range(n):  # each grasp: a random subset of the pad probes touches, at least one per jaw
        for jaw, (x, normal) in enumerate([(-0.015, -X), (0.015, X)]):
            touch = rng.random(len(pad)) < 0.5
            touch[rng.integers(len(pad))] = True
            problems += [i] * int(touch.sum())
            jaws += [jaw] * int(touch.sum())
            points.append(pad[touch] + [x, 0.0, 0.0])
            normals.append(np.tile(normal, (int(touch.sum()), 1)))
    problem, jaw = np.array(problems), np.array(jaws)
    generators = wrench_basis(np.concatenate(points), np.concatenate(normals), com, config)
    targets = np.concatenate([rng.normal(0, 2.0, (n, 3)), rng.normal(0, 0.05, (n, 3))], axis=1)
    limit = 10.0
    verdict, _ = resists(generators, problem, jaw, n, targets, limit, length, 1e-6)
    for i in range(n):
        mine = problem == i
        g = np.concatenate(list(generators[mine]), axis=1)  # (6, k·E)
        on_first = np.repeat(jaw[mine] == 0, generators.shape[2])
        a_ub = np.stack([on_first, ~on_first]).astype(float)
        lp = linprog(np.zeros(g.shape[1]), A_ub=a_ub, b_ub=[limit, limit], A_eq=g, b_eq=targets[i], bounds=(0, None))
        assert verdict[i] == (lp.status == 0), i
    assert 0 < verdict.sum() < n


def test_non_watertight_mesh_is_a_clear_error(config):
    box = make_box((0.03, 0.03, 0.03))
    box.update_faces(np.arange(len(box.faces)) != 0)
    grasp = ParallelJawGrasp(np.zeros(3), X, DOWN, 0.03)
    with pytest.raises(InputError, match="not watertight"):
        wrench_resistance(box, grasp, config)


def test_zero_mass_is_a_clear_error(cube, config):
    grasp = ParallelJawGrasp(np.array([0.0, 0.0, 0.015]), X, DOWN, 0.03)
    with pytest.raises(InputError, match="mass must be positive"):
        wrench_resistance(cube, grasp, dataclasses.replace(config, density_kg_m3=0.0))


def test_non_unit_axis_is_a_clear_error():
    with pytest.raises(InputError, match="axis must be a unit vector"):
        ParallelJawGrasp(np.zeros(3), 2 * X, DOWN, 0.03)
    with pytest.raises(InputError, match="orthogonal"):
        ParallelJawGrasp(np.zeros(3), X, (X + Z) / math.sqrt(2), 0.03)
    with pytest.raises(InputError, match="width"):
        ParallelJawGrasp(np.zeros(3), X, DOWN, -0.01)
