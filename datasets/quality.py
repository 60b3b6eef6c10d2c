"""Grasp quality: wrench resistance of a parallel-jaw grasp against gravity, and its robust average.

Dex-Net's definition: the jaws close onto the mesh; each contact contributes the edges of its
linearised friction cone (and, for soft fingers, torsion about its normal); the grasp resists if a
non-negative combination within the finger force limit cancels the object's weight. The robust
version averages that over grasp poses perturbed by Gaussian translation and rotation noise.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.optimize import nnls

from configs import InputError
from datasets.grasps import (
    GraspBatch,
    GraspConfig,
    ParallelJawGrasp,
    check_config,
    check_mesh,
    rotate_about,
)
from datasets.gripper import Gripper, close_jaws

__all__ = [
    "object_mass",
    "wrench_basis",
    "resists",
    "wrench_resistance",
    "wrench_resistance_batch",
    "robust_wrench_resistance",
    "robust_wrench_resistance_batch",
    "perturb",
]


def object_mass(mesh: trimesh.Trimesh, config: GraspConfig) -> float:
    """Mass of `mesh` (volume × density), kg; a clear error if it is not positive."""
    check_mesh(mesh)
    mass = float(mesh.volume) * config.density_kg_m3
    if not (math.isfinite(mass) and mass > 0):
        raise InputError(
            f"object mass must be positive, got {mass:.3g} kg (grasps.density_kg_m3 = "
            f"{config.density_kg_m3}, volume {mesh.volume:.3g} m³)"
        )
    return mass


def wrench_basis(points: np.ndarray, normals: np.ndarray, com: np.ndarray, config: GraspConfig) -> np.ndarray:
    """Contact wrench generators, one column per cone edge (and torsion sense), unit normal force each.

    Args:
        points: (M, 3) contact points.
        normals: (M, 3) outward surface normals there (contact forces push along −normal).
        com: (3,) centre of mass; torques are about it.
        config: friction coefficient, cone edges, soft-finger torsion.

    Returns:
        (M, 6, E) generators: force (3) and torque (3) rows, E = n_cone_edges (+ 2 with soft fingers).
    """
    mu = config.friction_coefficient
    inward = -np.asarray(normals, dtype=np.float64)
    helper = np.zeros_like(inward)
    helper[np.arange(len(inward)), np.argmin(np.abs(inward), axis=1)] = 1.0
    t1 = _cross(inward, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = _cross(inward, t1)
    r = np.asarray(points, dtype=np.float64) - com
    phi = 2 * math.pi * np.arange(config.n_cone_edges) / config.n_cone_edges
    c, s = mu * np.cos(phi), mu * np.sin(phi)
    # Linear in the edge direction: r × (n + c t1 + s t2) = r × n + c (r × t1) + s (r × t2).
    n_torque, t1_torque, t2_torque = _cross(r, inward), _cross(r, t1), _cross(r, t2)
    forces = inward[:, :, None] + c * t1[:, :, None] + s * t2[:, :, None]  # (M, 3, K)
    torques = n_torque[:, :, None] + c * t1_torque[:, :, None] + s * t2_torque[:, :, None]
    if config.soft_fingers:
        gamma = 2.0 / 3.0 * mu * config.soft_contact_radius_m
        twist = np.stack([n_torque + gamma * inward, n_torque - gamma * inward], axis=2)
        forces = np.concatenate([forces, np.repeat(inward[:, :, None], 2, axis=2)], axis=2)
        torques = np.concatenate([torques, twist], axis=2)
    return np.concatenate([forces, torques], axis=1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (M, 3) arrays (np.cross is slow on many short rows)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def resists(
    generators: np.ndarray,
    problem: np.ndarray,
    jaw: np.ndarray,
    n_problems: int,
    target: np.ndarray,
    force_limit: float,
    length_m: float,
    tolerance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Whether non-negative generator weights within the per-finger force limit reach each target wrench.

    Solves the NNLS feasibility problem [G 0; B I] [α; s] = [w; F; F], α, s ≥ 0, where B sums each
    jaw's weights (its normal force) and s are slacks: zero residual exactly when the wrench is
    reachable within the limit. Torque rows are divided by `length_m` so both kinds share units.

    Args:
        generators: (M, 6, E) generators of all contacts, from `wrench_basis`.
        problem: (M,) sorted index of the grasp each contact belongs to.
        jaw: (M,) 0 or 1, the jaw each contact belongs to.
        n_problems: number of grasps N; a grasp without contacts does not resist.
        target: (N, 6) or (6,) wrench the contacts must exert (force N, torque N·m).
        force_limit: F, largest normal force per finger, N.
        length_m: characteristic length of the object for torque scaling, metres.
        tolerance: residual, in newtons, below which the wrench counts as reached.

    Returns:
        resisted: (N,) bool, residual: (N,) float64 newtons (inf without contacts).
    """
    e = generators.shape[2]
    scaled = np.array(generators, dtype=np.float64)
    scaled[:, 3:] /= length_m
    b = np.zeros((n_problems, 8))
    b[:, :6] = np.broadcast_to(np.asarray(target, dtype=np.float64), (n_problems, 6))
    b[:, 3:6] /= length_m
    b[:, 6:] = force_limit
    starts = np.searchsorted(problem, np.arange(n_problems + 1))
    residual = np.full(n_problems, np.inf)
    for i in range(n_problems):
        s, t = starts[i], starts[i + 1]
        if s == t:
            continue
        k = (t - s) * e
        A = np.zeros((8, k + 2))
        A[:6, :k] = scaled[s:t].transpose(1, 0, 2).reshape(6, k)
        on_first = np.repeat(jaw[s:t] == 0, e)
        A[6, :k] = on_first
        A[7, :k] = ~on_first
        A[6, k] = A[7, k + 1] = 1.0
        residual[i] = nnls(A, b[i])[1]
    return residual <= tolerance, residual


