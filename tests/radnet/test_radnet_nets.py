"""Equivariance of the two nets, export() against the equivariant modules, checkpoints and their errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy import ndimage

import radnet
from configs import InputError
from radnet import RadNet, RadNetConfig
from radnet.groups import angle_to_bin, bin_angles

SMALL = RadNetConfig(location_widths=(2, 4, 4), rotation_widths=(2, 2, 4, 4), patch_px=32)


@pytest.fixture(scope="module", params=[1, 2], ids=["full-resolution", "input-stride-2"])
def net(request) -> RadNet:
    with torch.random.fork_rng():
        torch.manual_seed(0)
        model = RadNet(dataclasses.replace(SMALL, location_input_stride=request.param))
    # non-trivial batch-norm statistics, so export() has something to get wrong
    model.train()
    with torch.no_grad():
        for _ in range(3):
            model.location(torch.rand(2, 1, 32, 32, generator=torch.Generator().manual_seed(1)) * 0.1)
            model.rotation(torch.rand(4, 1, 32, 32, generator=torch.Generator().manual_seed(2)) * 0.1)
    return model.eval()


def _blobs(size: int, seed: int) -> torch.Tensor:
    """A smooth random heightmap (rotations of it are well defined away from the border)."""
    rng = np.random.default_rng(seed)
    h = ndimage.gaussian_filter(rng.random((size, size)), 2.0) * 0.3
    v, u = np.mgrid[:size, :size] - (size - 1) / 2
    h *= (u**2 + v**2) < (0.45 * size) ** 2  # zero near the border: rotations do not cut the content
    return torch.tensor(h, dtype=torch.float32)[None, None]


def test_location_map_rotates_exactly_with_90_degree_turns(net):
    x = _blobs(32, 0)
    with torch.no_grad():
        y = net.location(x)
        for k in (1, 2, 3):
            y_rot = net.location(torch.rot90(x, k, (2, 3)))
            torch.testing.assert_close(y_rot, torch.rot90(y, k, (2, 3)), atol=1e-5, rtol=0)
    assert y.std() > 1e-3  # the map is not constant, so the check means something


def test_rotation_bins_shift_by_four_for_90_degrees(net):
    x = _blobs(32, 1)
    with torch.no_grad():
        r = net.rotation(x)
        r90 = net.rotation(torch.rot90(x, 1, (2, 3)))
    torch.testing.assert_close(r90, torch.roll(r, 4, dims=1), atol=1e-5, rtol=0)
    assert r.std() > 1e-4


def test_each_bins_grasp_geometry_turns_with_its_bin():
    """A 90° turn of the patch moves bin k's pad height and width to bin k + 4, unchanged."""
    x = _blobs(32, 5)
    with torch.random.fork_rng():
        torch.manual_seed(1)
        net = RadNet(SMALL)
    with torch.no_grad():
        net.rotation_net.geometry_fc.weights.mul_(100)  # undo the small start, so the bins differ
        net.eval()
        _, geometry = net.rotation_heads(x)
        _, geometry90 = net.rotation_heads(torch.rot90(x, 1, (2, 3)))
    assert geometry.shape == (1, 2, 8)
    torch.testing.assert_close(geometry90, torch.roll(geometry, 4, dims=2), atol=1e-7, rtol=0)
    assert (geometry - torch.roll(geometry, 4, dims=2)).abs().max() > 1e-5  # the roll moves something


def _smooth_disc(size: int, rng: np.random.Generator, sigma: float, radius: float) -> np.ndarray:
    """Gaussian-filtered noise, zero mean and unit std, faded to zero over 4 px outside `radius` (pixels)."""
    h = ndimage.gaussian_filter(rng.random((size, size)), sigma)
    v, u = np.mgrid[:size, :size] - (size - 1) / 2
    return (h - h.mean()) / h.std() * np.clip(radius - np.hypot(u, v), 0, 4) / 4


def _turn45(h: np.ndarray) -> torch.Tensor:
    # scipy.ndimage.rotate(+45°) turns the image counter-clockwise as imshow shows it, i.e. the world by +45°
    return torch.tensor(ndimage.rotate(h, 45, reshape=False, order=3), dtype=torch.float32)[None, None]


