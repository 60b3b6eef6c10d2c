"""Physically based renders of glass scenes with Mitsuba 3, with ground-truth depth and masks."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["RenderConfig"]


@dataclass
class RenderConfig:
    """How views are rendered (Evo-NeRF B's randomisation, sized for a CPU)."""

    spp: int = 32
    """samples per pixel — 32 in the cpu preset (Evo-NeRF B lowered ray counts to the least that looks real)"""
    variant: Literal["auto", "scalar_rgb", "llvm_ad_rgb"] = "auto"
    """Mitsuba variant: auto takes llvm_ad_rgb where libLLVM loads (about 2× faster), else scalar_rgb"""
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
    total_power_min_w: float = 20.0
    """least total intensity of the lights (point-light intensity, W/sr) — our choice, Evo-NeRF B randomises it"""
    total_power_max_w: float = 60.0
    """most total intensity of the lights (W/sr) — our choice"""
    ambient: float = 0.15
    """radiance of the constant environment that fills shadows — our choice"""
    texture_px: int = 512
    """side of the table's Voronoi texture, pixels — our choice"""
    table_size_m: float = 3.0
    """side of the textured table plane, metres — our choice: it fills every view of the trajectory"""
