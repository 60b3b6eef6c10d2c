# The default preset, sized for a 2-core CPU. Only what differs from the papers' values is here;
# every other number is the dataclass default, documented where it is defined.
trajectory:                   # a quarter of the real camera's 1280x720 a side: at 160x90 a pixel 0.55 m out is 4.7 mm and glass walls blur into it (python -m bench.depth, seeds 201-205: objects 1.18 -> 0.95 cm, heightmap 0.84 -> 0.70 cm; renders 4x the time)
  width_px: 320
  height_px: 180
radnet:                       # a quarter of the default widths, the U-Net on the halved heightmap: 10x faster training (python -m bench.radnet)
  location_widths: [2, 4, 8, 16]
  location_input_stride: 2
  rotation_widths: [2, 4, 8, 16]
train:
  precision: auto              # bf16-mixed on a CPU with AMX (3x faster steps), float32 without bfloat16 arithmetic (bf16 18x slower there; python -m bench.radnet)
nerf:                         # sized for 2 cores: 1000 steps of 21 glass views at 320x180 in about a minute (63 s for seed 208 alone on an AMD EPYC, evonerf nerf fit; 57-119 s over seeds 201-210 on the engine before s35); the occupancy grid is Instant-NGP's 128 cells a side (64 took the same 58 s median fit at 160x90, objects 1.1 vs 0.9 cm, heightmap 1.13 vs 1.06 cm; seeds 201-205)
  rays_per_batch: 1024
  max_samples_per_batch: 32768
  cone_angle: 0.004            # Instant-NGP's default, as rendering: at Evo-NeRF's 0.04 a training step 0.55 m out is 2.2 cm and glass walls blur (python -m bench.depth, seeds 201-205: objects 1.8 -> 1.0 cm, heightmap 2.1 -> 1.2 cm; 46 -> 76 s for 1000 steps)
  tv_points: 4096
  tv_weight: 0.0               # TV at 15/N on σ·dt_min fogs some scenes and thins others: with the table known and this cone angle, objects 1.7 cm, heightmap 1.5 cm, seed 202's bare table 44 % fog, against 1.0 and 1.2 without (python -m bench.depth, seeds 201-205; at cone 0.04 4.5 and 4.4 cm against 1.8 and 2.1; learned table: objects 19.7 and 11.6 cm on seeds 202, 203 against 1.8 and 2.8)
  background: learned          # random pushes every ray opaque at once (fog in front of each camera: objects 23 cm, table 38 cm on seeds 201-205, python -m bench.depth); the sky and far table need a colour
  huber_delta_warmup: 0.1      # while the grid evaluates every cell (its first 256 steps) the field finds the glass by its highlights, which a near-L2 loss pulls on hardest: near L1 from the first step, fit seed 1 of scene 208 lost every glass (occupied cells 15055 -> 330 by step 32; objects 8.6 cm, heightmap 5.7 cm)
  grid_open_steps: 64          # the grid prunes no seen cell before the field has trained on it: at step 32 an untrained field's near-uniform density let it prune seed 208's faint bulbs (fit seed 1: 15055 -> 813 occupied cells, both lost; heightmap 2.31 -> 0.24 cm with 64; python -m bench.depth, heightmap over footprints on seeds 201-205 / 206-210, fit seeds 0 and 1: 0.94 / 1.58, 0.84 / 2.00 -> 0.55 / 2.05, 0.57 / 0.55 cm; it costs the dataset's NeRF stage 70-76 -> 101-102 s a scene at one thread, python -m bench.dataset)
  huber_delta: 0.01            # then near L1 over the residuals a fit leaves: the highlights and refractions no density explains pull no harder than the rest, and grow less halo in front of the glass (python -m bench.depth, seeds 201-205 / 206-210, fit seeds 0 and 1, with sparsity 0.0001, against 0.1 and 0.0003: objects 0.99 / 1.20, 1.08 / 1.02 -> 0.91 / 0.99, 0.93 / 0.76 cm; heightmap 0.80 / 1.29, 1.05 / 1.73 -> 0.94 / 1.58, 0.84 / 2.00 cm; floaters 5.3 / 2.0, 5.3 / 3.5 -> 2.3 / 1.1, 2.6 / 0.9 %; Rad-Net's best grasp on an object in 4 -> 12 of 20 fits)
  sparsity_weight: 0.0001      # L1 on σ·δt against fog, a third of the 0.0003 it was at huber 0.1, where the photometric gradient was about three times this one: at huber 0.01 throughout (no warm-up threshold), 0.0003 against 0.0001 read seeds 206-210's heightmap 2.18 against 1.05 cm (fit seed 0) and seeds 209, 210's 5.5 and 5.6 against 1.6 and 2.2 cm (fit seed 1): glass thinned away; at 0 floaters 9-16 % (160x90, README)
  render_chunk_rays: 4096
  steps: 1000
dataset:                      # the loop's capture: its 52 views, its clock, a heightmap at every check (datasets.stages)
  n_views: 52
  stage_every: 8
declutter:                    # nerf_step_s stays the default 0.026 s: the simulated clock stands for a GPU (1000 steps a 52-view pass); 2 cores take ~0.05-0.065 s a step (evonerf nerf fit on seed 208 alone: 63 s for 1000 steps, 47-49 ms a step after the grid's warm-up)
  early_stop_every: 8           # a 128² heightmap render + Rad-Net costs several NeRF steps' time on 2 cores: 6 checks a pass
