"""The parallel-jaw hand every part shares, and how it takes a top-down grasp on a heightmap.

`GripperConfig` is the one hand geometry: the labels' collision checks (`datasets.gripper`), the simulated
hand (`evonerf.sim`) and `fit_top_down` are all built from it. `fit_top_down` turns a location and a
closing angle on a heightmap into an executable vertical grasp: the lowest pad height at which the palm
and both full fingers, open and closing, stay clear of the heightmap, the material run the pads close
on, and the jaw opening. Rad-Net, the analytic planner and the top-down labels all go through it, so a
label is executed exactly as it was scored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from configs import InputError
from radnet.heightmap import HeightmapSpec, TopDownGrasp

__all__ = ["GripperConfig", "FitConfig", "FittedGrasps", "fit_top_down", "place_top_down", "check_gripper"]

_STEP_PX = 0.5
"""heightmap samples along and across the jaws, pixels"""
_EPS_M = 1e-6
"""slack in height comparisons, metres: float32 heightmaps and the level grid round differently"""


@dataclass
class GripperConfig:
    """Dimensions of the parallel-jaw gripper (YuMi-like by default; `--config panda` for the Franka hand)."""

    max_width_m: float = 0.05
    """largest jaw opening (stroke), metres — 50 mm, the ABB YuMi smart gripper's 0-50 mm stroke"""
    min_width_m: float = 0.0
    """smallest jaw opening, metres — 0, the YuMi fingers close fully"""
    finger_length_m: float = 0.04
    """finger length from palm to tip, metres — 40 mm, our estimate of the YuMi standard fingers"""
    finger_width_m: float = 0.02
    """finger size across the closing plane (grasp y), metres — 20 mm, our estimate of the YuMi fingers"""
    finger_thickness_m: float = 0.008
    """finger size along the closing axis, metres — 8 mm, our estimate of the YuMi fingers"""
    pad_length_m: float = 0.02
    """contact pad length along the approach, metres; the grasp centre is the pad centre — 20 mm, our choice"""
    palm_width_m: float = 0.08
    """palm size along the closing axis, metres — 80 mm, our estimate of the YuMi smart gripper body"""
    palm_thickness_m: float = 0.035
    """palm size across the closing plane (grasp y), metres — 35 mm, our estimate of the YuMi gripper body"""
    palm_height_m: float = 0.05
    """palm size along the approach, metres — 50 mm, our estimate of the YuMi gripper body"""
    pad_points: int = 3
    """contact probes across the finger (grasp y); along the approach they cover the whole inner face at the
    same spacing — 3, our choice"""
    pad_compliance_m: float = 0.004
    """probes this close to the first touch also touch: the give of silicone finger pads, metres — 4 mm,
    our choice (with 2 mm, rigid-like pads, top-down rim pinches on wine glasses score almost nothing)"""
    open_margin_m: float = 0.01
    """jaws open this far beyond each contact before closing, metres — 10 mm, our choice (> 3σ of pose noise)"""
    approach_distance_m: float = 0.1
    """length of the straight approach path checked for collisions behind the grasp pose, metres — our choice"""


@dataclass
class FitConfig:
    """How a top-down grasp is fitted to a heightmap (`fit_top_down`)."""

    clearance_m: float = 0.003
    """whatever lies under an open finger or the palm must be at least this far below it, and the open jaws
    this far (plus half a pixel) from the contacts, metres — our choice (about a third of the NeRF heightmap
    noise on glass)"""
    table_clearance_m: float = 0.002
    """finger tips stay at least this far above the table, metres — our choice"""
    level_step_m: float = 0.002
    """pad heights tried, from the lowest up, are this far apart, metres — our choice"""
    max_height_m: float = 0.35
    """heights above this are clipped to it (floaters), metres — 0.35, Evo-NeRF C.1"""


