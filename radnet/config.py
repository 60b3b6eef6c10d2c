"""Config sections of Rad-Net: the architecture (carried by every checkpoint) and grasp extraction.

Kept free of torch and e2cnn imports so `evonerf.config` stays cheap to import.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["RadNetConfig", "PredictConfig"]


@dataclass
class RadNetConfig:
    """Architecture of the two equivariant nets; a checkpoint stores it so it can be rebuilt."""

    location_group_order: int = 8
    """order N of the rotation group C_N of the location U-Net — 8, Evo-NeRF C.2"""
    location_widths: tuple[int, ...] = (8, 16, 32, 64)
    """regular C8 fields per U-Net level (×8 channels each), one level per entry, halving resolution —
    our choice, sized like Zhu et al. 2022 (Evo-NeRF C.2 gives no widths); the cpu preset halves it"""
    location_input_stride: int = 1
    """1 or 2: with 2 the location U-Net reads the heightmap halved by an anti-aliased `BlurPool` and its map is
    upsampled back, a quarter of the work (the hand's fit re-centres every grasp on the full-resolution
    heightmap) — our choice; the cpu preset uses 2"""
    location_prior: float = 0.1
    """success probability the location map starts at (RetinaNet's prior initialisation, Lin et al. 2017): its
    last layer starts small with this bias. Else it starts at logits of about 12 and stalls near 0.5 — the mean
    location target of the ground-truth dataset is 0.107 (measured on 5200 scenes)"""
    rotation_group_order: int = 16
    """order N of the rotation group C_N of the rotation ResNet — 16, Evo-NeRF C.2"""
    rotation_quotient_order: int = 2
    """order M of the subgroup C_M the rotation output is quotiented by: C16/C2 gives 8 bins over [0, π) —
    Evo-NeRF C.2"""
    rotation_widths: tuple[int, ...] = (8, 16, 16, 32)
    """regular C16 fields (×16 channels) of the rotation ResNet's four residual blocks (stem conv + 4 × 2 convs =
    9 layers, Evo-NeRF C.2) — our choice of widths"""
    rotation_halvings: int = 2
    """how many of the last rotation blocks start with an anti-aliased halving of the resolution (8×8 deepest
    map for a 32 px patch); more halvings break the approximate 45° equivariance — our choice"""
    patch_px: int = 32
    """side of the square patch the rotation net reads, centred on the chosen pixel, pixels — our choice
    (14.4 cm at 4.5 mm/px, wider than the largest cup); pooling makes other sizes work (Evo-NeRF C.2)"""
    height_scale_m: float = 0.1
    """heights are divided by this before the first layer so inputs are O(1), metres — our choice"""
    grasp_geometry: bool = True
    """the rotation net also regresses, for each angle bin, the pad height above the table and the width the pads
    close on that the labels found there (`RadNet.rotation_heads`), so the hand need not read them off a NeRF's
    heightmap — our choice (Evo-NeRF's net has no such head); a checkpoint that does not name it has none"""


@dataclass
class PredictConfig:
    """Turning the two nets' outputs into world-frame top-down grasps (the hand's fit is `grasps.fit`)."""

    nms_radius_px: int = 6
    """non-maximum suppression: no two returned grasps are closer than this, pixels — our choice (2.7 cm)"""
    object_min_height_m: float = 0.005
    """pixels lower than this above the table are not objects and never grasped, metres — our choice"""
    object_min_area_m2: float = 4e-4
    """objects (8-connected pixels at least `object_min_height_m` high) smaller than this are specks of NeRF fog,
    read as nothing seen, square metres — our choice: 4 cm² (20 px at 4.5 mm/px), a sixth of the smallest glass's
    footprint (an upright bulb, 25 cm²), while a floater reads as a few pixels and Rad-Net plans on it
    (`radnet.drop_specks` gives the measurement); 0 keeps every speck"""
    max_height_m: float = 0.35
    """heights above this are clipped to it (floaters), metres — 0.35, Evo-NeRF C.1"""
    workspace_half_m: float = 0.26
    """grasps only where objects can be: centres within ± this of the heightmap centre in x and y, metres —
    Evo-NeRF B's ±0.2 m placement range plus 6 cm for half an object (the NeRF's fog gathers at the edges)"""
    peaks_per_grasp: int = 4
    """location peaks fitted per grasp asked for; peaks the hand cannot take are skipped — our choice"""
    grasp_height: Literal["fit", "net"] = "net"
    """how the hand takes a grasp: net — where the heightmap's fit disagrees with the pad height a net with
    `radnet.grasp_geometry` predicts (or refuses), at that height and width, checked only where a NeRF's heightmap can
    be trusted (`radnet.hand.place_top_down`: table, palm, stroke); fit — the heightmap's own fit
    (`radnet.hand.fit_top_down`), as the labels were made; a net without the geometry head always fits — our choice"""
    fit_agreement_m: float = 0.01
    """with grasp_height net: where the heightmap's fit puts the pads within this of the net's height, the fit is
    taken (centred on the run, the fingers kept clear), metres — our choice (half a pad): on 8 held-out scenes'
    NeRF states the net's placement alone lifted 14 of 34, 19 of them approach collisions (docs/radnet_nerf.md)"""
