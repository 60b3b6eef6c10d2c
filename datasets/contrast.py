"""How much each object darkens what lies behind it in a capture's views: what a NeRF can see a glass by.

A NeRF explains an image with density that absorbs and emits. A clear glass that leaves the table seen through it
about as bright as the table around it (the light bulbs lying down on seeds 201–210: 0.89–1.04) gives it little to
put density on, and the heightmap reads through it; one that darkens it by a quarter or more (the upright cups,
tumblers and tall glasses there: 0.66–0.75) the field fills as a dark volume (README, "What the field sees glass by").
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

__all__ = ["RING_PX", "object_contrast"]

RING_PX = (2, 6)
"""the table ring an object is compared with: the pixels 2 to 6 px from its mask — near enough to be lit alike, far
enough that the render's antialiased edge is not in it"""


def object_contrast(images: list[np.ndarray], masks: list[np.ndarray], min_pixels: int = 30) -> dict[int, float]:
    """Each object's mean grey over its mask divided by that of the table in a ring around it, median over the views.

    Args:
        images: (H, W, 3) colours in [0, 1], one a view.
        masks: (H, W) object ids (0: the table or the background), one a view.
        min_pixels: a view where an object shows on fewer pixels, or its ring on fewer, does not count for it.

    Returns:
        {object id: ratio} (1.0: as bright as the table beside it; below 1, darker) for each object counted in a view.
    """
    ratios: dict[int, list[float]] = {}
    inner, outer = RING_PX
    for image, mask in zip(images, masks, strict=True):
        grey = np.asarray(image, dtype=np.float64)[..., :3].mean(-1)
        for object_id in np.unique(mask[mask > 0]):
            own = mask == object_id
            ring = ndimage.binary_dilation(own, iterations=outer) & ~ndimage.binary_dilation(own, iterations=inner)
            ring &= mask == 0
            if own.sum() < min_pixels or ring.sum() < min_pixels or grey[ring].mean() <= 0:
                continue
            ratios.setdefault(int(object_id), []).append(float(grey[own].mean() / grey[ring].mean()))
    return {k: float(np.median(v)) for k, v in sorted(ratios.items())}