def check_gripper(config: GripperConfig) -> GripperConfig:
    """`config` if its dimensions make a hand, else an InputError naming the field."""
    c = config
    for name in (
        "finger_length_m",
        "finger_width_m",
        "finger_thickness_m",
        "pad_length_m",
        "palm_width_m",
        "palm_thickness_m",
        "palm_height_m",
    ):
        if not getattr(c, name) > 0:
            raise InputError(f"grasps.gripper.{name} must be positive, got {getattr(c, name)}")
    if not 0 <= c.min_width_m < c.max_width_m:
        raise InputError(f"grasps.gripper: need 0 <= min_width_m < max_width_m, got {c.min_width_m}, {c.max_width_m}")
    if c.palm_width_m < c.max_width_m + 2 * c.finger_thickness_m:
        raise InputError(
            f"grasps.gripper.palm_width_m = {c.palm_width_m} is narrower than the open fingers "
            f"({c.max_width_m + 2 * c.finger_thickness_m} m)"
        )
    if c.pad_length_m > c.finger_length_m:
        raise InputError(f"grasps.gripper.pad_length_m = {c.pad_length_m} is longer than the finger")
    if c.open_margin_m < 0 or c.approach_distance_m < 0 or c.pad_compliance_m < 0:
        raise InputError("grasps.gripper.open_margin_m, pad_compliance_m and approach_distance_m must be >= 0")
    if c.pad_points < 1:
        raise InputError(f"grasps.gripper.pad_points must be >= 1, got {c.pad_points}")
    return config


@dataclass
class FittedGrasps:
    """N vertical grasps fitted to a heightmap; every field is (N,) unless stated, NaN where not `valid`."""

    valid: np.ndarray
    """bool: the hand reaches a material run under the location with everything clear"""
    u: np.ndarray
    """grasp centre column, continuous pixels: the middle of the run the pads close on"""
    v: np.ndarray
    """grasp centre row, continuous pixels"""
    theta: np.ndarray
    """closing-axis angle about +z, radians, in [0, π)"""
    z: np.ndarray
    """height of the grasp centre (pad centre) above the table, metres"""
    width: np.ndarray
    """width of the material run between the pads at the finger tips' height, metres"""
    opening: np.ndarray
    """jaw opening before closing: width + 2 open margins, at most the stroke, metres"""
    finger_clearance: np.ndarray
    """how far the highest point under the open fingers lies below their tips, metres"""
    contacts_uv: np.ndarray
    """(N, 2, 2) pixel (u, v) of the run's two edges, where the pads touch: the −axis jaw's, then the +axis's"""
    spec: HeightmapSpec
    """the grid the pixel coordinates are on"""

    def where(self, take: np.ndarray, other: "FittedGrasps") -> "FittedGrasps":
        """Grasp by grasp: `other`'s where `take` (N,) is true, these elsewhere (the same candidates and grid)."""
        fields = {}
        for name in ("valid", "u", "v", "theta", "z", "width", "opening", "finger_clearance", "contacts_uv"):
            mine, theirs = getattr(self, name), getattr(other, name)
            fields[name] = np.where(take.reshape(-1, *[1] * (mine.ndim - 1)), theirs, mine)
        return FittedGrasps(**fields, spec=self.spec)

    def grasp(self, i: int, confidence: float) -> TopDownGrasp:
        """Fitted grasp `i` (which must be valid) as a world-frame `TopDownGrasp`, width = the run's."""
        x, y = self.spec.pixel_to_world(self.u[i], self.v[i])
        return TopDownGrasp(
            float(x), float(y), float(self.z[i]), float(self.theta[i]), float(self.width[i]), float(confidence)
        )


