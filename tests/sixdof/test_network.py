"""The 6-DoF scorer: order-free over its points, reads the width, and round-trips through its checkpoint."""

import dataclasses

import pytest
import torch

from configs import InputError
from sixdof.config import SixDofConfig
from sixdof.network import SixDofNet, load, save

CONFIG = dataclasses.replace(SixDofConfig(), hidden=(16, 32), head=16)


def _net() -> SixDofNet:
    torch.manual_seed(0)
    net = SixDofNet(CONFIG)
    with torch.no_grad():  # non-trivial batch-norm statistics, so eval mode is not the identity
        for module in net.modules():
            if isinstance(module, torch.nn.BatchNorm1d):
                module.running_mean.uniform_(-0.5, 0.5)
                module.running_var.uniform_(0.5, 2.0)
    return net.eval()


def test_scores_do_not_depend_on_the_order_of_the_points():
    net = _net()
    context, widths = torch.randn(5, 64, 6), torch.rand(5) * 0.05
    shuffled = context[:, torch.randperm(64)]
    assert torch.allclose(net(context, widths), net(shuffled, widths), atol=1e-6)


def test_scores_depend_on_the_points_and_the_width():
    net = _net()
    context, widths = torch.randn(5, 64, 6), torch.full((5,), 0.02)
    base = net(context, widths)
    assert not torch.allclose(base, net(context * 0.5, widths))
    assert not torch.allclose(base, net(context, widths * 2))


def test_a_checkpoint_rebuilds_the_same_net(tmp_path):
    net = _net()
    path = save(net, tmp_path / "sixdof.ckpt")
    again = load(path)
    assert again.config == CONFIG
    context, widths = torch.randn(3, 32, 6), torch.rand(3) * 0.05
    assert torch.equal(net(context, widths), again(context, widths))


def test_bad_inputs_and_files_are_clear_errors(tmp_path):
    net = _net()
    with pytest.raises(InputError, match="points and"):
        net(torch.randn(2, 10, 3), torch.rand(2))
    with pytest.raises(InputError, match="does not exist"):
        load(tmp_path / "missing.ckpt")
    torch.save({"radnet": {}, "state_dict": {}}, tmp_path / "other.ckpt")
    with pytest.raises(InputError, match="not a 6-DoF"):
        load(tmp_path / "other.ckpt")
