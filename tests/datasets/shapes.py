"""Meshes with known answers for the grasp tests (a test tool, not product code)."""

import numpy as np
import trimesh

X, Y, Z = np.eye(3)
DOWN = -Z


def make_box(extents, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """An axis-aligned box of `extents` metres centred at `centre`."""
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    return mesh
