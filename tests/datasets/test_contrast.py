import numpy as np

from datasets.contrast import object_contrast


def _view(grey_table: float, objects: dict[int, tuple[int, int, int, float]], size: int = 64):
    """A grey table with square objects {id: (row, col, side, grey)}; returns the image and its id mask."""
    image = np.full((size, size, 3), grey_table)
    mask = np.zeros((size, size), np.uint8)
    for object_id, (row, col, side, grey) in objects.items():
        image[row : row + side, col : col + side] = grey
        mask[row : row + side, col : col + side] = object_id
    return image, mask


def test_contrast_is_an_objects_grey_against_the_table_beside_it():
    dark, mask = _view(0.5, {1: (10, 10, 12, 0.35), 2: (40, 40, 12, 0.5)})
    # a view where the table is lit twice as bright counts by its ratio, not its grey; the median over the views
    # keeps one where object 1 lies in deep shadow (0.1) from moving its figure
    bright, mask2 = _view(1.0, {1: (20, 30, 12, 0.1), 2: (44, 4, 12, 1.0)})
    contrast = object_contrast([dark, bright, dark], [mask, mask2, mask])
    assert contrast.keys() == {1, 2}
    np.testing.assert_allclose([contrast[1], contrast[2]], [0.7, 1.0])


def test_the_ring_is_table_only_and_a_speck_does_not_count():
    # object 2 touches object 1: its pixels must not enter object 1's ring, or 1 would read brighter than it is
    image, mask = _view(0.4, {1: (10, 10, 12, 0.2), 2: (10, 22, 12, 0.9), 3: (50, 50, 3, 0.0)})
    contrast = object_contrast([image], [mask])
    np.testing.assert_allclose([contrast[1], contrast[2]], [0.5, 2.25])
    assert 3 not in contrast  # 9 px: fewer than min_pixels
