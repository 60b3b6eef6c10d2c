"""Ground-truth heightmaps of meshes, and the error of a heightmap over the objects' footprints."""

import numpy as np
import trimesh

from datasets.heightmap import footprint_error, mesh_heightmap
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
