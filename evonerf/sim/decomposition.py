"""Convex decomposition of object meshes with pybullet's V-HACD, cached on disk, and their mass.

A concave glass (a tumbler's cavity) cannot be one convex hull in bullet; V-HACD splits it into
convex parts, written as one OBJ with an `o` block a part, which `createCollisionShape` loads as a
compound. Decompositions are keyed by the mesh's vertices, faces and the V-HACD settings.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import logging
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from configs import ConfigError
from datasets.objects import MeshError

__all__ = [
    "MassProperties",
    "mass_properties",
    "default_cache_dir",
    "mesh_key",
    "convex_decomposition",
    "read_parts",
    "shrinkwrap",
    "redirect_c_stdout",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MassProperties:
    """Mass and inertia of a solid mesh, in its own frame."""

    mass_kg: float
    centre_obj: np.ndarray
    """(3,) centre of mass in the object frame, metres"""
    R_obj_inertial: np.ndarray
    """(3, 3) principal axes of inertia as columns, in the object frame (a rotation)"""
    inertia_diagonal: np.ndarray
    """(3,) principal moments about the centre of mass, kg m²"""

    @property
    def T_obj_inertial(self) -> np.ndarray:
        """(4, 4) pose of the principal inertial frame in the object frame."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R_obj_inertial, self.centre_obj
        return T


def mass_properties(mesh: trimesh.Trimesh, density_kg_m3: float, name: str = "mesh") -> MassProperties:
    """Mass (volume × density), centre of mass and principal inertia of a watertight mesh.

    Raises:
        MeshError: the mesh is not watertight or encloses no volume (its mass is undefined).
    """
    if not density_kg_m3 > 0:
        raise ConfigError(f"sim.density_kg_m3 must be positive, got {density_kg_m3}")
    if not mesh.is_watertight:
        raise MeshError(f"{name}: mesh is not watertight, so its volume and mass are undefined")
    volume = float(mesh.volume)
    if not volume > 1e-12:
        raise MeshError(f"{name}: mesh encloses no volume ({volume:.3g} m³; inward normals or flat), mass would be 0")
    inertia = np.asarray(mesh.moment_inertia, dtype=np.float64) * density_kg_m3  # trimesh: unit density, about COM
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return MassProperties(
        volume * density_kg_m3, np.asarray(mesh.center_mass, dtype=np.float64), axes, np.maximum(moments, 1e-12)
    )


def default_cache_dir() -> Path:
    """$XDG_CACHE_HOME/evonerf/vhacd, or ~/.cache/evonerf/vhacd."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "evonerf" / "vhacd"


def mesh_key(mesh: trimesh.Trimesh, settings: dict) -> str:
    """A hex digest of the mesh's vertices and faces and the decomposition settings."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    digest.update(repr(sorted(settings.items())).encode())
    return digest.hexdigest()[:32]


_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def redirect_c_stdout(target: Path | str | int, fd: int = 1):
    """Send what C code writes to file descriptor `fd` (1: V-HACD's progress; 2: pybullet's banner) into the file
    `target`, or onto the descriptor `target` (2: a bench's native logs onto stderr, its stdout kept for JSON)."""
    (sys.stdout if fd == 1 else sys.stderr).flush()
    saved = os.dup(fd)
    with contextlib.ExitStack() as stack:
        sink = target if isinstance(target, int) else stack.enter_context(open(target, "ab")).fileno()
        os.dup2(sink, fd)
        try:
            yield
        finally:
            _LIBC.fflush(None)  # C stdio buffers what it prints; flushed later it would land on the real stream
            os.dup2(saved, fd)
            os.close(saved)


def read_parts(path: Path) -> list[np.ndarray]:
    """The vertices of each part (`o` block) of a V-HACD OBJ: list of (V_i, 3) float64."""
    parts: list[list[list[float]]] = []
    for line in Path(path).read_text().splitlines():
        if line.startswith("o "):
            parts.append([])
        elif line.startswith("v ") and parts:
            parts[-1].append([float(x) for x in line.split()[1:4]])
    return [np.asarray(p, dtype=np.float64) for p in parts if p]


