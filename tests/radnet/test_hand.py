"""radnet.hand: known fits on synthetic heightmaps (blocks, walls, rims), and grasps placed at a given height."""

import math

import numpy as np
import pytest

from configs import InputError
from radnet.hand import FitConfig, GripperConfig, fit_top_down, place_top_down
from radnet.heightmap import HeightmapSpec

SPEC = HeightmapSpec(64, 0.0025)
GRIPPER, FIT = GripperConfig(), FitConfig()


def _box(heightmap, x0, x1, y0, y1, height):
    """Raise the world rectangle [x0, x1] × [y0, y1] to `height` (in place) and return the map."""
    x, y = SPEC.pixel_centres_world()
    heightmap[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = height
    return heightmap


def _fit(heightmap, x, y, theta):
    u, v = SPEC.world_to_pixel(np.array([x]), np.array([y]))
    return fit_top_down(heightmap, SPEC, u, v, np.array([theta]), GRIPPER, FIT)


def _lowest_tip(top_m):
    """The lowest tip height on the level grid at which the palm clears a top at `top_m`."""
    need = max(top_m - GRIPPER.finger_length_m + FIT.clearance_m, FIT.table_clearance_m)
    return (
        FIT.table_clearance_m + math.ceil((need - FIT.table_clearance_m) / FIT.level_step_m - 1e-9) * FIT.level_step_m
    )


def test_a_block_is_taken_on_its_middle_as_low_as_the_palm_allows():
    h = _box(np.zeros(SPEC.shape, np.float32), -0.015, 0.015, -0.03, 0.03, 0.06)  # 3 cm across x, 6 cm tall
    fitted = _fit(h, 0.008, 0.01, 0.0)  # off-centre along the closing axis
    assert fitted.valid[0]
    x, y = SPEC.pixel_to_world(fitted.u, fitted.v)
    assert x[0] == pytest.approx(0.0, abs=SPEC.metres_per_px)  # moved onto the run's middle
    assert y[0] == pytest.approx(0.01, abs=1e-9)  # across the axis it stays
    assert fitted.width[0] == pytest.approx(0.03, abs=SPEC.metres_per_px)
    assert fitted.opening[0] == pytest.approx(fitted.width[0] + 2 * GRIPPER.open_margin_m)
    assert fitted.z[0] == pytest.approx(_lowest_tip(0.06) + GRIPPER.pad_length_m / 2)
    low = _box(np.zeros(SPEC.shape, np.float32), -0.015, 0.015, -0.03, 0.03, 0.02)
    assert _fit(low, 0.0, 0.0, 0.0).z[0] == pytest.approx(FIT.table_clearance_m + GRIPPER.pad_length_m / 2)


def test_too_wide_or_turned_onto_the_long_side_does_not_fit():
    h = _box(np.zeros(SPEC.shape, np.float32), -0.015, 0.015, -0.03, 0.03, 0.06)
    assert not _fit(h, 0.0, 0.0, math.pi / 2).valid[0]  # 6 cm along the closing axis: more than the stroke
    assert not _fit(np.zeros(SPEC.shape, np.float32), 0.0, 0.0, 0.0).valid[0]  # nothing to close on


def test_a_taller_neighbour_under_an_open_finger_lifts_or_refuses_the_grasp():
    h = _box(np.zeros(SPEC.shape, np.float32), -0.01, 0.01, -0.03, 0.03, 0.03)
    alone = _fit(h, 0.0, 0.0, 0.0)
    _box(h, 0.018, 0.024, -0.03, 0.03, 0.025)  # a 2.5 cm wall where the open +x finger comes down
    beside = _fit(h, 0.0, 0.0, 0.0)
    assert alone.valid[0] and beside.valid[0]
    assert beside.z[0] >= 0.025 + FIT.clearance_m + GRIPPER.pad_length_m / 2 - 1e-9 > alone.z[0]
    _box(h, 0.018, 0.024, -0.03, 0.03, 0.2)  # now taller than the block: no height clears it
    assert not _fit(h, 0.0, 0.0, 0.0).valid[0]


def test_pinches_a_rim_whatever_lies_inside():
    x, y = SPEC.pixel_centres_world()
    r = np.hypot(x, y)
    h = np.where((r > 0.03) & (r < 0.034), 0.08, 0.0).astype(np.float32)  # a 7 cm wide cylinder shell
    h[r <= 0.03] = 0.01  # its floor
    fitted = _fit(h, 0.032, 0.0, 0.0)
    assert fitted.valid[0]
    assert fitted.width[0] < 0.01
    assert fitted.z[0] == pytest.approx(_lowest_tip(0.08) + GRIPPER.pad_length_m / 2)
    assert not _fit(h, 0.0, 0.0, 0.0).valid[0]  # the floor: the 7 cm cup is wider than the stroke


def test_unseen_is_table_and_bad_shapes_are_errors():
    h = _box(np.full(SPEC.shape, np.nan, np.float32), -0.015, 0.015, -0.03, 0.03, 0.06)
    assert _fit(h, 0.0, 0.0, 0.0).valid[0]
    with pytest.raises(InputError, match="shape"):
        fit_top_down(np.zeros((10, 10)), SPEC, [0.0], [0.0], [0.0], GRIPPER)
    with pytest.raises(InputError, match="finger_length_m"):
        fit_top_down(h, SPEC, [0.0], [0.0], [0.0], GripperConfig(finger_length_m=0.0))


def _place(heightmap, x, y, theta, z, width):
    u, v = SPEC.world_to_pixel(np.array([x]), np.array([y]))
    return place_top_down(heightmap, SPEC, u, v, [theta], [z], [width], GRIPPER, FIT)


def test_a_rim_pinch_into_a_glass_the_nerf_filled_is_placed_where_the_fit_refuses_it():
    x, y = SPEC.pixel_centres_world()
    filled = np.where(np.hypot(x, y) < 0.034, 0.08, 0.0).astype(np.float32)  # a 7 cm glass read solid to its rim
    assert not _fit(filled, 0.032, 0.0, 0.0).valid[0]  # solid, it is wider than the stroke
    placed = _place(filled, 0.032, 0.0, 0.0, 0.07, 0.004)  # pads 1 cm under the rim, on the 4 mm wall
    assert placed.valid[0]
    px, py = SPEC.pixel_to_world(placed.u, placed.v)
    assert (px[0], py[0]) == pytest.approx((0.032, 0.0))  # where it was asked, not re-centred on the fill
    assert placed.z[0] == 0.07 and placed.width[0] == pytest.approx(0.004)
    assert placed.opening[0] == pytest.approx(0.004 + 2 * GRIPPER.open_margin_m)
    np.testing.assert_allclose(SPEC.pixel_to_world(*placed.contacts_uv[0].T)[0], [0.030, 0.034], atol=1e-9)


def test_a_placed_grasp_keeps_the_checks_the_tops_decide():
    x, y = SPEC.pixel_centres_world()
    glass = np.where(np.hypot(x, y) < 0.034, 0.08, 0.0).astype(np.float32)
    pad = GRIPPER.pad_length_m / 2
    palm_low = 0.08 - GRIPPER.finger_length_m + FIT.clearance_m + pad  # the lowest pads the palm allows over the rim
    assert _place(glass, 0.032, 0.0, 0.0, palm_low + 0.001, 0.004).z[0] == pytest.approx(palm_low + 0.001)
    assert _place(glass, 0.032, 0.0, 0.0, palm_low - 0.01, 0.004).z[0] == pytest.approx(palm_low)  # raised
    table = np.zeros(SPEC.shape, np.float32)
    assert _place(table, 0.0, 0.0, 0.0, 0.0, 0.01).z[0] == pytest.approx(FIT.table_clearance_m + pad)  # over it
    stroke = GRIPPER.max_width_m - 2 * FIT.clearance_m
    assert _place(table, 0.0, 0.0, 0.0, 0.03, stroke).valid[0]
    assert not _place(table, 0.0, 0.0, 0.0, 0.03, stroke + 0.001).valid[0]  # wider than the jaws open
    assert not _place(table, 0.0, 0.0, 0.0, np.nan, 0.01).valid[0]


def test_a_placed_grasp_needs_one_open_finger_clear_of_what_lies_under_it():
    x, y = SPEC.pixel_centres_world()
    filled = np.where(np.hypot(x, y) < 0.034, 0.08, 0.0).astype(np.float32)
    assert _place(filled, 0.032, 0.0, 0.0, 0.07, 0.004).valid[0]  # the outer finger comes down beside the glass
    assert not _place(filled, 0.0, 0.0, 0.0, 0.07, 0.004).valid[0]  # on top of the solid: both fingers land on it
