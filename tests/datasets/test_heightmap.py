"""Ground-truth heightmaps of meshes, the error of a heightmap over the objects' footprints (all, each), floaters."""

import numpy as np
import trimesh

from datasets.heightmap import floater_fraction, footprint_error, gt_heightmap, mesh_heightmap, object_errors
from datasets.scene import Scene, SceneObject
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


def test_each_object_gets_its_own_footprint_error_and_how_it_rests():
    tall, low = trimesh.creation.box([0.06, 0.06, 0.08]), trimesh.creation.box([0.06, 0.06, 0.03])
    upright = np.eye(4)
    upright[:3, 3] = [-0.08, 0.0, 0.04]
    upside_down = np.diag([1.0, -1.0, -1.0, 1.0])  # half a turn about x: its +z points down
    upside_down[:3, 3] = [0.08, 0.0, 0.015]
    scene = Scene([SceneObject(1, "tumbler", tall, upright), SceneObject(2, "bowl", low, upside_down)])
    truth = gt_heightmap(scene, SPEC)
    assert [o["median_abs_error_m"] for o in object_errors(truth, scene, SPEC)] == [0.0, 0.0]
    seen_through = np.where(np.abs(mesh_heightmap(scene.objects[1].world_mesh(), SPEC) - 0.03) < 1e-6, np.nan, truth)
    tall_record, low_record = object_errors(seen_through, scene, SPEC)
    assert (tall_record["kind"], tall_record["resting"], tall_record["median_error_m"]) == ("tumbler", "upright", 0.0)
    assert (low_record["resting"], low_record["footprint_px"]) == ("upside_down", 36)  # 6 × 6 cells of 1 cm
    assert np.isclose(low_record["median_error_m"], -0.03)  # read as the bare table
    assert object_errors(truth, Scene([]), SPEC) == []


def test_an_upright_cup_read_filled_keeps_its_crest_and_one_seen_through_loses_it():
    wall = trimesh.creation.annulus(0.032, 0.04, 0.08)
    wall.apply_translation([0.0, 0.0, 0.04])
    base = trimesh.creation.cylinder(0.032, 0.02)
    base.apply_translation([0.0, 0.0, 0.01])
    cup = SceneObject(1, "tumbler", trimesh.util.concatenate([wall, base]), np.eye(4))
    truth = gt_heightmap(Scene([cup]), SPEC)
    inside = np.isclose(truth, 0.02)
    rim = np.isclose(truth, 0.08)
    assert inside.sum() > rim.sum() > 0
    filled = np.where(inside, 0.08, truth)  # the NeRF's way with an upright glass
    (record,) = object_errors(filled, Scene([cup]), SPEC)
    assert np.isclose(record["median_error_m"], 0.06) and record["crest_error_m"] == 0.0
    rim_low = np.where(rim, 0.05, truth)  # a rim read 3 cm low: a finger sent down onto it
    (record,) = object_errors(rim_low, Scene([cup]), SPEC)
    assert record["median_error_m"] == 0.0 and np.isclose(record["crest_error_m"], -0.03)
