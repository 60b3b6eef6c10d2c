"""Physically based renders of glass scenes with Mitsuba 3, with ground-truth z-depth and object masks.

Evo-NeRF B's randomisation: glass as a dielectric with the index of refraction of glass, random haze
(a rough dielectric) and scratches, a table textured with two blended Voronoi patterns, 1–5 lights
at random positions with random total power. A scene's `Look` (materials, lights, texture seed) is
sampled once and kept, so the same table can be rendered again after objects move.
"""

from __future__ import annotations

import functools
import glob
import logging
import math
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh

from configs import ConfigError, InputError
from datasets.objects import OPAQUE_KINDS
from datasets.scene import Scene
from datasets.textures import scratch_roughness, voronoi_background
from evonerf.camera import Camera

__all__ = [
    "RenderConfig",
    "Look",
    "View",
    "SceneRenderer",
    "sample_look",
    "render_views",
    "mitsuba_variant",
    "finite_pixels",
]

log = logging.getLogger(__name__)

MITSUBA_FROM_OPENCV = np.diag([-1.0, -1.0, 1.0, 1.0])
"""Mitsuba's camera looks along +z with +y up and +x left: OpenCV's x and y flipped."""


@dataclass
class RenderConfig:
    """How views are rendered (Evo-NeRF B's randomisation, sized for a CPU)."""

    spp: int = 64
    """samples per pixel — 64, our choice: with the low-discrepancy sampler the table's noise is about 0.005
    (0.05 with 32 independent samples, which the NeRF fitted as fog); Evo-NeRF B lowered ray counts to the
    least that looks real"""
    sampler: Literal["ldsampler", "independent"] = "ldsampler"
    """Mitsuba's pixel sampler: ldsampler (low-discrepancy; rounds spp up to a power of 4) or independent
    — our choice: at equal time it leaves the table a third of the independent sampler's noise (measured)"""
    variant: Literal["auto", "scalar_rgb", "llvm_ad_rgb"] = "scalar_rgb"
    """Mitsuba variant: scalar_rgb needs no system library, bit-reproducible; auto: llvm_ad_rgb if libLLVM ≥ 16 loads"""
    max_depth: int = 12
    """longest light path, bounces — 12, our choice: enough for light to pass two glass walls both ways"""
    glass_ior: float = 1.5
    """index of refraction of the glass — 1.5, soda-lime glass and many plastics (Evo-NeRF B)"""
    haze_probability: float = 0.5
    """chance that an object's glass is hazy (a rough dielectric) — our choice; Evo-NeRF B adds random haze"""
    haze_roughness_max: float = 0.08
    """largest GGX roughness of hazy glass — our choice"""
    scratch_probability: float = 0.5
    """chance that an object's glass carries a scratch texture — our choice; Evo-NeRF B adds random scratches"""
    lights_min: int = 1
    """fewest lights — 1, Evo-NeRF B"""
    lights_max: int = 5
    """most lights — 5, Evo-NeRF B"""
    total_intensity_min: float = 1.0
    """least summed intensity of the point lights, W/sr — our choice; Evo-NeRF B randomises the total wattage"""
    total_intensity_max: float = 4.0
    """most summed intensity of the point lights, W/sr — our choice"""
    ambient: float = 0.3
    """radiance of the constant environment that fills shadows — our choice"""
    texture_px: int = 512
    """side of the table's Voronoi texture, pixels — our choice"""
    texture_tile_m: float = 0.5
    """side of the table that one texture tile covers, metres (the tiles repeat seamlessly) — our choice: its
    fine Voronoi cells are 2–3.5 cm, several pixels in every view, as a real table's grain gives a NeRF texture
    to triangulate; stretched over the whole table they were 10 cm and the table was nearly textureless"""
    table_size_m: float = 2.0
    """side of the textured table plane, metres — our choice: it fills the trajectory's views and lies inside the
    NeRF's 2 m scene box (Evo-NeRF A.1); a 3 m table reached past the box, where the field can explain what the
    low views see of it only with fog inside (with ambient 0.1 as well, it halved the held-out depth error of one
    scene, `python -m bench.depth`)"""

    def __post_init__(self):
        """Numbers Mitsuba would reject (or silently misuse), refused with the option that sets them."""
        positive = {"spp": self.spp, "max_depth": self.max_depth, "texture_px": self.texture_px}
        positive |= {"lights_min": self.lights_min, "table_size_m": self.table_size_m, "glass_ior": self.glass_ior}
        positive |= {"texture_tile_m": self.texture_tile_m}
        for name, value in positive.items():
            if not value > 0:
                raise ConfigError(f"render.{name} must be positive, got {value!r} (--render.{name.replace('_', '-')})")
        for name in ("haze_probability", "scratch_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"render.{name} is a probability in [0, 1], got {getattr(self, name)!r}")
        if self.sampler == "ldsampler" and 4 ** round(math.log(self.spp, 4)) != self.spp:
            raise ConfigError(f"render.spp must be a power of 4 (16, 64, 256) for the ldsampler, got {self.spp}")
        if self.lights_max < self.lights_min or self.total_intensity_max < self.total_intensity_min:
            raise ConfigError("render: each *_max must be at least its *_min (lights, total_intensity)")


@dataclass
class Look:
    """Everything random about a scene's appearance, as plain data (saved in scene.json)."""

    background_seed: int
    lights: list[dict]
    """each {"position": [x, y, z], "intensity": W/sr}"""
    materials: dict[int, dict] = field(default_factory=dict)
    """by object id: {"type": "glass", "roughness", "scratch_seed" or None} or {"type": "opaque", "rgb"}"""

    def to_json(self) -> dict:
        data = asdict(self)
        data["materials"] = {str(k): v for k, v in self.materials.items()}
        return data

    @classmethod
    def from_json(cls, data: dict) -> "Look":
        return cls(data["background_seed"], data["lights"], {int(k): v for k, v in data["materials"].items()})


@dataclass
class View:
    """One rendered view with its ground truth."""

    rgb: np.ndarray
    """(H, W, 3) float32 in [0, 1], sRGB"""
    depth: np.ndarray
    """(H, W) float32 z-depth in metres, NaN where the ray leaves the scene"""
    mask: np.ndarray
    """(H, W) uint8 object id per pixel, 0 = table or background"""
    camera: Camera
    """the camera that really took the view (noisy pose)"""


def sample_look(scene: Scene, config: RenderConfig, rng: np.random.Generator) -> Look:
    """Sample lights, materials and the table texture seed for a scene."""
    n_lights = int(rng.integers(config.lights_min, config.lights_max + 1))
    total = rng.uniform(config.total_intensity_min, config.total_intensity_max)
    shares = rng.dirichlet(np.ones(n_lights))
    lights = [
        {
            "position": [float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), float(rng.uniform(0.6, 1.6))],
            "intensity": float(total * s),
        }
        for s in shares
    ]
    materials = {}
    for obj in scene.objects:
        if obj.kind in OPAQUE_KINDS:
            materials[obj.object_id] = {"type": "opaque", "rgb": [float(c) for c in rng.uniform(0.1, 0.9, 3)]}
            continue
        hazy = rng.random() < config.haze_probability
        scratched = rng.random() < config.scratch_probability
        materials[obj.object_id] = {
            "type": "glass",
            "roughness": float(rng.uniform(0.01, config.haze_roughness_max)) if hazy else 0.0,
            "scratch_seed": int(rng.integers(2**31)) if scratched else None,
        }
    return Look(int(rng.integers(2**31)), lights, materials)


