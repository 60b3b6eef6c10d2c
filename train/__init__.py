"""Training Rad-Net with Lightning: dataset reader, augmentations, losses and metrics, the entry point.

`train.config` and `train.dataset` import without Lightning; `train.fit` (and the LightningModule it uses)
is imported on first use of `fit`.
"""

from __future__ import annotations

import importlib

_SOURCES = {
    "TrainConfig": "train.config",
    "read_index": "train.dataset",
    "load_scene": "train.dataset",
    "fit": "train.fit",
}

__all__ = list(_SOURCES)


def __getattr__(name: str):
    if name not in _SOURCES:
        raise AttributeError(f"module 'train' has no attribute {name!r}")
    value = getattr(importlib.import_module(_SOURCES[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
