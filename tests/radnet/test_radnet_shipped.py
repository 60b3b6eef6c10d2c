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
    assert grasp.confidence > 0.9  # measured 0.97-1.0; an untrained net of this architecture gives about 0.6


def test_load_names_a_missing_shipped_checkpoint(monkeypatch, tmp_path):
    import radnet.model
    from configs import InputError

    monkeypatch.setattr(radnet.model, "SHIPPED_CHECKPOINT", tmp_path / "missing.ckpt")
    with pytest.raises(InputError, match="missing.ckpt"):
        radnet.model.load()
