"""Ground-truth heightmaps of meshes, the error of a heightmap over the objects' footprints, and its floaters."""

import numpy as np
import trimesh

from datasets.heightmap import floater_fraction, footprint_error, mesh_heightmap
from radnet.heightmap import HeightmapSpec

SPEC = HeightmapSpec(32, 0.01)


def test_a_box_reads_its_height_and_missing_surface_reads_as_table():
    box = trimesh.creation.box([0.1, 0.1, 0.05])
    box.apply_translation([0.0, 0.0, 0.025])
    truth = mesh_heightmap(box, SPEC)
    assert np.isclose(truth.max(), 0.05) and (truth == 0).mean() > 0.5
    assert footprint_error(truth, truth) == 0.0
    fog_over_table = np.where(truth > 0, truth, 0.3)  # the table's errors do not count
    assert footprint_error(fog_over_table, truth) == 0.0
    assert np.isclose(footprint_error(np.full(SPEC.shape, np.nan), truth), 0.05)  # nothing found: the bare table
    assert footprint_error(truth, np.zeros(SPEC.shape)) is None


def test_floaters_are_surfaces_found_above_the_bare_table_only():
    box = trimesh.creation.box([0.1, 0.1, 0.05])
    box.apply_translation([0.0, 0.0, 0.025])
    truth = mesh_heightmap(box, SPEC)
    assert floater_fraction(truth, truth) == 0.0
    assert floater_fraction(np.full(SPEC.shape, np.nan), truth) == 0.0  # nothing found is the table, not a floater
    fog = truth.copy()
    fog[:4] = 0.2  # four rows of the table (none of them under the box) read 20 cm
    assert np.isclose(floater_fraction(fog, truth), 4 * 32 / (truth == 0).sum())
    assert floater_fraction(np.where(truth > 0, 0.3, truth), truth) == 0.0  # errors on the box are not floaters
    assert floater_fraction(truth, np.full(SPEC.shape, 0.05)) is None
