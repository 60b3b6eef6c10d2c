import numpy as np
import pytest
import trimesh

from datasets.objects import GLASSWARE_KINDS, MeshError, load_mesh, load_objects_dir, make_glassware

# (smallest, largest) plausible extent of each kind along its largest axis, metres.
PLAUSIBLE_SIZE_M = {
    "wineglass": (0.13, 0.23),
    "tumbler": (0.07, 0.10),
    "tall_glass": (0.12, 0.18),
    "plastic_cup": (0.08, 0.125),
    "bowl": (0.10, 0.16),
    "square_bowl": (0.10, 0.16),
    "lightbulb": (0.08, 0.13),
    "tape_dispenser": (0.11, 0.17),
}


def test_every_required_kind_exists():
    assert set(PLAUSIBLE_SIZE_M) == set(GLASSWARE_KINDS)


@pytest.mark.parametrize("kind", GLASSWARE_KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_glassware_is_a_watertight_solid_of_plausible_size(kind, seed):
    mesh = make_glassware(kind, np.random.default_rng(seed))
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0  # outward normals: inward ones give a negative volume
    lo, hi = PLAUSIBLE_SIZE_M[kind]
    assert lo <= mesh.extents.max() <= hi
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # stands on z = 0


@pytest.mark.parametrize("kind", GLASSWARE_KINDS)
def test_glassware_is_watertight_for_every_seed(kind):
    # Seeds 11 and 61 once gave lightbulbs pinched at the axis (2 of 100; scenes failed to label).
    assert all(make_glassware(kind, np.random.default_rng(seed)).is_watertight for seed in range(100))


@pytest.mark.parametrize("kind", ["wineglass", "tumbler", "tall_glass", "plastic_cup", "bowl"])
def test_glass_has_a_thin_wall(kind):
    """A ray down the side of a glass crosses the wall twice within a few millimetres."""
    mesh = make_glassware(kind, np.random.default_rng(0))
    radius = mesh.extents[0] / 2
    z = mesh.bounds[1, 2] - 0.005  # just under the rim
    hits, _, _ = mesh.ray.intersects_location([[-1.0, 0.0, z]], [[1.0, 0.0, 0.0]])
    xs = np.sort(hits[:, 0])
    assert len(xs) == 4  # outer, inner, inner, outer
    wall = xs[1] - xs[0]
    assert 0.0005 < wall < 0.006
    assert xs[0] == pytest.approx(-radius, abs=0.01)


def test_same_rng_seed_same_mesh():
    a = make_glassware("wineglass", np.random.default_rng(5))
    b = make_glassware("wineglass", np.random.default_rng(5))
    c = make_glassware("wineglass", np.random.default_rng(6))
    assert np.array_equal(a.vertices, b.vertices)
    assert not np.array_equal(a.vertices, c.vertices)


def test_unknown_kind_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown glassware kind 'teapot'"):
        make_glassware("teapot", np.random.default_rng(0))


def test_load_mesh_round_trip(tmp_path):
    path = tmp_path / "cup.stl"
    make_glassware("tumbler", np.random.default_rng(0)).export(path)
    mesh = load_mesh(path)
    assert mesh.is_watertight and mesh.volume > 0


def test_load_mesh_fixes_inward_normals(tmp_path):
    box = trimesh.creation.box([0.05, 0.05, 0.05])
    box.invert()
    box.export(tmp_path / "inside_out.ply")
    assert load_mesh(tmp_path / "inside_out.ply").volume > 0


def test_broken_mesh_names_file_and_reason(tmp_path):
    box = trimesh.creation.box([0.05, 0.05, 0.05])
    holed = trimesh.Trimesh(box.vertices, box.faces[:-2])
    path = tmp_path / "holed.stl"
    holed.export(path)
    with pytest.raises(MeshError, match=r"holed\.stl.*not watertight"):
        load_mesh(path)


def test_mesh_in_millimetres_is_rejected(tmp_path):
    path = tmp_path / "mm.obj"
    trimesh.creation.box([50.0, 50.0, 80.0]).export(path)
    with pytest.raises(MeshError, match=r"mm\.obj.*metres"):
        load_mesh(path)


def test_unreadable_and_missing_files(tmp_path):
    garbage = tmp_path / "garbage.obj"
    garbage.write_text("this is not a mesh\n")
    with pytest.raises(MeshError, match="garbage.obj"):
        load_mesh(garbage)
    with pytest.raises(MeshError, match="no such mesh file"):
        load_mesh(tmp_path / "missing.stl")


def test_objects_dir(tmp_path):
    with pytest.raises(MeshError, match="contains no"):
        load_objects_dir(tmp_path)
    make_glassware("bowl", np.random.default_rng(0)).export(tmp_path / "b.stl")
    make_glassware("tumbler", np.random.default_rng(0)).export(tmp_path / "a.obj")
    assert list(load_objects_dir(tmp_path)) == ["a", "b"]
