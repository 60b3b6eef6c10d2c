"""The symmetry groups and field types of Rad-Net, built in one place so no copy can drift.

The location net works on C8 (`location_gspace`), the rotation net on C16 with its output in the quotient
representation C16/C2 (`rotation_output_type`): 8 bins over [0, π), 22.5° apart. e2cnn's group element g
turns an image by g·2π/N counter-clockwise as `imshow` shows it, which for our heightmaps (u along +x,
v along −y) is a world rotation about +z by +g·2π/N; it rolls the quotient bins by +g. So bin k holds the
grasp angle θ = k·π/n_bins in the world frame (`bin_angles`), and rotating a scene by +π/8 moves the
score of bin k to bin k + 1.
"""

from __future__ import annotations

import math
import warnings
from functools import cache

import numpy as np
from e2cnn import gspaces
from e2cnn import nn as enn

# e2cnn 0.2 indexes with a uint8 mask when it expands a filter basis: harmless, and torch says so each time
warnings.filterwarnings("ignore", message="indexing with dtype torch.uint8 is now deprecated", category=UserWarning)

__all__ = [
    "gspace",
    "trivial_type",
    "regular_type",
    "quotient_type",
    "n_bins",
    "bin_angles",
    "angle_to_bin",
]


@cache
def gspace(order: int) -> gspaces.Rot2dOnR2:
    """The plane with the action of the cyclic rotation group C_order (one shared instance per order)."""
    return gspaces.Rot2dOnR2(N=order)


def trivial_type(order: int, n: int = 1) -> enn.FieldType:
    """`n` invariant scalar fields of C_order (a heightmap, a success map)."""
    gs = gspace(order)
    return enn.FieldType(gs, [gs.trivial_repr] * n)


def regular_type(order: int, n: int) -> enn.FieldType:
    """`n` regular fields of C_order (each `order` channels, permuted by rotations)."""
    gs = gspace(order)
    return enn.FieldType(gs, [gs.regular_repr] * n)


def quotient_type(order: int, subgroup_order: int, n: int = 1) -> enn.FieldType:
    """`n` quotient fields C_order / C_subgroup_order: `order // subgroup_order` channels each, rolled by rotations."""
    if order % subgroup_order:
        raise ValueError(f"C{subgroup_order} is not a subgroup of C{order}")
    gs = gspace(order)
    return enn.FieldType(gs, [gs.quotient_repr(subgroup_order)] * n)


def n_bins(order: int, subgroup_order: int) -> int:
    """Number of orientation bins of the quotient C_order / C_subgroup_order."""
    return order // subgroup_order


def bin_angles(bins: int) -> np.ndarray:
    """(bins,) world-frame grasp angle of each bin, radians: k·π/bins, covering [0, π)."""
    return np.arange(bins) * (math.pi / bins)


def angle_to_bin(theta_rad: np.ndarray | float, bins: int) -> np.ndarray:
    """Index of the bin nearest each world-frame angle (angles taken modulo π)."""
    k = np.rint(np.mod(np.asarray(theta_rad, dtype=np.float64), math.pi) / (math.pi / bins)).astype(np.int64)
    return np.mod(k, bins)