def _find_libllvm() -> str | None:
    """The newest system libLLVM that Dr.Jit can use (≥ 16; older ones abort on its kernels)."""
    found = []
    for pattern in ("/usr/lib/*/libLLVM-*.so*", "/usr/lib/llvm-*/lib/libLLVM-*.so*", "/usr/lib64/libLLVM-*.so*"):
        for path in glob.glob(pattern):
            match = re.search(r"libLLVM-(\d+)", path)
            if match and int(match.group(1)) >= 16:
                found.append((int(match.group(1)), path))
    return max(found)[1] if found else None


@functools.cache
def _llvm_works() -> bool:
    """Whether Mitsuba's LLVM variant renders here: probed in a child process, since a bad libLLVM aborts."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ and (path := _find_libllvm()):
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    probe = (
        "import mitsuba as mi; mi.set_variant('llvm_ad_rgb');"
        "mi.render(mi.load_dict({'type': 'scene', 'sphere': {'type': 'sphere'},"
        "'integrator': {'type': 'path'},"
        "'sensor': {'type': 'perspective', 'film': {'type': 'hdrfilm', 'width': 4, 'height': 4}}}), spp=1)"
    )
    try:
        return subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def mitsuba_variant(config: RenderConfig) -> str:
    """Set and return the Mitsuba variant the config asks for (`auto` probes for LLVM once)."""
    import mitsuba as mi

    variant = config.variant
    if variant == "auto":
        variant = "llvm_ad_rgb" if _llvm_works() else "scalar_rgb"
    if mi.variant() != variant:
        mi.set_variant(variant)
    return variant


def _cylindrical_uv(vertices: np.ndarray) -> np.ndarray:
    """(V, 2) texture coordinates wrapped around z, so scratches run around and along a glass."""
    u = np.arctan2(vertices[:, 1], vertices[:, 0]) / (2 * math.pi) + 0.5
    z = vertices[:, 2]
    v = (z - z.min()) / max(float(np.ptp(z)), 1e-9)
    return np.stack([u, v], axis=1)


def _write_ply(path: Path, mesh: trimesh.Trimesh) -> None:
    """Binary PLY with per-vertex texture coordinates, which Mitsuba reads."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype="<i4")
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
        "property float x\nproperty float y\nproperty float z\nproperty float u\nproperty float v\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    vertex_data = np.concatenate([vertices, _cylindrical_uv(vertices)], axis=1).astype("<f4")
    face_data = np.concatenate([np.full((len(faces), 1), 3, np.uint8), faces.view(np.uint8).reshape(len(faces), 12)], 1)
    path.write_bytes(header.encode() + vertex_data.tobytes() + face_data.tobytes())