def fit_top_down(
    heightmap_m: np.ndarray,
    spec: HeightmapSpec,
    u: np.ndarray,
    v: np.ndarray,
    theta: np.ndarray,
    gripper: GripperConfig,
    config: FitConfig | None = None,
    chunk: int = 512,
) -> FittedGrasps:
    """Fit vertical grasps at pixel locations and closing angles to a heightmap.

    The heightmap is read as 2.5-D: under every pixel it is solid from the table up to its height (NaN,
    nothing seen, is bare table, as Rad-Net reads it). For each candidate the profile along the closing
    axis (the highest point across the finger width) is cut at finger-tip heights from the table up, every
    `level_step_m`; at the lowest height where the run of material containing the location fits the
    stroke, the open fingers come down clear of everything beside it, nothing stands between them and
    the run, and the palm clears everything under it, the hand is placed on the run's middle.

    Args:
        heightmap_m: (H, W) height above the table, metres, NaN = nothing seen; the grid of `spec`.
        spec: pixel ↔ world conversion.
        u, v: (N,) candidate locations, continuous pixel coordinates.
        theta: (N,) closing-axis angles about world +z, radians.
        gripper: the hand.
        config: clearances and the height step.
        chunk: candidates evaluated at once (memory bound).

    Returns:
        the fitted grasps, same order as the candidates.
    """
    config = config or FitConfig()
    check_gripper(gripper)
    height = np.clip(np.nan_to_num(spec.check(heightmap_m), nan=0.0), 0.0, config.max_height_m).astype(np.float64)
    u, v, theta = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64).ravel() for a in (u, v, theta)))
    parts = [
        _fit(height, spec.metres_per_px, u[i : i + chunk], v[i : i + chunk], theta[i : i + chunk], gripper, config)
        for i in range(0, max(len(u), 1), chunk)
    ]
    return FittedGrasps(**{k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, spec=spec)


def _fit(height, p, u0, v0, theta, g: GripperConfig, c: FitConfig) -> dict[str, np.ndarray]:
    n = len(u0)
    cos, sin = np.cos(theta), np.sin(theta)
    axis = np.stack([cos, -sin], axis=1)  # world (cos, sin) in pixel axes (u along +x, v along −y)
    side = np.stack([-sin, -cos], axis=1)  # world (−sin, cos): across the fingers
    half = math.ceil((g.max_width_m + g.open_margin_m + g.finger_thickness_m) / p / _STEP_PX + 2) * _STEP_PX
    s = np.arange(-half, half + _STEP_PX / 2, _STEP_PX)  # along the axis, pixels; s[j0] = 0
    j0 = len(s) // 2
    t = np.linspace(
        -g.finger_width_m / 2 / p, g.finger_width_m / 2 / p, max(2, math.ceil(g.finger_width_m / p / _STEP_PX) + 1)
    )
    U = u0[:, None, None] + s[None, :, None] * axis[:, None, None, 0] + t[None, None, :] * side[:, None, None, 0]
    V = v0[:, None, None] + s[None, :, None] * axis[:, None, None, 1] + t[None, None, :] * side[:, None, None, 1]
    heights = _lookup(height, U, V)  # (N, J, T)
    t_best = np.argmax(heights - 1e-9 * np.abs(t), axis=2)  # (N, J): where across the finger it is highest
    profile = heights.max(axis=2)  # (N, J)

    # The palm bounds the tips from below: palm bottom = tip + finger length, over the palm's footprint.
    palm_low = _palm_max(height, p, u0, v0, cos, sin, g) - g.finger_length_m + c.clearance_m
    tip_low = np.maximum(c.table_clearance_m, palm_low)
    # tip heights on the level grid, from the lowest any candidate's palm allows to the highest centre
    first = max(0, math.ceil((tip_low.min(initial=0.0) - c.table_clearance_m) / c.level_step_m - 1e-6))
    last = math.floor((profile[:, j0].max(initial=0.0) - c.table_clearance_m) / c.level_step_m + 1e-6)
    tips = c.table_clearance_m + c.level_step_m * np.arange(first, max(first, last) + 1)  # (L,)

    j = np.arange(len(s))
    above = profile[:, None, :] >= tips[None, :, None]  # (N, L, J): material at the tips' height
    left = np.where(~above & (j <= j0), j, -1).max(axis=2)  # last free sample left of the centre
    right = np.where(~above & (j >= j0), j, len(s)).min(axis=2)
    ok = (left >= 0) & (right < len(s)) & above[:, :, j0]
    ok &= (tips[None, :] >= tip_low[:, None] - _EPS_M) & (tips[None, :] <= profile[:, j0, None] + _EPS_M)
    s1 = s[np.clip(left + 1, 0, len(s) - 1)] - _STEP_PX / 2  # run edges, half a sample out
    s2 = s[np.clip(right - 1, 0, len(s) - 1)] + _STEP_PX / 2
    width = (s2 - s1) * p
    # a run's edges are known to half a pixel: the open jaws stay that much more than the clearance from them
    ok &= width <= g.max_width_m - 2 * (c.clearance_m + p / 2) + _EPS_M
    opening = np.minimum(width + 2 * g.open_margin_m, g.max_width_m)
    gap = (opening - width) / 2 / p
    # Under the open fingers everything is clearance below the tips; between them and the run nothing reaches the tips.
    reach = gap + g.finger_thickness_m / p
    sj = s[None, None, :]
    finger = ((sj >= (s1 - reach)[..., None]) & (sj < (s1 - gap)[..., None])) | (
        (sj > (s2 + gap)[..., None]) & (sj <= (s2 + reach)[..., None])
    )
    swept = ((sj >= (s1 - gap)[..., None]) & (sj < s1[..., None])) | (
        (sj > s2[..., None]) & (sj <= (s2 + gap)[..., None])
    )
    under_fingers = np.where(finger, profile[:, None, :], -np.inf).max(axis=2)
    clearance = tips[None, :] - under_fingers
    ok &= (clearance >= c.clearance_m - _EPS_M) | (under_fingers <= 0.0)  # bare table needs only the table clearance
    ok &= ~(swept & above).any(axis=2)

    level = np.argmax(ok, axis=1)  # the lowest feasible tip height
    rows = np.arange(n)
    valid = ok[rows, level]
    s1, s2 = s1[rows, level], s2[rows, level]
    mid = (s1 + s2) / 2
    cu, cv = u0 + mid * axis[:, 0], v0 + mid * axis[:, 1]
    # The palm was checked over the location; the hand moved to the run's middle, so check it there too.
    palm_bottom = tips[level] + g.finger_length_m
    valid &= palm_bottom - _palm_max(height, p, cu, cv, cos, sin, g) >= c.clearance_m - _EPS_M
    contacts = []
    for edge in (s1, s2):
        k = np.clip(np.rint((edge - s[0]) / _STEP_PX).astype(np.int64), 0, len(s) - 1)
        tc = t[t_best[rows, k]]
        contacts.append(
            np.stack([u0 + edge * axis[:, 0] + tc * side[:, 0], v0 + edge * axis[:, 1] + tc * side[:, 1]], 1)
        )
    nan = np.where(valid, 1.0, np.nan)
    return {
        "valid": valid,
        "u": cu * nan,
        "v": cv * nan,
        "theta": theta % math.pi,
        "z": (tips[level] + g.pad_length_m / 2) * nan,
        "width": width[rows, level] * nan,
        "opening": opening[rows, level] * nan,
        "finger_clearance": clearance[rows, level] * nan,
        "contacts_uv": np.stack(contacts, axis=1) * nan[:, None, None],
    }


def place_top_down(
    heightmap_m: np.ndarray,
    spec: HeightmapSpec,
    u: np.ndarray,
    v: np.ndarray,
    theta: np.ndarray,
    z_m: np.ndarray,
    width_m: np.ndarray,
    gripper: GripperConfig,
    config: FitConfig | None = None,
) -> FittedGrasps:
    """Vertical grasps at given locations, angles, pad heights and widths, kept where a NeRF's heightmap allows.

    A NeRF's heightmap of glass is right about its tops (rims, the table) and wrong about what lies under them (an
    upright glass reads filled to its rim): `fit_top_down` would refuse a rim pinch whose inner finger goes into
    that fill. Here the height and width come from elsewhere (Rad-Net's geometry head, `RadNet.grasp_geometry`),
    and only what the tops decide is kept: the width must fit the stroke, one open finger must come down clear of
    everything under it (the outside of the rim; the other may go into the fill), and the hand is raised where the
    finger tips would not clear the table or the palm, a finger length above them, would not clear everything under
    it. The hand stays on the given location.

    Args:
        heightmap_m: (H, W) height above the table, metres, NaN = nothing seen; the grid of `spec`.
        spec: pixel ↔ world conversion.
        u, v: (N,) grasp centres, continuous pixel coordinates.
        theta: (N,) closing-axis angles about world +z, radians.
        z_m: (N,) pad-centre heights above the table asked for, metres.
        width_m: (N,) widths between the pads, metres.
        gripper: the hand.
        config: clearances.

    Returns:
        the grasps, same order, at the heights asked for or raised; `finger_clearance` is NaN (one finger's is not
        read).
    """
    config = config or FitConfig()
    check_gripper(gripper)
    g, p = gripper, spec.metres_per_px
    height = np.clip(np.nan_to_num(spec.check(heightmap_m), nan=0.0), 0.0, config.max_height_m).astype(np.float64)
    u, v, theta, z, width = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64).ravel() for a in (u, v, theta, z_m, width_m))
    )
    cos, sin = np.cos(theta), np.sin(theta)
    width = np.clip(width, g.min_width_m, None)
    # as low as asked, but no lower than the table and the palm allow
    palm_low = _palm_max(height, p, u, v, cos, sin, g) - g.finger_length_m + config.clearance_m
    tips = np.maximum(z - g.pad_length_m / 2, np.maximum(config.table_clearance_m, palm_low))
    z = tips + g.pad_length_m / 2
    valid = np.isfinite(z) & np.isfinite(width) & (width <= g.max_width_m - 2 * config.clearance_m + _EPS_M)
    # One open finger must come down clear: the outside of a rim the NeRF may have filled inside, where the other
    # goes; a location on top of a solid, with both fingers over it, is refused.
    opening = np.minimum(width + 2 * g.open_margin_m, g.max_width_m)
    under = [_finger_max(height, p, u, v, cos, sin, sign * opening / 2, g) for sign in (-1.0, 1.0)]
    lowest = np.minimum(*under)
    valid &= (lowest <= tips - config.clearance_m + _EPS_M) | (lowest <= 0.0)  # bare table: the table clearance
    axis = np.stack([cos, -sin], axis=1)  # world (cos, sin) in pixel axes
    half = width / 2 / p
    contacts = np.stack(
        [
            np.stack([u - half * axis[:, 0], v - half * axis[:, 1]], 1),
            np.stack([u + half * axis[:, 0], v + half * axis[:, 1]], 1),
        ],
        axis=1,
    )
    nan = np.where(valid, 1.0, np.nan)
    return FittedGrasps(
        valid=valid,
        u=u * nan,
        v=v * nan,
        theta=theta % math.pi,
        z=z * nan,
        width=width * nan,
        opening=opening * nan,
        finger_clearance=np.full(len(u), np.nan),
        contacts_uv=contacts * nan[:, None, None],
        spec=spec,
    )


