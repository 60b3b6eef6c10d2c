"""Parallel-jaw grasps on meshes: the grasp type, closing the jaws onto a mesh, antipodal sampling.

A grasp is a centre, a unit closing axis, a unit approach direction orthogonal to it and a width,
all in the object frame; its pose `T_obj_grasp` has x along the axis, z along the approach.
Sampling follows Dex-Net: surface points, the opposite contact along a direction in the friction
cone, both contacts inside their friction cones and within the stroke, then approach directions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh

from configs import InputError
from datasets.gripper import Gripper, GripperConfig, close_jaws
from datasets.heightmap import mesh_heightmap
from datasets.objects import MeshError
from datasets.scene import fcl_object
from radnet.hand import FitConfig, fit_top_down
from radnet.heightmap import HeightmapSpec

__all__ = [
    "GraspConfig",
    "ParallelJawGrasp",
    "GraspBatch",
    "check_config",
    "check_mesh",
    "rotate_about",
    "sample_antipodal",
    "sample_top_down",
]

_UNIT_TOL = 1e-6
_RAY_EPS = 1e-5


@dataclass
class GraspConfig:
    """Grasp labelling: gripper, antipodal sampling and robust wrench resistance."""

    gripper: GripperConfig = field(default_factory=GripperConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    """how a top-down grasp is fitted to a heightmap: the rule the top-down labels and every planner share"""
    n_stable_poses: int = 10
    """the most probable stable poses labelled per object — 10, Evo-NeRF B"""
    n_grasps_per_pose: int = 1000
    """grasps sampled per stable pose — 1000, Evo-NeRF B"""
    max_sampling_rounds: int = 10
    """candidate batches (4 × grasps per pose each) tried per pose before giving up — our choice"""
    approach_spread_rad: float = 0.2
    """approaches are drawn within ± this about the closing axis from the most top-down one, radians —
    our choice (π gives every approach around the axis)"""
    friction_coefficient: float = 0.5
    """Coulomb friction coefficient μ — 0.5, our choice for silicone pads on glass (Evo-NeRF B names none)"""
    n_cone_edges: int = 8
    """edges of the linearised friction cone — 8, as in Dex-Net's quality configs (Evo-NeRF B's [2])"""
    soft_fingers: bool = True
    """model torsional friction about each contact normal (soft-finger contacts) — as Dex-Net does"""
    soft_contact_radius_m: float = 0.005
    """radius of the finger pad contact patch; torsion limit = 2/3 μ r f_n — 5 mm, our choice"""
    density_kg_m3: float = 2500.0
    """object density for its mass, kg/m³ — 2500, soda-lime glass"""
    gravity_m_s2: float = 9.81
    """gravitational acceleration, m/s² — standard gravity"""
    finger_force_limit_n: float = 20.0
    """largest normal force per finger, newtons — 20 N, the ABB YuMi smart gripper's grip force"""
    wrench_tolerance: float = 1e-3
    """residual (relative to the object's weight) below which a wrench counts as resisted — 1e-3, our choice"""
    n_robust_samples: int = 10
    """perturbed grasp poses averaged into the success probability — 10, Evo-NeRF B"""
    sigma_translation_m: float = 0.003
    """std of the grasp position noise per axis, metres — 0.003 m, Evo-NeRF B"""
    sigma_rotation_rad: float = 0.003
    """std of the grasp rotation noise per axis (rotation vector), radians — 0.003 rad, Evo-NeRF B"""
    top_down_tolerance_rad: float = 0.2
    """a grasp is top-down if its approach is within this of world −z, radians — our choice"""
    min_quality: float = 0.5
    """a label of at least this robust quality counts as a grasp that holds: coverage counts objects with one,
    and the `label` planner plans only those — 0.5, the success threshold of Dex-Net 2.0's labels"""


