"""Training Rad-Net with Lightning: dataset reader, augmentations, losses and metrics, the entry point.

`train.config` and `train.dataset` import without Lightning; `train.fit` (and the LightningModule it uses)
is imported on first use of `fit`.
"""

from __future__ import annotations

import configs

_SOURCES = {
    "TrainConfig": "train.config",
    "read_index": "train.dataset",
    "load_scene": "train.dataset",
    "fit": "train.fit",
}

__all__ = list(_SOURCES)


__getattr__, __dir__ = configs.lazy_exports(__name__, _SOURCES, globals())
