"""predict(): NaN fill rule, masking, NMS, world-frame pixel conversion and its errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import radnet
from configs import InputError
from radnet import PredictConfig, RadNet, RadNetConfig
from radnet.inference import drop_specks, extract_patches, fill_heightmap, nms_peaks, rank_candidates


@pytest.fixture(scope="module")
def net() -> RadNet:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        # no geometry head: the hand fits every grasp to the heightmap (the head's own test patches it in)
        config = RadNetConfig(location_widths=(2, 2), rotation_widths=(1, 1, 1, 1), patch_px=16, grasp_geometry=False)
        return RadNet(config).eval()


def test_fill_rule():
    h = np.array([[np.nan, -0.01], [0.1, 2.0]], dtype=np.float32)
    np.testing.assert_allclose(fill_heightmap(h, 0.35), [[0.0, 0.0], [0.1, 0.35]], rtol=1e-6)
    assert np.isnan(h[0, 0])  # the input is not modified


def test_specks_smaller_than_the_area_read_as_nothing_seen():
    h = np.full((32, 32), np.nan, dtype=np.float32)
    h[:4, 20:] = 0.0  # bare table
    h[1:5, 1:5] = 0.3  # 16 px: at 4.5 mm a pixel 3.2 cm², under the 4 cm² default — a speck
    h[8:13, 1:6] = 0.05  # 25 px: kept
    h[np.arange(8, 32), np.arange(8, 32)] = 0.02  # 24 px joined only at their corners: one object, kept
    h[20, 1] = 0.004  # lower than an object: table, kept as it is
    out = drop_specks(h, 0.0045)
    assert h[1, 1] == np.float32(0.3)  # the input is not modified
    np.testing.assert_array_equal(np.isnan(out), np.isnan(h) | (h == np.float32(0.3)))
    np.testing.assert_array_equal(out[np.isfinite(out)], h[np.isfinite(out)])
    np.testing.assert_array_equal(drop_specks(h, 0.01), h)  # the area is in square metres: 16 cm² at 1 cm a pixel
    np.testing.assert_array_equal(drop_specks(h, 0.0045, PredictConfig(object_min_area_m2=0.0)), h)
    with pytest.raises(InputError, match="object_min_area_m2"):
        drop_specks(h, 0.0045, PredictConfig(object_min_area_m2=-1.0))


def test_nms_keeps_separated_peaks():
    score = np.full((10, 10), -np.inf)
    score[2, 2], score[2, 3], score[7, 7] = 0.9, 0.8, 0.5
    assert nms_peaks(score, 3, radius_px=2) == [(2, 2), (7, 7)]


def test_extract_patches_centres_and_pads():
    h = torch.arange(36, dtype=torch.float32).reshape(1, 1, 6, 6)
    p = extract_patches(h, torch.tensor([[0, 2, 3], [0, 0, 0]]), 3)
    assert p.shape == (2, 1, 3, 3)
    assert p[0, 0, 1, 1] == h[0, 0, 2, 3]
    assert p[1, 0, 0, 0] == 0 and p[1, 0, 1, 1] == h[0, 0, 0, 0]


def test_predict_returns_world_grasps_on_objects_only(net):
    h = np.zeros((32, 32), dtype=np.float32)
    h[8:10, 20:22] = 0.08  # one 2 cm block, narrow enough for the hand at any angle; the rest table or unseen
    h[0:4, 0:4] = np.nan
    grasps = radnet.predict(net, h, 0.01, k=4, config=PredictConfig(nms_radius_px=1), centre_xy=(0.5, -0.25))
    assert 1 <= len(grasps) <= 4
    for g in grasps:
        u = (g.x - 0.5) / 0.01 + 16 - 0.5
        v = -(g.y + 0.25) / 0.01 + 16 - 0.5
        assert 20 <= round(u) < 22 and 8 <= round(v) < 10  # only object pixels
        assert 0.0 <= g.confidence <= 1.0
        assert 0.0 <= g.theta < math.pi
        # fitted by radnet.hand: the palm (40 mm fingers, 3 mm clearance) just clears the 8 cm block, pads 10 mm up
        assert g.z == pytest.approx(0.044 + 0.01)
        assert 0.015 <= g.width <= 0.03  # across the 2 cm block, a pixel either way


def test_the_geometry_head_sets_each_grasps_height_and_width(net, monkeypatch):
    """With grasp_height net, the grasp is taken at its bin's predicted pad height and width, not the fit's."""
    h = np.zeros((32, 32), dtype=np.float32)
    h[8:14, 14:20] = 0.08  # a 6 cm block: wider than the stroke, so the heightmap's fit refuses it at every angle
    monkeypatch.setattr(net, "location", lambda x: torch.where(x > 0.07, 2.0, -5.0))

    def rotation_heads(patches):
        logits = torch.zeros(len(patches), net.bins)
        logits[:, 2] = 3.0
        geometry = torch.zeros(len(patches), 2, net.bins)
        geometry[:, 0], geometry[:, 1] = 0.065, 0.004  # pad heights, widths: bin 2's are these
        geometry[:, 0, 2], geometry[:, 1, 2] = 0.07, 0.006
        return logits, geometry

    monkeypatch.setattr(net, "rotation_heads", rotation_heads)
    assert radnet.predict(net, h, 0.01, config=PredictConfig(grasp_height="fit")) == []
    (grasp,) = radnet.predict(net, h, 0.01, config=PredictConfig(grasp_height="net"))
    assert grasp.theta == pytest.approx(2 * math.pi / net.bins)
    assert grasp.z == pytest.approx(0.07) and grasp.width == pytest.approx(0.006)


def test_a_clear_angle_outranks_a_slightly_likelier_location():
    location, rotation = torch.tensor([2.0, 1.5]), torch.zeros(2, 8)
    rotation[1, 3] = 4.0  # the second peak's angle is clear, the first's is a coin toss
    score, best_bin = rank_candidates(location, rotation)
    assert score.argmax() == 1 and best_bin[1] == 3
    np.testing.assert_allclose(score, [torch.sigmoid(torch.tensor(2.0)) * 0.5, 0.8176 * 0.9820], rtol=1e-3)


def test_predict_returns_its_grasps_in_rank_order_with_the_location_confidence(net, monkeypatch):
    h = np.zeros((32, 32), dtype=np.float32)
    h[8:10, 20:22] = 0.08  # block A: the likelier location, no clear angle
    h[20:22, 8:10] = 0.06  # block B: a little less likely, one clear angle
    monkeypatch.setattr(net, "location", lambda x: torch.where(x > 0.07, 2.0, torch.where(x > 0.05, 1.5, -5.0)))
    centre = net.config.patch_px // 2

    def rotation_heads(patches):
        logits = torch.zeros(len(patches), net.bins)
        logits[:, 3] = torch.where((patches[:, 0, centre, centre] - 0.06).abs() < 1e-3, 4.0, 0.0)
        return logits, None

    monkeypatch.setattr(net, "rotation_heads", rotation_heads)
    first, second = radnet.predict(net, h, 0.01, k=2)
    assert first.y < second.y  # B (rows 20-21 lie further towards -y) first
    assert first.theta == pytest.approx(3 * math.pi / net.bins)
    assert first.confidence < second.confidence  # each keeps its location's calibrated probability


def test_predict_grasps_only_inside_the_workspace(net):
    h = np.zeros((64, 64), dtype=np.float32)
    h[30:32, 1:3] = 0.08  # a block at x = -0.30 m: outside the ±0.26 m where objects can be (fog gathers there)
    assert radnet.predict(net, h, 0.01, k=3) == []
    h[30:32, 40:42] = 0.08  # and one at x = +0.09 m
    grasps = radnet.predict(net, h, 0.01, k=3)
    assert grasps and all(abs(g.x) <= PredictConfig().workspace_half_m for g in grasps)


def test_predict_refuses_heightmaps_that_are_not_metric_heights(net):
    with pytest.raises(InputError, match="nothing was seen"):
        radnet.predict(net, np.full((32, 32), np.nan, dtype=np.float32), 0.01)
    millimetres = np.zeros((32, 32), dtype=np.float32)
    millimetres[8:10, 20:22] = 80.0
    with pytest.raises(InputError, match="must be in metres above the table"):
        radnet.predict(net, millimetres, 0.01)


def test_predict_errors(net):
    with pytest.raises(InputError, match="square"):
        radnet.predict(net, np.zeros((32, 16), dtype=np.float32), 0.01)
    with pytest.raises(InputError, match="multiple of 2"):
        radnet.predict(net, np.zeros((31, 31), dtype=np.float32), 0.01)
