# RGBGrasp's capture (Liu et al. 2023): a 90° arc in the table plane, few views.
# Lay it over a preset: `evonerf scene render --config rgbgrasp ...`.
trajectory:
  kind: rgbgrasp
  arc_views: 8
declutter:
  min_pass_steps: 1200    # RGBGrasp §3: about 1200 NeRF steps a scene; the arc's 8 frames alone give 152
