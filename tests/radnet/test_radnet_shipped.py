"""The Rad-Net that ships in the package loads with no argument and is confident on a lone upright glass."""

import numpy as np
import pytest

import radnet
from datasets.heightmap import gt_heightmap
from datasets.objects import make_glassware
from datasets.scene import Scene, SceneObject
from radnet.heightmap import HeightmapSpec

SPEC = HeightmapSpec(128, 0.0045)


@pytest.fixture(scope="module")
def shipped():
    return radnet.load().export()


@pytest.mark.parametrize("kind", ["tumbler", "tall_glass"])
@pytest.mark.parametrize("xy", [(0.05, -0.08), (-0.1, 0.06)])
def test_shipped_radnet_is_confident_on_a_lone_upright_glass(shipped, kind, xy):
    mesh = make_glassware(kind, np.random.default_rng(0))
    T = np.eye(4)
    T[:2, 3] = xy
    heightmap = gt_heightmap(Scene([SceneObject(1, kind, mesh, T, 0)]), SPEC)
    (grasp,) = radnet.predict(shipped, heightmap, SPEC.metres_per_px, k=1)
    rim_radius = float(np.hypot(*mesh.vertices[:, :2].T).max())
    assert np.hypot(grasp.x - xy[0], grasp.y - xy[1]) <= rim_radius + 0.005  # on the glass, not the table
    assert grasp.confidence > 0.9  # measured 0.987-0.992 (calibrated); an untrained net starts at the 0.1 prior


def test_shipped_radnet_leaves_a_speck_of_fog_and_keeps_the_glass(shipped):
    """A NeRF floater a few pixels wide tempts the net (it plans on it when specks are kept); dropped, it is gone."""
    from radnet import PredictConfig

    mesh = make_glassware("tumbler", np.random.default_rng(0))
    T = np.eye(4)
    T[:2, 3] = (0.05, -0.08)
    heightmap = gt_heightmap(Scene([SceneObject(1, "tumbler", mesh, T, 0)]), SPEC)
    heightmap[40:43, 30:33] = 0.3  # 3 × 3 px 0.3 m up, 0.13 m from the glass: the loop's NeRF floaters look so
    speck_x, speck_y = SPEC.pixel_to_world(np.array([31.0]), np.array([41.0]))

    def near_speck(grasps):
        return [g.confidence for g in grasps if np.hypot(g.x - speck_x[0], g.y - speck_y[0]) < 0.02]

    kept = PredictConfig(object_min_area_m2=0.0)
    assert max(near_speck(radnet.predict(shipped, heightmap, SPEC.metres_per_px, k=10, config=kept))) > 0.9  # 0.93
    grasps = radnet.predict(shipped, heightmap, SPEC.metres_per_px, k=10)
    assert grasps and not near_speck(grasps)
    assert np.hypot(grasps[0].x - 0.05, grasps[0].y + 0.08) < 0.05 and grasps[0].confidence > 0.9


def test_load_names_a_missing_shipped_checkpoint(monkeypatch, tmp_path):
    import radnet.model
    from configs import InputError

    monkeypatch.setattr(radnet.model, "SHIPPED_CHECKPOINT", tmp_path / "missing.ckpt")
    with pytest.raises(InputError, match="missing.ckpt"):
        radnet.model.load()


@pytest.mark.parametrize("seed", [0, 1])
def test_shipped_radnet_passes_evo_nerf_d3_on_ground_truth_depth(shipped, seed):
    """Evo-NeRF D.3: confident on upright tumblers, not on upside-down ones (the labels have no grasp there)."""
    from evonerf.declutter.d3 import _peaks, d3_scene
    from radnet.inference import predict_maps

    scene, poses = d3_scene(np.random.default_rng(seed))
    peaks = np.array(_peaks(predict_maps(shipped, gt_heightmap(scene, SPEC), SPEC.metres_per_px), scene, SPEC))
    upright = np.array([p == "upright" for p in poses])
    # measured on seeds 0-2: upright 0.951-0.988, upside down 0.005-0.010
    assert peaks[upright].mean() >= 0.7 and peaks[~upright].max() <= 0.15, peaks