@dataclass(frozen=True)
class ParallelJawGrasp:
    """One parallel-jaw grasp in the object frame."""

    center: np.ndarray
    """(3,) midpoint between the contacts, metres"""
    axis: np.ndarray
    """(3,) unit closing axis (grasp frame x)"""
    approach: np.ndarray
    """(3,) unit approach direction orthogonal to the axis (grasp frame z)"""
    width: float
    """distance between the contacts, metres"""

    def __post_init__(self):
        for name in ("center", "axis", "approach"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise InputError(f"grasp {name} must be 3 finite numbers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        for name in ("axis", "approach"):
            norm = float(np.linalg.norm(getattr(self, name)))
            if abs(norm - 1.0) > _UNIT_TOL:
                raise InputError(f"grasp {name} must be a unit vector, its norm is {norm:.6g}")
        if abs(float(self.axis @ self.approach)) > _UNIT_TOL:
            raise InputError(
                f"grasp approach must be orthogonal to the axis, their dot product is "
                f"{float(self.axis @ self.approach):.3g}"
            )
        if not (math.isfinite(self.width) and self.width >= 0):
            raise InputError(f"grasp width must be a non-negative number of metres, got {self.width!r}")
        object.__setattr__(self, "width", float(self.width))

    @property
    def T_obj_grasp(self) -> np.ndarray:
        """(4, 4) grasp pose: x = axis, y = approach × axis, z = approach, origin = centre."""
        T = np.eye(4)
        T[:3, 0] = self.axis
        T[:3, 1] = np.cross(self.approach, self.axis)
        T[:3, 2] = self.approach
        T[:3, 3] = self.center
        return T

    @classmethod
    def from_transform(cls, T_obj_grasp: np.ndarray, width: float) -> "ParallelJawGrasp":
        """The grasp of pose `T_obj_grasp` (4, 4) with jaws `width` metres apart."""
        T = np.asarray(T_obj_grasp, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError(f"T_obj_grasp must be a finite 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InputError("T_obj_grasp's rotation is not a proper rotation matrix")
        return cls(T[:3, 3], T[:3, 0], T[:3, 2], width)

    @property
    def contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """The two jaw contact points (3,), (3,): centre ∓ axis · width / 2."""
        return self.center - self.axis * self.width / 2, self.center + self.axis * self.width / 2


@dataclass
class GraspBatch:
    """N grasps as arrays (same fields and frames as `ParallelJawGrasp`)."""

    centers: np.ndarray
    """(N, 3) float64, metres"""
    axes: np.ndarray
    """(N, 3) float64 unit closing axes"""
    approaches: np.ndarray
    """(N, 3) float64 unit approach directions"""
    widths: np.ndarray
    """(N,) float64, metres"""

    def __len__(self) -> int:
        return len(self.widths)

    def __getitem__(self, index) -> "GraspBatch":
        return GraspBatch(self.centers[index], self.axes[index], self.approaches[index], self.widths[index])

    def grasp(self, i: int) -> ParallelJawGrasp:
        return ParallelJawGrasp(self.centers[i], self.axes[i], self.approaches[i], float(self.widths[i]))

    @classmethod
    def empty(cls) -> "GraspBatch":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))

    @classmethod
    def concatenate(cls, batches: list["GraspBatch"]) -> "GraspBatch":
        if not batches:
            return cls.empty()
        return cls(
            *(np.concatenate([getattr(b, f) for b in batches]) for f in ("centers", "axes", "approaches", "widths"))
        )

    @classmethod
    def from_grasps(cls, grasps: list[ParallelJawGrasp]) -> "GraspBatch":
        if not grasps:
            return cls.empty()
        return cls(
            np.stack([g.center for g in grasps]),
            np.stack([g.axis for g in grasps]),
            np.stack([g.approach for g in grasps]),
            np.array([g.width for g in grasps], dtype=np.float64),
        )

    def T_obj_grasp(self) -> np.ndarray:
        """(N, 4, 4) grasp poses."""
        T = np.zeros((len(self), 4, 4))
        T[:, :3, 0] = self.axes
        T[:, :3, 1] = np.cross(self.approaches, self.axes)
        T[:, :3, 2] = self.approaches
        T[:, :3, 3] = self.centers
        T[:, 3, 3] = 1.0
        return T

    def transformed(self, T_new_old: np.ndarray) -> "GraspBatch":
        """The same grasps expressed in another frame, given the (4, 4) pose of their frame in it."""
        R, t = np.asarray(T_new_old)[:3, :3], np.asarray(T_new_old)[:3, 3]
        return GraspBatch(self.centers @ R.T + t, self.axes @ R.T, self.approaches @ R.T, self.widths.copy())


def check_config(config: GraspConfig) -> GraspConfig:
    """`config` if its numbers make sense, else an InputError naming the field."""
    Gripper(config.gripper)
    if config.friction_coefficient < 0:
        raise InputError(f"grasps.friction_coefficient must be >= 0, got {config.friction_coefficient}")
    if config.n_cone_edges < 3:
        raise InputError(f"grasps.n_cone_edges must be >= 3, got {config.n_cone_edges}")
    if not config.finger_force_limit_n > 0:
        raise InputError(f"grasps.finger_force_limit_n must be positive, got {config.finger_force_limit_n}")
    if config.n_robust_samples < 1:
        raise InputError(f"grasps.n_robust_samples must be >= 1, got {config.n_robust_samples}")
    if config.sigma_translation_m < 0 or config.sigma_rotation_rad < 0:
        raise InputError("grasps.sigma_translation_m and grasps.sigma_rotation_rad must be >= 0")
    if config.soft_contact_radius_m < 0 or config.wrench_tolerance < 0:
        raise InputError("grasps.soft_contact_radius_m and grasps.wrench_tolerance must be >= 0")
    return config


def check_mesh(mesh: trimesh.Trimesh, name: str = "mesh") -> trimesh.Trimesh:
    """`mesh` if grasps on it are defined (a watertight triangle mesh enclosing volume), else a MeshError."""
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"{name} must be a trimesh.Trimesh with triangles, got {type(mesh).__name__}")
    if not mesh.is_watertight:
        raise MeshError(f"{name} is not watertight (it has holes), so its contacts and mass are undefined")
    if not mesh.volume > 0:
        raise MeshError(f"{name} encloses no volume ({mesh.volume:.3g} m³); are its normals inward?")
    return mesh


def rotate_about(v: np.ndarray, k: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors `v` (N, 3) about unit axes `k` (N, 3) by `angle` (N,) radians (Rodrigues)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(k, v) * s + k * np.sum(k * v, axis=1, keepdims=True) * (1 - c)


def _perpendicular(a: np.ndarray) -> np.ndarray:
    """A unit vector orthogonal to each unit row of `a` (N, 3)."""
    helper = np.zeros_like(a)
    helper[np.arange(len(a)), np.argmin(np.abs(a), axis=1)] = 1.0
    p = np.cross(a, helper)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def _sample_surface(mesh: trimesh.Trimesh, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """`count` points uniform on the surface and their face normals, (count, 3) each."""
    areas = mesh.area_faces
    faces = rng.choice(len(areas), size=count, p=areas / areas.sum())
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    tri = mesh.triangles[faces]
    points = (1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1] + (r1 * r2)[:, None] * tri[:, 2]
    return points, mesh.face_normals[faces]


def _antipodal_candidates(mesh: trimesh.Trimesh, count: int, rng: np.random.Generator, config: GraspConfig):
    """Contact pairs from `count` surface samples that pass the friction-cone and stroke tests."""
    cos_cone = math.cos(math.atan(config.friction_coefficient))
    p1, n1 = _sample_surface(mesh, count, rng)
    # Closing axis uniform in the friction cone about the inward normal at the first contact.
    cos_t = rng.uniform(cos_cone, 1.0, count)
    phi = rng.uniform(0.0, 2 * math.pi, count)
    inward = -n1
    u = _perpendicular(inward)
    v = np.cross(inward, u)
    sin_t = np.sqrt(1 - cos_t**2)[:, None]
    axes = inward * cos_t[:, None] + sin_t * (u * np.cos(phi)[:, None] + v * np.sin(phi)[:, None])
    tri, ray, loc = mesh.ray.intersects_id(p1 + axes * _RAY_EPS, axes, multiple_hits=False, return_locations=True)
    keep = np.zeros(count, dtype=bool)
    p2 = np.full((count, 3), np.nan)
    p2[ray] = loc
    n2 = np.zeros((count, 3))
    n2[ray] = mesh.face_normals[tri]
    keep[ray] = True
    width = np.linalg.norm(p2 - p1, axis=1)
    g = config.gripper
    keep &= np.einsum("ij,ij->i", n2, axes) >= cos_cone  # exit face: −axis within its inward cone
    keep &= np.einsum("ij,ij->i", inward, axes) >= cos_cone - 1e-12
    keep &= (width >= g.min_width_m) & (width <= g.max_width_m)
    keep &= np.isfinite(width)
    return p1[keep], p2[keep], axes[keep], width[keep]


def _approaches(axes: np.ndarray, down_obj: np.ndarray, rng: np.random.Generator, spread: float) -> np.ndarray:
    """Approach directions ⊥ `axes`: the most top-down one, turned about the axis by U(±spread)."""
    d = down_obj[None, :] - axes * (axes @ down_obj)[:, None]
    norm = np.linalg.norm(d, axis=1)
    degenerate = norm < 1e-6
    d[~degenerate] /= norm[~degenerate, None]
    if degenerate.any():
        d[degenerate] = _perpendicular(axes[degenerate])
    approach = rotate_about(d, axes, rng.uniform(-spread, spread, len(axes)))
    approach -= axes * np.sum(approach * axes, axis=1, keepdims=True)
    return approach / np.linalg.norm(approach, axis=1, keepdims=True)


def sample_antipodal(
    mesh: trimesh.Trimesh,
    n: int,
    rng: np.random.Generator,
    config: GraspConfig,
    T_table_obj: np.ndarray | None = None,
) -> GraspBatch:
    """Up to `n` antipodal grasps on `mesh` resting at `T_table_obj`, reachable without collisions.

    Kept grasps come from contact pairs inside each other's friction cones and within the stroke; their
    pads close onto the mesh from outside (`close_jaws`: centre and width are where the pads stop), and
    the open gripper clears the object itself and the table at the grasp pose and along its approach.

    Args:
        mesh: watertight object mesh, object frame.
        n: grasps wanted.
        rng: the only source of randomness.
        config: sampling and gripper parameters.
        T_table_obj: (4, 4) pose of the object on the table (z = 0); identity (the mesh as it stands) if None.

    Returns:
        GraspBatch of at most `n` grasps in the object frame (fewer if `max_sampling_rounds` run out).
    """
    check_mesh(mesh)
    check_config(config)
    if n < 0:
        raise InputError(f"number of grasps must be >= 0, got {n}")
    T = np.eye(4) if T_table_obj is None else np.asarray(T_table_obj, dtype=np.float64)
    down_obj = T[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    gripper = Gripper(config.gripper)
    self_fcl, self_bounds = [fcl_object(mesh)], [mesh.bounds]
    approach_m = config.gripper.approach_distance_m
    found: list[GraspBatch] = []
    total = 0
    for _ in range(config.max_sampling_rounds):
        if total >= n:
            break
        p1, p2, axes, widths = _antipodal_candidates(mesh, max(4 * n, 256), rng, config)
        centers = (p1 + p2) / 2
        approaches = _approaches(axes, down_obj, rng, config.approach_spread_rad)
        contacts = close_jaws(mesh, centers, axes, approaches, gripper.opening(widths), config.gripper)
        # Tilted or curved pads touch first at their edges: the label is the midpoint and the opening
        # of the pads where they stop, not of the sampled contact pair.
        ok = contacts.valid & (contacts.widths >= config.gripper.min_width_m)
        shift = np.zeros(len(ok))
        shift[ok] = (contacts.travel[ok, 0] - contacts.travel[ok, 1]) / 2
        batch = GraspBatch(centers + axes * shift[:, None], axes, approaches, np.where(ok, contacts.widths, 0.0))[ok]
        T_table_grasp = T @ batch.T_obj_grasp()
        open_w = gripper.opening(batch.widths)
        clear = ~gripper.below_table(T_table_grasp, open_w, approach_m)
        idx = np.nonzero(clear)[0]
        hit = gripper.collides(batch.T_obj_grasp()[idx], open_w[idx], self_fcl, self_bounds, approach_m)
        clear[idx[hit]] = False
        batch = batch[clear]
        found.append(batch)
        total += len(batch)
    return GraspBatch.concatenate(found)[:n]


def sample_top_down(
    mesh: trimesh.Trimesh,
    n: int,
    rng: np.random.Generator,
    config: GraspConfig,
    metres_per_px: float,
    T_table_obj: np.ndarray | None = None,
) -> GraspBatch:
    """Up to `n` vertical grasps on `mesh` resting at `T_table_obj`, labelled as they will be executed.

    Candidate locations (object pixels of the object's ground-truth heightmap at `metres_per_px`, jittered
    within the pixel) and closing angles (uniform in [0, π)) are fitted to that heightmap by
    `radnet.hand.fit_top_down`, the rule every planner executes through, which gives the centre, the height
    and the opening. The full fingers then close onto the mesh (`close_jaws`); kept grasps touch it with both
    fingers and the open hand clears the object and the table along its vertical approach.

    Returns:
        GraspBatch in the object frame, approach = the table's −z, centre the contacts' midpoint at the fitted
        height, width the distance between the contacts.
    """
    check_mesh(mesh)
    check_config(config)
    if n < 0 or not metres_per_px > 0:
        raise InputError(f"need n >= 0 grasps and metres_per_px > 0, got {n} and {metres_per_px}")
    T = np.eye(4) if T_table_obj is None else np.asarray(T_table_obj, dtype=np.float64)
    placed = mesh.copy().apply_transform(T)
    g, gripper = config.gripper, Gripper(config.gripper)
    lo, hi = placed.bounds
    reach = g.max_width_m + g.open_margin_m + g.finger_thickness_m + g.palm_width_m / 2
    size = int(math.ceil((max(hi[:2] - lo[:2]) + 2 * reach) / metres_per_px))
    spec = HeightmapSpec(size, metres_per_px, tuple((lo[:2] + hi[:2]) / 2))
    height = mesh_heightmap(placed, spec, ceiling_m=hi[2] + 0.01)
    vs, us = np.nonzero(height >= config.fit.table_clearance_m)
    self_fcl, self_bounds = [fcl_object(placed)], [placed.bounds]
    found: list[GraspBatch] = []
    total = 0
    for _ in range(config.max_sampling_rounds):
        if total >= n or not len(us):
            break
        pick = rng.integers(len(us), size=max(4 * n, 256))
        u = us[pick] + rng.uniform(-0.5, 0.5, len(pick))
        v = vs[pick] + rng.uniform(-0.5, 0.5, len(pick))
        fitted = fit_top_down(height, spec, u, v, rng.uniform(0.0, math.pi, len(pick)), g, config.fit)
        fitted = {k: getattr(fitted, k)[fitted.valid] for k in ("u", "v", "theta", "z", "opening")}
        x, y = spec.pixel_to_world(fitted["u"], fitted["v"])
        centers = np.stack([x, y, fitted["z"]], axis=1)
        axes = np.stack([np.cos(fitted["theta"]), np.sin(fitted["theta"]), np.zeros(len(x))], axis=1)
        approaches = np.tile([0.0, 0.0, -1.0], (len(x), 1))
        contacts = close_jaws(placed, centers, axes, approaches, fitted["opening"], g)
        ok = contacts.valid & (contacts.widths >= g.min_width_m)
        T_table_grasp = GraspBatch(centers, axes, approaches, fitted["opening"]).T_obj_grasp()
        ok &= ~gripper.below_table(T_table_grasp, fitted["opening"], g.approach_distance_m)
        idx = np.nonzero(ok)[0]
        hit = gripper.collides(T_table_grasp[idx], fitted["opening"][idx], self_fcl, self_bounds, g.approach_distance_m)
        ok[idx[hit]] = False
        # The label is where the fingers stop on the mesh: its centre the contacts' midpoint, its width theirs (the
        # hand, re-fitted there, opens as fitted; the object slides between the fingers until both touch).
        shift = np.zeros(len(ok))
        shift[ok] = (contacts.travel[ok, 0] - contacts.travel[ok, 1]) / 2
        batch = GraspBatch(centers + axes * shift[:, None], axes, approaches, np.where(ok, contacts.widths, 0.0))
        found.append(batch[ok])
        total += int(ok.sum())
    return GraspBatch.concatenate(found)[:n].transformed(np.linalg.inv(T))
