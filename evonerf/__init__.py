"""evonerf: grasp glassware from RGB with an evolving NeRF and Rad-Net.

The NeRF engine lives in `evonerf.nerf`, the command line in `evonerf.cli`, cameras and the
captured-scene format in `evonerf.camera`.
"""

__all__: list[str] = []
__version__ = "0.1.0"