def _finger_max(height, p, cu, cv, cos, sin, inner_m, g: GripperConfig) -> np.ndarray:
    """(N,) highest point under an open finger whose inner face lies `inner_m` (signed, (N,)) along the closing axis
    from the grasp centre (cu, cv)."""
    a = np.arange(0.0, g.finger_thickness_m / p + 1e-9, _STEP_PX)  # from the inner face outwards, pixels
    b = np.arange(-g.finger_width_m / 2 / p, g.finger_width_m / 2 / p + 1e-9, _STEP_PX)
    A, B = (x.ravel()[None] for x in np.meshgrid(a, b, indexing="ij"))
    A = inner_m[:, None] / p + np.sign(inner_m)[:, None] * A
    U = cu[:, None] + A * cos[:, None] - B * sin[:, None]
    V = cv[:, None] - A * sin[:, None] - B * cos[:, None]
    return _lookup(height, U, V).max(axis=1)


def _palm_max(height, p, cu, cv, cos, sin, g: GripperConfig) -> np.ndarray:
    """(N,) highest point under the palm's footprint centred at (cu, cv), its width along the closing axis."""
    a = np.arange(-g.palm_width_m / 2 / p, g.palm_width_m / 2 / p + 1e-9, _STEP_PX)
    b = np.arange(-g.palm_thickness_m / 2 / p, g.palm_thickness_m / 2 / p + 1e-9, _STEP_PX)
    A, B = (x.ravel()[None] for x in np.meshgrid(a, b, indexing="ij"))
    U = cu[:, None] + A * cos[:, None] - B * sin[:, None]
    V = cv[:, None] - A * sin[:, None] - B * cos[:, None]
    return _lookup(height, U, V).max(axis=1)


def _lookup(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Nearest-pixel values at continuous pixel coordinates; 0 (bare table) outside the image."""
    ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    inside = (ui >= 0) & (ui < image.shape[1]) & (vi >= 0) & (vi < image.shape[0])
    return np.where(inside, image[np.clip(vi, 0, image.shape[0] - 1), np.clip(ui, 0, image.shape[1] - 1)], 0.0)