def _bsdf(material: dict, config: RenderConfig) -> dict:
    import mitsuba as mi

    if material["type"] == "opaque":
        return {"type": "plastic", "diffuse_reflectance": {"type": "rgb", "value": material["rgb"]}}
    roughness, scratch_seed = material["roughness"], material["scratch_seed"]
    if roughness == 0.0 and scratch_seed is None:
        return {"type": "dielectric", "int_ior": config.glass_ior, "ext_ior": 1.0}
    alpha: float | dict = max(roughness, 1e-3)
    if scratch_seed is not None:
        texture = scratch_roughness(256, max(roughness, 1e-3), np.random.default_rng(scratch_seed))
        alpha = {"type": "bitmap", "bitmap": mi.Bitmap(texture), "raw": True, "filter_type": "nearest"}
    return {
        "type": "roughdielectric",
        "distribution": "ggx",
        "alpha": alpha,
        "int_ior": config.glass_ior,
        "ext_ior": 1.0,
    }


def _scene_dict(scene: Scene, look: Look, config: RenderConfig, folder: Path) -> dict:
    import mitsuba as mi

    texture = voronoi_background(config.texture_px, np.random.default_rng(look.background_seed))
    half = config.table_size_m / 2
    tiles = config.table_size_m / config.texture_tile_m
    spec: dict = {
        "type": "scene",
        "table": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().scale([half, half, 1.0]),
            "bsdf": {
                "type": "diffuse",
                "reflectance": {
                    "type": "bitmap",
                    "bitmap": mi.Bitmap(texture),
                    "raw": False,
                    "to_uv": mi.ScalarTransform4f().scale([tiles, tiles, 1.0]),
                },
            },
        },
        "ambient": {"type": "constant", "radiance": {"type": "rgb", "value": [config.ambient] * 3}},
    }
    for i, light in enumerate(look.lights):
        spec[f"light_{i}"] = {
            "type": "point",
            "position": light["position"],
            "intensity": {"type": "rgb", "value": [light["intensity"]] * 3},
        }
    for obj in scene.objects:
        path = folder / f"object_{obj.object_id}.ply"
        _write_ply(path, obj.mesh)
        spec[f"object_{obj.object_id}"] = {
            "type": "ply",
            "filename": str(path),
            "to_world": mi.ScalarTransform4f(np.asarray(obj.T_world_obj)),
            "bsdf": _bsdf(look.materials[obj.object_id], config),
        }
    return spec


