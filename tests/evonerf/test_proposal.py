"""The proposal sampler: inverse-CDF resampling, the interlevel loss, and the trainer on proposals."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from nerf_scenes import COARSE, add_views, ring_cameras

from evonerf.nerf.proposal import dense_weights, interlevel_loss, sample_pdf
from evonerf.nerf.trainer import NeRFTrainer


def _edges(n: int, rays: int = 1) -> torch.Tensor:
    return torch.linspace(0.0, 1.0, n + 1).expand(rays, n + 1).contiguous()


def test_uniform_weights_resample_to_uniform_edges():
    edges = sample_pdf(_edges(10), torch.ones(1, 10), 4, padding=0.0)
    np.testing.assert_allclose(edges[0].numpy(), (np.arange(5) + 0.5) / 5, atol=1e-6)


def test_resampling_follows_the_weights():
    weights = torch.zeros(3, 10)
    weights[:, 6] = 1.0  # all mass in [0.6, 0.7]
    generator = torch.Generator().manual_seed(0)
    edges = sample_pdf(_edges(10, 3), weights, 32, padding=0.0, generator=generator)
    assert ((edges >= 0.6) & (edges <= 0.7)).all()
    assert (edges[:, 1:] >= edges[:, :-1]).all()
    padded = sample_pdf(_edges(10, 3), weights, 32, padding=0.1, generator=generator)  # half the mass is padding
    inside = ((padded >= 0.6) & (padded <= 0.7)).float().mean()
    assert 0.45 < float(inside) < 0.65


def test_interlevel_loss_is_zero_for_a_bounding_proposal_and_positive_otherwise():
    field_edges = _edges(8)
    field_weights = torch.zeros(1, 8)
    field_weights[0, 5] = 0.9  # the surface in [0.625, 0.75]
    coarse = _edges(4)
    covering = torch.tensor([[0.0, 0.0, 0.95, 0.0]], requires_grad=True)  # [0.5, 0.75] holds the mass
    assert float(interlevel_loss(field_edges, field_weights, coarse, covering).detach()) == 0.0
    elsewhere = torch.tensor([[0.95, 0.0, 0.0, 0.0]], requires_grad=True)
    loss = interlevel_loss(field_edges, field_weights, coarse, elsewhere)
    assert float(loss.detach()) > 0.5
    loss.backward()
    assert elsewhere.grad[0, 2] < 0  # more mass over the surface lowers the loss


def test_dense_weights_of_an_opaque_interval():
    edges = _edges(4)
    sigmas = torch.tensor([[0.0, 1e4, 0.0, 5.0]])
    w = dense_weights(edges, sigmas)
    np.testing.assert_allclose(w[0].numpy(), [0.0, 1.0, 0.0, 0.0], atol=1e-6)


def _proposal_trainer(cameras, seed: int = 3) -> NeRFTrainer:
    return add_views(NeRFTrainer(dataclasses.replace(COARSE, sampler="proposal"), seed=seed), cameras)


def test_trainer_on_proposals_learns_renders_and_repeats():
    cameras = ring_cameras(8)
    runs = []
    for _ in range(2):
        trainer = _proposal_trainer(cameras)
        first = trainer.train(1)["psnr"]
        last = trainer.train(150)["psnr"]
        runs.append((first, last, trainer.render_depth(cameras[0])))
    assert runs[0][1] > runs[0][0] + 2.0
    assert runs[0][2].shape == (cameras[0].height, cameras[0].width)
    np.testing.assert_array_equal(runs[0][2], runs[1][2])


def test_the_proposals_loss_does_not_move_the_cameras():
    trainer = _proposal_trainer(ring_cameras(4))
    *_, levels = trainer._training_samples()
    assert len(levels) == 2 and levels[0][1].requires_grad
    sum(weights.sum() for _, weights in levels).backward()
    assert all(delta.grad is None or not delta.grad.any() for delta in trainer.pose_deltas)
    assert trainer.proposal.networks[0].mlp[0].weight.grad.abs().sum() > 0