def test_45_degree_turn_rotates_the_location_map_approximately(net):
    # A 45° turn does not map the pixel grid onto itself, so equivariance is approximate. Tolerance, from
    # 4 net seeds × 3 heightmaps (BlurPool halvings): error / map range median 0.08, worst 0.39 (2×2 max pools:
    # median 0.16, worst 0.45). Asserted on this net's 3 heightmaps: each < 0.45, median < 0.25 (max pools: 0.37).
    # With an input stride of 2 the U-Net sees the heightmap halved: the same content at twice the pixels
    # gives it the same feature resolution as the full-resolution net at 32 px.
    s = net.location_net.input_stride
    n = 32 * s
    v, u = np.mgrid[:n, :n] - (n - 1) / 2
    inner = (u**2 + v**2) < (9.6 * s) ** 2  # away from the border, where the turned map has no counterpart
    ratios = []
    for seed in (7, 8, 9):
        h = ndimage.zoom(ndimage.gaussian_filter(np.random.default_rng(seed).random((32, 32)), 4.0), s, order=1)
        h = ((h - h.mean()) / h.std() * 0.03 + 0.05) * np.clip(12.8 * s - np.hypot(u, v), 0, 4 * s) / (4 * s)
        x = torch.tensor(h, dtype=torch.float32)[None, None]
        with torch.no_grad():
            y, y45 = net.location(x)[0, 0].numpy(), net.location(_turn45(h))[0, 0].numpy()
        error = np.abs(ndimage.rotate(y, 45, reshape=False, order=3) - y45)[inner].max()
        assert error < 0.5 * np.abs(np.rot90(y) - y45)[inner].max()  # much closer than a wrong (90°) answer
        ratios.append(error / np.ptp(y[inner]))
    assert max(ratios) < 0.45 and np.median(ratios) < 0.25, ratios


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_45_degree_turn_rolls_the_rotation_bins_by_two_approximately(seed):
    # Freshly initialised nets (batch norm = identity, so a zero background stays zero and zero padding adds no
    # square-shaped border response; batch-norm statistics fitted to non-zero-mean inputs do add one and can
    # spoil the 45° check: 1–10 of 10 over seeds). Measured on 10 smooth patches (σ 3 px, disc of radius 14 px)
    # for net seeds 0–3: the 2-bin roll was the nearest of the 8 rolls for 10, 9, 10, 8 of 10 patches; its
    # error, max over bins / the bins' range, had medians 0.21, 0.17, 0.15, 0.23 and worst cases 0.53–0.89.
    # (2×2 max pools to a 4×4 map and a square mean: nearest for ~5 of 10, median error ~0.7.)
    # Asserted: nearest in ≥ 8 of 10 patches, median error < 0.35.
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = RadNet(SMALL).eval()
    rng = np.random.default_rng(7)
    hits, errors = 0, []
    for _ in range(10):
        h = _smooth_disc(32, rng, 3.0, 14.0) * model.config.height_scale_m
        x = torch.tensor(h, dtype=torch.float32)[None, None]
        with torch.no_grad():
            r, r45 = model.rotation(x)[0].numpy(), model.rotation(_turn45(h))[0].numpy()
        d = np.array([np.abs(np.roll(r, k) - r45).max() for k in range(8)]) / np.ptp(r)
        hits += int(np.argmin(d) == 2)
        errors.append(d[2])
    assert hits >= 8, (hits, np.round(errors, 2))
    assert np.median(errors) < 0.35, np.round(errors, 2)


def test_bins_and_angles_agree():
    angles = bin_angles(8)
    assert angles[4] == pytest.approx(math.pi / 2)
    np.testing.assert_array_equal(angle_to_bin(angles, 8), np.arange(8))
    assert angle_to_bin(math.pi - 0.01, 8) == 0  # angles wrap modulo π


def test_export_matches_equivariant_module(net):
    exported = net.export()
    from e2cnn import nn as enn

    assert not any(isinstance(m, enn.EquivariantModule) for m in exported.modules())
    x = _blobs(32, 3)
    p = torch.rand(5, 1, 32, 32, generator=torch.Generator().manual_seed(4)) * 0.1
    with torch.no_grad():
        torch.testing.assert_close(exported.location(x), net.location(x), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(exported.rotation(p), net.rotation(p), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(exported.rotation_heads(p)[1], net.rotation_heads(p)[1], atol=1e-6, rtol=1e-5)
        # a patch of another size still gives 8 bins (spatial pooling before the 1×1 layer)
        assert exported.rotation(torch.rand(2, 1, 24, 24)).shape == (2, 8)


def test_default_net_shapes():
    net = RadNet()
    assert net.bins == 8
    with torch.no_grad():
        net.eval()
        assert net.location(torch.zeros(1, 1, 64, 64)).shape == (1, 1, 64, 64)
        assert net.rotation(torch.zeros(3, 1, 32, 32)).shape == (3, 8)


def test_wrong_input_shapes_are_input_errors(net):
    multiple = 4 * net.location_net.input_stride  # two halvings, after the input stride
    assert net.multiple_px == multiple
    with pytest.raises(InputError, match=f"multiples of {multiple}"):
        net.location(torch.zeros(1, 1, 30, 30))
    with pytest.raises(InputError, match=r"\(B, 1, H, W\)"):
        net.rotation(torch.zeros(1, 32, 32))


def test_checkpoint_round_trip_and_errors(net, tmp_path):
    path = radnet.save(net, tmp_path / "net.ckpt")
    loaded = radnet.load(path)
    assert loaded.config == net.config
    x = _blobs(32, 5)
    with torch.no_grad():
        torch.testing.assert_close(loaded.location(x), net.location(x))
    (tmp_path / "corrupt.ckpt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(InputError, match="cannot be read"):
        radnet.load(tmp_path / "corrupt.ckpt")
    with pytest.raises(InputError, match="does not exist"):
        radnet.load(tmp_path / "missing.ckpt")
    state = torch.load(path, weights_only=True)
    state["radnet"]["config"]["location_widths"] = [2, 4, 8]
    with pytest.raises(InputError, match="do not match its architecture"):
        radnet.load(state)
    with pytest.raises(InputError, match="not a Rad-Net checkpoint"):
        radnet.load({"state_dict": {}})
    # a checkpoint from before the geometry head names no grasp_geometry: it has none
    old = dataclasses.replace(net.config, grasp_geometry=False)
    with torch.random.fork_rng():
        plain = RadNet(old)
    state = torch.load(radnet.save(plain, tmp_path / "plain.ckpt"), weights_only=True)
    del state["radnet"]["config"]["grasp_geometry"]
    loaded = radnet.load(state)
    assert not loaded.has_geometry and loaded.rotation_heads(_blobs(32, 6))[1] is None
    with pytest.raises(InputError, match="version"):
        radnet.load({"radnet": {"version": 99, "config": {}}, "state_dict": {}})
