"""Rad-Net: equivariant grasp networks on top-down heightmaps (Evo-NeRF C, after Zhu et al. 2022).

`RadNet` holds a C8 location U-Net and a C16/C2 rotation ResNet (e2cnn); `predict` turns a heightmap into
world-frame `TopDownGrasp`s, each fitted to the heightmap by `fit_top_down`, the hand geometry every part shares
(`radnet.hand`); `load` rebuilds a net from a checkpoint. No NeRF, pybullet or Lightning here.
Names load on first use, so `radnet.heightmap` and `radnet.config` import without torch or e2cnn.
"""

from __future__ import annotations

import configs

_SOURCES = {
    "RadNet": "radnet.model",
    "load": "radnet.model",
    "save": "radnet.model",
    "SHIPPED_CHECKPOINT": "radnet.model",
    "RadNetConfig": "radnet.config",
    "PredictConfig": "radnet.config",
    "HeightmapConfig": "radnet.heightmap",
    "HeightmapSpec": "radnet.heightmap",
    "TopDownGrasp": "radnet.heightmap",
    "GripperConfig": "radnet.hand",
    "FitConfig": "radnet.hand",
    "fit_top_down": "radnet.hand",
    "wrap_angle": "radnet.heightmap",
    "predict": "radnet.inference",
    "predict_maps": "radnet.inference",
    "drop_specks": "radnet.inference",
    "fill_heightmap": "radnet.inference",
    "object_mask": "radnet.inference",
    "extract_patches": "radnet.inference",
}

__all__ = list(_SOURCES)


__getattr__, __dir__ = configs.lazy_exports(__name__, _SOURCES, globals())