def _targets(mesh: trimesh.Trimesh, config: GraspConfig, gravity_obj: np.ndarray | None):
    """Wrench the contacts must exert (6,), torque-scaling length, and the tolerance in newtons."""
    mass = object_mass(mesh, config)
    g = np.array([0.0, 0.0, -1.0]) if gravity_obj is None else np.asarray(gravity_obj, dtype=np.float64)
    if g.shape != (3,) or not np.isfinite(g).all() or np.linalg.norm(g) == 0:
        raise InputError(f"gravity direction must be a non-zero 3-vector, got {gravity_obj!r}")
    weight = mass * config.gravity_m_s2
    target = np.concatenate([-weight * g / np.linalg.norm(g), np.zeros(3)])
    com = np.asarray(mesh.center_mass, dtype=np.float64)
    length = float(np.linalg.norm(mesh.vertices - com, axis=1).max())
    return target, com, length, config.wrench_tolerance * weight


def wrench_resistance_batch(
    mesh: trimesh.Trimesh,
    grasps: GraspBatch,
    config: GraspConfig,
    gravity_obj: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) bool: whether each grasp of `grasps` (object frame) resists the object's weight.

    The jaws open to the nominal width plus margins (`Gripper.opening`) and close onto the mesh;
    a grasp whose jaws start inside the material, miss it or close below the stroke does not resist.
    """
    check_config(config)
    target, com, length, tol = _targets(mesh, config, gravity_obj)
    openings = Gripper(config.gripper).opening(grasps.widths)
    contacts = close_jaws(mesh, grasps.centers, grasps.axes, grasps.approaches, openings, config.gripper)
    ok = contacts.valid & (contacts.widths >= config.gripper.min_width_m - 1e-9)
    problem, jaw, probe = np.nonzero(contacts.touching & ok[:, None, None])
    generators = wrench_basis(contacts.points[problem, jaw, probe], contacts.normals[problem, jaw, probe], com, config)
    return resists(generators, problem, jaw, len(grasps), target, config.finger_force_limit_n, length, tol)[0]


def _check_grasp(grasp: ParallelJawGrasp) -> ParallelJawGrasp:
    if not isinstance(grasp, ParallelJawGrasp):
        raise InputError(f"grasp must be a ParallelJawGrasp, got {type(grasp).__name__}")
    return grasp


def wrench_resistance(
    mesh: trimesh.Trimesh, grasp: ParallelJawGrasp, config: GraspConfig, gravity_obj: np.ndarray | None = None
) -> bool:
    """Whether `grasp` (object frame) on `mesh` resists the object's weight along `gravity_obj` (default −z)."""
    g = _check_grasp(grasp)
    return bool(wrench_resistance_batch(mesh, GraspBatch.from_grasps([g]), config, gravity_obj)[0])


def perturb(grasps: GraspBatch, rng: np.random.Generator, config: GraspConfig, n_samples: int) -> GraspBatch:
    """`n_samples` noisy copies of each grasp, grasp-major: (N · S) grasps, nominal widths kept.

    Translation noise N(0, σ_t) per axis; rotation of axis and approach by a rotation vector with
    N(0, σ_r) components.
    """
    n = len(grasps)
    dt = rng.normal(0.0, config.sigma_translation_m, (n * n_samples, 3))
    rotvec = rng.normal(0.0, config.sigma_rotation_rad, (n * n_samples, 3))
    angle = np.linalg.norm(rotvec, axis=1)
    k = np.where(angle[:, None] > 0, rotvec / np.maximum(angle, 1e-300)[:, None], np.array([1.0, 0.0, 0.0]))
    axes = rotate_about(np.repeat(grasps.axes, n_samples, axis=0), k, angle)
    approaches = rotate_about(np.repeat(grasps.approaches, n_samples, axis=0), k, angle)
    return GraspBatch(
        np.repeat(grasps.centers, n_samples, axis=0) + dt, axes, approaches, np.repeat(grasps.widths, n_samples)
    )


def robust_wrench_resistance_batch(
    mesh: trimesh.Trimesh,
    grasps: GraspBatch,
    rng: np.random.Generator,
    config: GraspConfig,
    gravity_obj: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) float64 success probabilities: wrench resistance averaged over `n_robust_samples` perturbations."""
    check_config(config)
    if len(grasps) == 0:
        return np.zeros(0)
    s = config.n_robust_samples
    ok = wrench_resistance_batch(mesh, perturb(grasps, rng, config, s), config, gravity_obj)
    return ok.reshape(len(grasps), s).mean(axis=1)


def robust_wrench_resistance(
    mesh: trimesh.Trimesh,
    grasp: ParallelJawGrasp,
    rng: np.random.Generator,
    config: GraspConfig,
    gravity_obj: np.ndarray | None = None,
) -> float:
    """Success probability in [0, 1] of `grasp` on `mesh`: Evo-NeRF B's robust wrench resistance."""
    return float(
        robust_wrench_resistance_batch(mesh, GraspBatch.from_grasps([_check_grasp(grasp)]), rng, config, gravity_obj)[0]
    )