def _sensor(camera: Camera, spp: int, centre_samples: bool, sampler: str = "independent") -> dict:
    import mitsuba as mi

    K = camera.K
    if not (math.isclose(K[0, 2], camera.width / 2) and math.isclose(K[1, 2], camera.height / 2)):
        raise InputError("the renderer needs the principal point at the image centre")
    if not math.isclose(K[0, 0], K[1, 1], rel_tol=1e-6):
        raise InputError("the renderer needs square pixels (fl_x == fl_y)")
    fov_x = math.degrees(2 * math.atan(camera.width / (2 * K[0, 0])))
    sampler = (
        {"type": "stratified", "sample_count": 1, "jitter": False}
        if centre_samples
        else {"type": sampler, "sample_count": spp}
    )
    return {
        "type": "perspective",
        "fov": fov_x,
        "fov_axis": "x",
        "near_clip": 1e-3,
        "far_clip": 100.0,
        "to_world": mi.ScalarTransform4f(camera.T_world_cam @ MITSUBA_FROM_OPENCV),
        "film": {
            "type": "hdrfilm",
            "width": camera.width,
            "height": camera.height,
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": sampler,
    }


def finite_pixels(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) colours with every non-finite pixel replaced by the mean of its finite neighbours (8-connected,
    repeated until none is left; 0 where the whole image is non-finite): Mitsuba's path tracer now and then leaves
    a pixel NaN ("Invalid sample value"), and one NaN pixel among a capture's frames turns every NeRF weight NaN."""
    from scipy import ndimage

    bad = ~np.isfinite(rgb).all(axis=-1)
    if not bad.any():
        return rgb
    log.warning("%d non-finite pixel(s) in a render: filled from their neighbours", int(bad.sum()))
    rgb = np.where(bad[..., None], 0.0, rgb)
    while bad.any() and not bad.all():
        known = (~bad).astype(np.float64)
        sums = ndimage.convolve(rgb * known[..., None], np.ones((3, 3, 1)), mode="constant")
        counts = ndimage.convolve(known, np.ones((3, 3)), mode="constant")
        reached = bad & (counts > 0)
        rgb[reached] = sums[reached] / counts[reached][:, None]
        bad = bad & ~reached
    return rgb


def _linear_to_srgb(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).astype(np.float32)


def _shape_index_lookup(mi_scene) -> np.ndarray:
    """Object id (0 for the table) by the value of Mitsuba's shape_index AOV; index 0 means no hit.

    Scalar variants count the scene's shapes from 1; vectorised ones report each shape's registry id.
    """
    import drjit as dr
    import mitsuba as mi

    shapes = mi_scene.shapes()
    if mi.variant().startswith("scalar"):
        keys = list(range(1, len(shapes) + 1))
    else:
        keys = [int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0]) for shape in shapes]
    lookup = np.zeros(max(keys) + 1, dtype=np.uint8)
    for key, shape in zip(keys, shapes):
        if shape.id().startswith("object_"):
            lookup[key] = int(shape.id().split("_")[1])
    return lookup


class SceneRenderer:
    """A scene loaded into Mitsuba once, rendered from any number of cameras.

    Args:
        scene: objects and their poses.
        look: lights, materials and table texture from `sample_look`.
        config: render settings.
    """

    def __init__(self, scene: Scene, look: Look, config: RenderConfig) -> None:
        import mitsuba as mi

        self.config = config
        self.variant = mitsuba_variant(config)
        with tempfile.TemporaryDirectory(prefix="evonerf_render_") as tmp:
            # optimize=False: Mitsuba would merge objects of identical material into one shape, and the
            # mask, which names each pixel's object by its shape, would give those objects' pixels to the table
            self._scene = mi.load_dict(_scene_dict(scene, look, config, Path(tmp)), optimize=False)
        self._path_tracer = mi.load_dict({"type": "path", "max_depth": config.max_depth})
        self._aov = mi.load_dict({"type": "aov", "aovs": "p:position,s:shape_index"})
        self._shape_to_object = _shape_index_lookup(self._scene)

    def render(self, camera: Camera, seed: int = 0) -> View:
        """RGB (path traced, `config.spp` samples), z-depth and object mask (one ray per pixel centre)."""
        import mitsuba as mi

        sensor = mi.load_dict(_sensor(camera, self.config.spp, centre_samples=False, sampler=self.config.sampler))
        linear = np.array(mi.render(self._scene, sensor=sensor, integrator=self._path_tracer, seed=seed))
        gt_sensor = mi.load_dict(_sensor(camera, 1, centre_samples=True))
        gt = np.array(mi.render(self._scene, sensor=gt_sensor, integrator=self._aov, seed=0))
        shape_index = np.rint(gt[..., 3]).astype(np.int64)
        T_cam_world = np.linalg.inv(camera.T_world_cam)
        z = gt[..., :3] @ T_cam_world[2, :3] + T_cam_world[2, 3]
        depth = np.where(shape_index > 0, z, np.nan).astype(np.float32)
        return View(_linear_to_srgb(finite_pixels(linear[..., :3])), depth, self._shape_to_object[shape_index], camera)


def render_views(scene: Scene, look: Look, cameras: list[Camera], config: RenderConfig, seed: int = 0) -> list[View]:
    """Render every camera's view of `scene`; view i uses sampler seed `seed + i`."""
    renderer = SceneRenderer(scene, look, config)
    return [renderer.render(camera, seed + i) for i, camera in enumerate(cameras)]
