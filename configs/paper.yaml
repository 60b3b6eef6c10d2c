# The published values, unchanged, for a GPU. Sources are in each field's docstring.
trajectory:
  n_views: 52          # Evo-NeRF B
  width_px: 1280       # Evo-NeRF A.2
  height_px: 720       # Evo-NeRF A.2
