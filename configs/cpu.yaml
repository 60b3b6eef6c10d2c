# The default preset, sized for a 2-core CPU. Only what differs from the papers' values is here;
# every other number is the dataclass default, documented where it is defined.
trajectory:
  width_px: 160
  height_px: 90
render:
  spp: 32
