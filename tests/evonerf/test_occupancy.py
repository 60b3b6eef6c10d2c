"""Occupancy grid: Instant-NGP's decayed-max rule, the occupied threshold, cells no camera sees."""

import numpy as np
import torch

from evonerf.camera import look_at
from evonerf.nerf.occupancy import UNSEEN, OccupancyGrid


def _grid():
    return OccupancyGrid(torch.tensor([-1.0, -1.0, -1.0]), 2.0, 8, dt_min=0.01, decay=0.95, threshold=0.01)


def _top_camera():
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])  # 53° field of view
    return K, look_at(np.array([0.0, 0.0, 1.5]), np.zeros(3)), 100, 100


def test_cells_no_camera_sees_stay_marked_and_empty():
    grid = _grid()
    assert (grid.values == UNSEEN).all()
    K, T, w, h = _top_camera()
    n_new = grid.mark_visible(K, T, w, h)
    assert 0 < n_new < 8**3
    assert grid.mark_visible(K, T, w, h) == 0  # re-marking the same view adds nothing
    seen = grid.values != UNSEEN
    # Straight below the camera is seen; a corner cell near the camera's height, far off-axis, is not.
    assert seen[4, 4, 0] and not seen[0, 0, 7]
    grid.update(lambda x: torch.full((x.shape[0],), 100.0), True, 0.25, torch.Generator().manual_seed(0))
    assert (grid.values[~seen] == UNSEEN).all() and not grid.occupied[~seen].any()
    assert grid.occupied[seen].all()
    # A new view from the side re-marks cells it sees for the next update.
    side = look_at(np.array([3.0, 0.0, 0.9]), np.array([0.0, 0.0, 0.9]))
    assert grid.mark_visible(K, side, w, h) > 0 and grid.pending.any()


def test_update_is_a_decayed_max():
    grid = _grid()
    grid.values.zero_()  # every cell seen
    g = torch.Generator().manual_seed(0)
    grid.update(lambda x: torch.where(x[:, 0] > 0, 3.0, 0.5), True, 0.25, g)
    right = grid.values[4:]
    torch.testing.assert_close(right, torch.full_like(right, 0.03))
    grid.update(lambda x: torch.full((x.shape[0],), 1.0), True, 0.25, g)
    # max(0.95 · 0.03, 0.01) on the right, max(0.95 · 0.005, 0.01) on the left.
    torch.testing.assert_close(grid.values[4:], torch.full_like(grid.values[4:], 0.0285))
    torch.testing.assert_close(grid.values[:4], torch.full_like(grid.values[:4], 0.01))
    # Occupied above min(0.01, mean): the mean is 0.01925, so 0.01 is the threshold, strictly above.
    assert grid.occupied[4:].all() and not grid.occupied[:4].any()


def test_after_warmup_unevaluated_cells_decay():
    grid = _grid()
    grid.values.fill_(1.0)
    grid.update(lambda x: torch.zeros(x.shape[0]), False, 0.0, torch.Generator().manual_seed(0))
    torch.testing.assert_close(grid.values, torch.full_like(grid.values, 0.95))


def test_sample_marches_occupied_cells_only():
    grid = _grid()
    grid.values.zero_()
    grid.values[6, 4, 4] = 1.0
    grid.refresh()
    from evonerf.nerf.render import step_boundaries

    o = torch.tensor([[-0.9, 0.1, 0.1], [-0.9, -0.6, 0.1]])
    d = torch.tensor([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    t_starts, t_ends, idx = grid.sample(o, d, step_boundaries(0, 3, 0, 0.01, 0.01))
    x = o[0, 0] + 0.5 * (t_starts + t_ends)
    assert (idx == 0).all() and (x > 0.5).all() and (x < 0.75).all()


def test_cells_outside_the_allowed_boxes_are_never_seen_nor_sampled():
    grid = _grid()  # 25 cm cells over [-1, 1]^3
    grid.allow_only([(np.array([-1.0, -1.0, -0.1]), np.array([1.0, 1.0, 0.1]))])  # a slab about z = 0
    assert grid.allowed[:, :, 3:5].all() and not grid.allowed[:, :, :3].any() and not grid.allowed[:, :, 5:].any()
    K, T, w, h = _top_camera()
    grid.mark_visible(K, T, w, h)
    grid.update(lambda x: torch.full((x.shape[0],), 100.0), True, 0.25, torch.Generator().manual_seed(0))
    assert grid.occupied[4, 4, 3:5].all() and not grid.occupied[4, 4, 5:].any()
    # a ray straight down samples only the slab: the dense field above it is free space
    t_starts, _, _ = grid.sample(torch.tensor([[0.1, 0.1, 0.9]]), torch.tensor([[0.0, 0.0, -1.0]]), _boundaries())
    heights = 0.9 - t_starts
    assert t_starts.numel() > 0 and (heights.abs() <= 0.25 + 1e-6).all()


def _boundaries():
    from evonerf.nerf.render import step_boundaries

    return step_boundaries(0.0, 2.0, 0.0, 0.01, 0.01)
