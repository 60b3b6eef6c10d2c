"""Glass objects: procedural glassware in metres, and user meshes checked before use.

Every kind is a watertight solid with outward normals and a real wall thickness, standing upright on
z = 0 with its axis on z. `make_glassware(kind, rng)` samples one with realistic random dimensions.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh

from configs import InputError

__all__ = [
    "GLASSWARE_KINDS",
    "GLASS_KINDS",
    "OPAQUE_KINDS",
    "MeshError",
    "make_glassware",
    "load_mesh",
    "load_objects_dir",
    "MESH_SUFFIXES",
]

SECTIONS = 48
"""Facets around the axis of a procedural mesh: 7.5° each, below 1 mm chord error at 8 cm radius."""

AXIS_TOLERANCE_M = 1e-4
"""Profile points closer to the axis than this are on it: a ring of radius ≈ 0 would be a pinch."""

MESH_SUFFIXES = (".obj", ".stl", ".ply")
MAX_EXTENT_M = 0.4
"""A user mesh larger than this does not fit the ±0.2 m workspace (Evo-NeRF B)."""
MIN_EXTENT_M = 0.01
"""A user mesh smaller than this is likely in millimetres, or not an object a gripper can take."""


class MeshError(InputError):
    """A mesh that cannot be used (not watertight, wrong size, unreadable)."""


def _revolve(profile: list[tuple[float, float]], sections: int = SECTIONS) -> trimesh.Trimesh:
    """Revolve an (r, z) profile that runs from the axis at the bottom, outwards, up and back to the axis.

    That order (counter-clockwise in the r-z plane) gives outward normals and positive volume. Repeated
    points and interior points on (within AXIS_TOLERANCE_M of) the axis are dropped: they would pinch the
    surface and leave holes.
    """
    points = np.asarray(profile, dtype=np.float64)
    interior = np.arange(len(points))
    keep = (interior == 0) | (interior == len(points) - 1) | (points[:, 0] > AXIS_TOLERANCE_M)
    points = points[keep]
    fresh = np.r_[True, np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9]
    mesh = trimesh.creation.revolve(points[fresh], sections=sections)
    mesh.merge_vertices()
    return mesh


def _curve(r0: float, z0: float, r1: float, z1: float, n: int, power: float) -> list[tuple[float, float]]:
    """Points from (r0, z0) to (r1, z1), radius growing as s**power: a bowl-like wall."""
    s = np.linspace(0.0, 1.0, n)
    return [(r0 + (r1 - r0) * si**power, z0 + (z1 - z0) * si) for si in s]


def _wineglass(rng: np.random.Generator) -> trimesh.Trimesh:
    foot_r = rng.uniform(0.030, 0.040)
    foot_t = rng.uniform(0.004, 0.006)
    stem_r = rng.uniform(0.0035, 0.005)
    stem_h = rng.uniform(0.06, 0.09)
    bowl_h = rng.uniform(0.08, 0.11)
    rim_r = rng.uniform(0.032, 0.042)
    belly = rng.uniform(0.5, 0.8)  # exponent < 1: a rounder bowl
    wall = rng.uniform(0.0015, 0.0025)
    top = stem_h + bowl_h
    outer = _curve(stem_r, stem_h, rim_r, top, 14, belly)
    inner = _curve(0.0, stem_h + 3 * wall, rim_r - wall, top, 14, belly)[::-1]
    profile = [
        (0.0, 0.0),
        (foot_r, 0.0),
        (foot_r, foot_t),
        (stem_r, foot_t + 0.006),
        *outer,
        *inner[:-1],
        (0.0, inner[-1][1]),
    ]
    return _revolve(profile)


def _straight_glass(
    rng: np.random.Generator,
    height: tuple[float, float],
    radius: tuple[float, float],
    taper: tuple[float, float],
    base: tuple[float, float],
    wall: tuple[float, float],
) -> trimesh.Trimesh:
    h = rng.uniform(*height)
    top_r = rng.uniform(*radius)
    bottom_r = top_r * rng.uniform(*taper)
    base_t = rng.uniform(*base)
    w = rng.uniform(*wall)
    inner_bottom_r = bottom_r - w + (top_r - bottom_r) * base_t / h
    return _revolve([(0.0, 0.0), (bottom_r, 0.0), (top_r, h), (top_r - w, h), (inner_bottom_r, base_t), (0.0, base_t)])


def _tumbler(rng: np.random.Generator) -> trimesh.Trimesh:
    # A whiskey glass: short, wide, heavy base.
    return _straight_glass(rng, (0.075, 0.10), (0.035, 0.045), (0.9, 1.0), (0.010, 0.018), (0.003, 0.004))


def _tall_glass(rng: np.random.Generator) -> trimesh.Trimesh:
    return _straight_glass(rng, (0.13, 0.17), (0.030, 0.038), (0.85, 1.0), (0.006, 0.012), (0.002, 0.003))


def _plastic_cup(rng: np.random.Generator) -> trimesh.Trimesh:
    # Thin-walled and strongly tapered, like a disposable cup.
    return _straight_glass(rng, (0.09, 0.12), (0.040, 0.048), (0.65, 0.75), (0.0015, 0.002), (0.001, 0.0015))


def _bowl(rng: np.random.Generator, sections: int = SECTIONS) -> trimesh.Trimesh:
    rim_r = rng.uniform(0.055, 0.075)
    h = rng.uniform(0.045, 0.065)
    foot_r = rim_r * rng.uniform(0.45, 0.6)
    w = rng.uniform(0.003, 0.005)
    roundness = rng.uniform(0.4, 0.6)
    outer = _curve(foot_r, 0.0, rim_r, h, 12, roundness)
    inner = _curve(foot_r - w, w, rim_r - w, h, 12, roundness)[::-1]
    return _revolve([(0.0, 0.0), *outer, *inner, (0.0, w)], sections)


def _square_bowl(rng: np.random.Generator) -> trimesh.Trimesh:
    # Four sections make a square cross-section; the corners sit at the revolved radius.
    return _bowl(rng, sections=4)


def _lightbulb(rng: np.random.Generator) -> trimesh.Trimesh:
    bulb_r = rng.uniform(0.028, 0.033)
    neck_r = rng.uniform(0.012, 0.014)
    neck_h = rng.uniform(0.03, 0.04)
    w = rng.uniform(0.0008, 0.0012)
    angles = np.linspace(-np.arcsin(neck_r / bulb_r), np.pi, 24)[::-1]  # top of the bulb down to the neck

    def shell(offset: float) -> trimesh.Trimesh:
        r = bulb_r - offset
        centre_z = neck_h + bulb_r * np.cos(np.arcsin(neck_r / bulb_r))
        bulb = [(r * np.sin(a), centre_z - r * np.cos(a)) for a in angles]
        bulb = [(max(x, 0.0), z) for x, z in bulb]
        bottom = offset
        profile = [
            (0.0, bottom),
            (neck_r - offset, bottom),
            *[p for p in bulb[::-1] if p[1] > bottom],
            (0.0, centre_z + r),
        ]
        return _revolve(profile)

    outer, inner = shell(0.0), shell(w)
    inner.invert()  # the cavity: a second closed surface facing inwards
    return trimesh.util.concatenate([outer, inner])


def _tape_dispenser(rng: np.random.Generator) -> trimesh.Trimesh:
    # Out of distribution and opaque: a heavy block with a rounded top at one end.
    length, width, height = rng.uniform(0.12, 0.16), rng.uniform(0.05, 0.065), rng.uniform(0.06, 0.08)
    end_r = height * rng.uniform(0.45, 0.5)
    arc = np.linspace(0.0, np.pi / 2, 10)
    side = [
        (0.0, 0.0),
        (length, 0.0),
        *[(length - end_r + end_r * np.cos(a), height - end_r + end_r * np.sin(a)) for a in arc],
        (0.0, height * 0.6),
    ]
    # The side profile is convex, so the solid is the hull of that profile at both faces.
    xz = np.asarray(side)
    points = np.concatenate([np.insert(xz, 1, y, axis=1) for y in (-width / 2, width / 2)])
    mesh = trimesh.convex.convex_hull(points)
    mesh.apply_translation([-length / 2, 0.0, 0.0])
    return mesh


_MAKERS: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "wineglass": _wineglass,
    "tumbler": _tumbler,
    "tall_glass": _tall_glass,
    "plastic_cup": _plastic_cup,
    "bowl": _bowl,
    "square_bowl": _square_bowl,
    "lightbulb": _lightbulb,
    "tape_dispenser": _tape_dispenser,
}

GLASSWARE_KINDS: tuple[str, ...] = tuple(_MAKERS)
"""Every procedural kind, the glass ones first and the opaque out-of-distribution one last."""
OPAQUE_KINDS: tuple[str, ...] = ("tape_dispenser",)
GLASS_KINDS: tuple[str, ...] = tuple(k for k in GLASSWARE_KINDS if k not in OPAQUE_KINDS)


def make_glassware(kind: str, rng: np.random.Generator) -> trimesh.Trimesh:
    """A random instance of `kind`: watertight, outward normals, metres, resting upright on z = 0."""
    if kind not in _MAKERS:
        raise InputError(f"unknown glassware kind '{kind}'; kinds: {', '.join(GLASSWARE_KINDS)}")
    mesh = _MAKERS[kind](rng)
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0, 2]])
    mesh.metadata["kind"] = kind
    return mesh


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Read an OBJ/STL/PLY mesh in metres, fix its normals and check that a robot can grasp it.

    Raises:
        MeshError: naming the file, if it is unreadable, not watertight or of implausible size.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format (use {', '.join(MESH_SUFFIXES)})")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as error:  # trimesh raises many types for malformed files
        raise MeshError(f"{path}: cannot be read as a mesh ({error})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"{path}: contains no triangles")
    mesh.merge_vertices()
    if not mesh.is_watertight:
        raise MeshError(f"{path}: mesh is not watertight (it has holes), so its volume and grasps are undefined")
    trimesh.repair.fix_normals(mesh)
    if mesh.volume <= 0:
        raise MeshError(f"{path}: mesh encloses no volume")
    extent = float(mesh.extents.max())
    if not MIN_EXTENT_M <= extent <= MAX_EXTENT_M:
        raise MeshError(
            f"{path}: largest extent {extent:.4g} m is outside [{MIN_EXTENT_M}, {MAX_EXTENT_M}] m "
            "(meshes are read in metres; scale it first)"
        )
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0, 2]])
    mesh.metadata["kind"] = path.stem
    return mesh


def load_objects_dir(folder: str | Path) -> dict[str, trimesh.Trimesh]:
    """Every mesh in a folder (sorted by name), each checked by `load_mesh`."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MeshError(f"{folder}: not a folder of meshes")
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
    if not paths:
        raise MeshError(f"{folder}: contains no {'/'.join(MESH_SUFFIXES)} meshes")
    return {p.stem: load_mesh(p) for p in paths}