def shrinkwrap(
    parts: list[np.ndarray], mesh: trimesh.Trimesh, spacing_m: float, tolerance_m: float
) -> list[np.ndarray]:
    """Replace each V-HACD part by the hull of the mesh's own surface points inside it.

    V-HACD's hulls come from voxels and stand a voxel or more off the surface (5 mm into a 3.5 mm
    tumbler wall at resolution 10 000); the hull of the surface points they enclose hugs the mesh.
    A part that encloses too few points to span a volume is kept as it is.

    Args:
        parts: vertices of each convex part, list of (V_i, 3).
        mesh: the mesh they approximate (same frame).
        spacing_m: surface points are sampled about this far apart (plus every mesh vertex).
        tolerance_m: points this far outside a part still count as inside it.
    """
    from scipy.spatial import ConvexHull, QhullError

    count = int(min(200_000, max(1000, mesh.area / spacing_m**2)))
    samples, _ = trimesh.sample.sample_surface(mesh, count, seed=0)
    points = np.concatenate([np.asarray(mesh.vertices, dtype=np.float64), samples])
    wrapped = []
    for part in parts:
        try:
            planes = ConvexHull(part).equations  # (F, 4): n·x + d <= 0 inside
            inside = points[np.all(points @ planes[:, :3].T + planes[:, 3] <= tolerance_m, axis=1)]
            hull = ConvexHull(inside)
        except (QhullError, ValueError):
            wrapped.append(part)  # flat or too few points: keep V-HACD's part
            continue
        wrapped.append(inside[hull.vertices] if hull.volume > 1e-9 else part)
    return wrapped


def _write_parts(parts: list[np.ndarray], path: Path) -> None:
    """Write convex parts as an OBJ of `o` blocks, each its hull's vertices and faces (what bullet reads)."""
    lines, offset = [], 1
    for i, part in enumerate(parts):
        hull = trimesh.convex.convex_hull(part)
        lines.append(f"o part_{i}")
        lines.extend(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in hull.vertices)
        lines.extend(f"f {a + offset} {b + offset} {c + offset}" for a, b, c in hull.faces)
        offset += len(hull.vertices)
    path.write_text("\n".join(lines) + "\n")


def convex_decomposition(
    mesh: trimesh.Trimesh,
    cache_dir: Path | str | None = None,
    resolution: int = 10000,
    concavity: float = 0.0025,
    max_vertices: int = 64,
    shrinkwrap_spacing_m: float = 0.0,
    name: str = "mesh",
) -> Path:
    """The OBJ file of `mesh`'s convex parts (object frame), computed with V-HACD once and cached.

    A convex mesh is written as its own single part without running V-HACD.

    Args:
        mesh: a watertight mesh, metres.
        cache_dir: folder of cached decompositions (created); None = `default_cache_dir()`.
        resolution, concavity, max_vertices: V-HACD's `resolution`, `concavity`, `maxNumVerticesPerCH`.
        shrinkwrap_spacing_m: if > 0, `shrinkwrap` the parts onto surface points this far apart.
        name: how errors name the mesh.

    Raises:
        MeshError: V-HACD wrote no parts for the mesh.
    """
    import pybullet  # vhacd is a module function; it touches no physics client

    if not 10000 <= resolution <= 16_000_000:
        raise ConfigError(f"sim.vhacd_resolution must be in [10000, 16000000] (V-HACD's range), got {resolution}")
    if not 4 <= max_vertices <= 1024:
        raise ConfigError(f"sim.vhacd_max_vertices must be in [4, 1024] (V-HACD's range), got {max_vertices}")
    settings = {
        "resolution": int(resolution),
        "concavity": float(concavity),
        "max_vertices": int(max_vertices),
        "shrinkwrap_spacing_m": float(shrinkwrap_spacing_m),
    }
    cache_dir = Path(cache_dir) if cache_dir else default_cache_dir()
    cache_dir.mkdir(parents=True, exist_ok=True)
    out = cache_dir / f"{mesh_key(mesh, settings)}.obj"
    if out.is_file():
        return out
    with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
        tmp_out = Path(tmp) / "parts.obj"
        if mesh.is_convex:
            obj = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)
            tmp_out.write_text("o part_0\n" + obj)
        else:
            tmp_in = Path(tmp) / "mesh.obj"
            tmp_in.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False))
            log.info("V-HACD of %s (%d faces) at resolution %d", name, len(mesh.faces), resolution)
            with redirect_c_stdout(Path(tmp) / "stdout.txt"):
                pybullet.vhacd(
                    str(tmp_in),
                    str(tmp_out),
                    str(Path(tmp) / "vhacd.log"),
                    resolution=int(resolution),
                    concavity=float(concavity),
                    maxNumVerticesPerCH=int(max_vertices),
                )
        if not tmp_out.is_file() or not read_parts(tmp_out):
            raise MeshError(f"{name}: V-HACD produced no convex parts (degenerate mesh?)")
        if shrinkwrap_spacing_m > 0 and not mesh.is_convex:
            parts = shrinkwrap(read_parts(tmp_out), mesh, shrinkwrap_spacing_m, tolerance_m=shrinkwrap_spacing_m)
            _write_parts(parts, tmp_out)
        os.replace(tmp_out, out)
    return out
