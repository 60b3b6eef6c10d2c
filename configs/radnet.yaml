# The Rad-Net training recipe of Evo-NeRF C.3. `evonerf train` lays this file over the preset
# (--preset cpu|paper sizes the network), then --config FILE, then --section.field options.
train:
  epochs: 100                 # Evo-NeRF C.3
  location_batch_size: 32     # Evo-NeRF C.3
  rotation_batch_size: 64     # Evo-NeRF C.3
  lr: 1.0e-3                  # Adam, Evo-NeRF C.3
  weight_decay: 1.0e-5        # Evo-NeRF C.3
  lr_decay: 0.994             # exponential, per epoch, Evo-NeRF C.3
  rotation_shift_px: 5        # patch translation, Evo-NeRF C.3
  location_shift_frac: 0.1    # heightmap translation 10 %, Evo-NeRF C.3
  location_shear_deg: 5.0     # ±5° shear, Evo-NeRF C.3
  location_scale_min: 0.8     # scale 80–100 %, Evo-NeRF C.3
  location_scale_max: 1.0
