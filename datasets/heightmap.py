"""Ground-truth top-down heightmaps: one vertical ray per pixel centre, cast against the scene meshes."""

from __future__ import annotations

import numpy as np
import trimesh

from datasets.scene import Scene, resting_side
from radnet.heightmap import HeightmapSpec

__all__ = ["gt_heightmap", "mesh_heightmap", "footprint_error", "floater_fraction", "object_errors"]

FOOTPRINT_M = 0.002
"""a heightmap pixel whose true height exceeds this is on an object's footprint, metres"""
FLOATER_M = 0.01
"""a surface found more than this above the bare table is a floater, metres: a grasp net may take it for a glass"""
CREST_M = 0.01
"""footprint pixels within this of the object's highest true point are its crest (a rim, a lying glass's top), metres"""


def gt_heightmap(scene: Scene, spec: HeightmapSpec, ceiling_m: float = 0.35) -> np.ndarray:
    """Height above the table of the highest surface under each pixel centre, (H, W) float32 metres.

    Rays start at `ceiling_m` (the height above which NeRF depth ignores density, Evo-NeRF C.1) and
    point down; where they meet no object they meet the table, height 0.
    """
    meshes = trimesh.util.concatenate(scene.world_meshes()) if scene.objects else None
    return mesh_heightmap(meshes, spec, ceiling_m)


def mesh_heightmap(mesh_world: trimesh.Trimesh | None, spec: HeightmapSpec, ceiling_m: float = 0.35) -> np.ndarray:
    """`gt_heightmap` of one world-frame mesh (None: the bare table), (H, W) float32 metres."""
    x, y = spec.pixel_centres_world()
    heights = np.zeros(x.size, dtype=np.float64)
    if mesh_world is not None:
        meshes = mesh_world
        origins = np.stack([x.ravel(), y.ravel(), np.full(x.size, ceiling_m)], axis=1)
        directions = np.tile([0.0, 0.0, -1.0], (x.size, 1))
        locations, rays, _ = meshes.ray.intersects_location(origins, directions, multiple_hits=False)
        heights[rays] = np.clip(locations[:, 2], 0.0, ceiling_m)
    return heights.reshape(spec.shape).astype(np.float32)


def footprint_error(heightmap: np.ndarray, truth: np.ndarray) -> float | None:
    """Median |heightmap − truth| over the objects' footprints (true height above `FOOTPRINT_M`), metres; a pixel
    with no surface (NaN) reads as the bare table. None where no object stands."""
    footprint = truth > FOOTPRINT_M
    if not footprint.any():
        return None
    return float(np.median(np.abs(np.nan_to_num(heightmap, nan=0.0) - truth)[footprint]))


def floater_fraction(heightmap: np.ndarray, truth: np.ndarray) -> float | None:
    """Fraction of the bare table's pixels (true height ≤ `FOOTPRINT_M`) where the heightmap finds a surface more than
    `FLOATER_M` above it: fog a grasp net may pick. None where objects cover every pixel."""
    table = truth <= FOOTPRINT_M
    if not table.any():
        return None
    return float((np.nan_to_num(heightmap, nan=0.0)[table] > FLOATER_M).mean())


def object_errors(heightmap: np.ndarray, scene: Scene, spec: HeightmapSpec, ceiling_m: float = 0.35) -> list[dict]:
    """The heightmap's error over each object's own footprint (the pixels where it is the highest true surface).

    One record per object that shows from above: its id, kind, how it rests (`resting_side`), footprint pixels, the
    median signed and absolute error there, metres (negative: the heightmap reads lower, NaN as the bare table) —
    which objects a footprint figure stands on: an upside-down glass's thin bottom read as table, an upright one filled
    —, and the median signed error over its crest (`CREST_M`): the rim a finger must clear, the top the pads close
    under, apart from an inside that a grasp around the glass never touches.
    """
    found = np.nan_to_num(heightmap, nan=0.0)
    own = [mesh_heightmap(o.world_mesh(), spec, ceiling_m) for o in scene.objects]
    top = np.max(own, axis=0) if own else None
    records = []
    for o, height in zip(scene.objects, own, strict=True):
        footprint = (height > FOOTPRINT_M) & (height >= top)
        if not footprint.any():
            continue
        signed = found - height
        crest = footprint & (height >= height[footprint].max() - CREST_M)
        records.append(
            {
                "object_id": o.object_id,
                "kind": o.kind,
                "resting": resting_side(o.T_world_obj),
                "footprint_px": int(footprint.sum()),
                "median_error_m": float(np.median(signed[footprint])),
                "median_abs_error_m": float(np.median(np.abs(signed[footprint]))),
                "crest_error_m": float(np.median(signed[crest])),
            }
        )
    return records
