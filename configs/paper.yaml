# The published values, unchanged, for a GPU. Sources are in each field's docstring.
trajectory:
  n_views: 52          # Evo-NeRF B
  width_px: 1280       # Evo-NeRF A.2
  height_px: 720       # Evo-NeRF A.2
radnet:                       # our Zhu et al. 2022-sized widths (Evo-NeRF C.2 names no channel counts)
  location_widths: [8, 16, 32, 64]
  rotation_widths: [8, 16, 16, 32]
grasps:                       # Evo-NeRF B (the dataclass defaults; written out here for reference)
  n_stable_poses: 10
  n_grasps_per_pose: 1000
  n_robust_samples: 10
  sigma_translation_m: 0.003
  sigma_rotation_rad: 0.003
nerf:                         # Instant-NGP / Evo-NeRF A.1, A.3 (the dataclass defaults; written out for reference)
  grid_resolution: 128
  rays_per_batch: 4096
  max_samples_per_batch: 262144
  tv_points: 256000
  render_chunk_rays: 8192
