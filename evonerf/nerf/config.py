"""The `nerf` config section: every number of the NeRF engine, with the paper's value as default.

Kept free of heavy imports so `evonerf.config` loads fast; the engine modules import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["NeRFConfig", "EvolveConfig"]


@dataclass
class NeRFConfig:
    """Instant-NGP as Evo-NeRF A.1/A.3 changed it; CPU-sized values live in `configs/cpu.yaml`."""

    num_levels: int = 16
    """hash-grid levels — 16, Instant-NGP default (Evo-NeRF A.1 keeps it)"""
    features_per_level: int = 2
    """features per level — 2, Instant-NGP default"""
    log2_table_size: int = 17
    """log2 of hash-table entries per level — 2^17, Evo-NeRF A.1 (Instant-NGP uses 2^19)"""
    base_resolution: int = 16
    """coarsest grid resolution — 16, Instant-NGP default"""
    finest_resolution: int = 2048
    """finest grid resolution over the scene box — 2048, Instant-NGP's NeRF default"""
    density_hidden: int = 16
    """hidden neurons of the density MLP — 16, Evo-NeRF A.1 (Instant-NGP uses 64)"""
    geo_features: int = 15
    """density-MLP outputs passed to the colour MLP besides log-density — 15, Instant-NGP"""
    color_hidden: int = 64
    """hidden neurons of each of the colour MLP's 2 layers — 64, Instant-NGP"""
    color_layers: int = 2
    """hidden layers of the colour MLP — 2, Instant-NGP"""
    sh_degree: int = 4
    """spherical-harmonics degree of the view-direction encoding (16 coefficients) — 4, Instant-NGP"""
    aabb_size_m: float = 2.0
    """side of the cubic scene box, metres — 2 m with scene scale 1.0, Evo-NeRF A.1"""
    aabb_centre_z_m: float = 0.0
    """world z of the scene-box centre, metres — our choice: centred on the work surface"""
    near_m: float = 0.0
    """near distance of ray marching, metres — 0, Evo-NeRF A.1"""
    cone_angle: float = 0.04
    """step growth with distance while training (Instant-NGP cone_angle_constant) — 0.04, Evo-NeRF A.3"""
    render_cone_angle: float = 0.004
    """step growth with distance when rendering views and their depth — 0.004, Instant-NGP's default: at 0.04 a
    step 0.55 m from the camera is 2.2 cm long, and the 0.9-transmittance crossing cannot be placed finer
    than that (median error a quarter step, measured on the analytic sphere)"""
    marching_steps: int = 1024
    """the smallest step is sqrt(3)·box/this — 1024, Instant-NGP's NERF_STEPS"""
    max_step_m: float = 0.05
    """largest ray-marching step, metres — our choice (Instant-NGP caps it at 256× the smallest)"""
    grid_resolution: int = 128
    """occupancy-grid cells per side — 128, Instant-NGP"""
    occupiable: Literal["box", "table_top"] = "table_top"
    """where density may be: anywhere in the scene box (Instant-NGP), or where a table-top scene has it — a slab of
    ± `table_slab_m` about the table plane z = 0 and the workspace column above it (± `workspace_half_m`, up to
    `depth_max_height_m`) — our choice: with the dataset's 24 views, fog in front of each camera, which no other
    camera sees, fits the images as well as the surface does (analytic sphere, 24 views: 26 cm median depth error)"""
    table: Literal["learned", "known"] = "known"
    """the table top z = 0: learned like the rest of the scene (density in the table slab; Evo-NeRF), or known — an
    opaque plane with a texture of its own (`field.TableTexture`), free space below it, a ray's depth ending on it
    where nothing in front did — our choice: a robot knows its table's height. A learned table is left with holes
    (the learned background paints it) and fog over it (python -m bench.depth, seeds 201-205, 1000 steps: objects
    2.1 → 1.8 cm, table 3.8 → 0.0 cm, floaters 14 → 2 % of the bare table; at 416 steps heightmap 2.3 → 1.8 cm)"""
    table_texture_resolution: int = 2048
    """finest grid resolution of the known table's texture over the scene box — 2048, the field's own (1 mm)"""
    table_slab_m: float = 0.02
    """half-thickness of the slab about the table plane where the table may hold density, metres — our choice"""
    workspace_half_m: float = 0.3
    """half-side of the column above the table where objects may stand, metres — our choice: Evo-NeRF B places
    objects within ±0.2 m, and the tallest glass stands 0.25 m; the column reaches 0.1 m past the placement"""
    grid_decay: float = 0.95
    """decay of the occupancy grid's running max per update — 0.95, Instant-NGP"""
    grid_threshold: float = 0.01
    """a cell is occupied above min(this, mean) optical thickness — 0.01, Instant-NGP"""
    grid_update_every: int = 16
    """steps between occupancy-grid updates — 16, Instant-NGP"""
    grid_warmup_steps: int = 256
    """steps during which every update evaluates all cells — 256, Instant-NGP"""
    grid_open_steps: int = 0
    """steps from the start during which every seen cell stays occupied whatever the grid reads — 0, Instant-NGP"""
    grid_sample_fraction: float = 0.25
    """after warm-up, an update evaluates this fraction of cells uniformly and as many occupied — 1/4, Instant-NGP"""
    lr: float = 0.02
    """Adam learning rate of hash table and MLPs — 0.02, Evo-NeRF A.1 (Instant-NGP uses 0.01)"""
    adam_beta1: float = 0.9
    """Adam beta1 — 0.9, Instant-NGP"""
    adam_beta2: float = 0.99
    """Adam beta2 — 0.99, Instant-NGP"""
    adam_eps: float = 1e-15
    """Adam epsilon — 1e-15, Instant-NGP"""
    camera_lr: float = 1e-3
    """Adam learning rate of per-frame extrinsic corrections (rad, m) — our choice (Instant-NGP's 1e-3 order).
    Adam moves each correction by about this a step whatever the gradient; the frames' common correction, which
    no image can tell from a moved scene, is held at zero (the gauge). Both that and Instant-NGP's 1e-4 stop the
    loop's streamed frames drifting together; python -m bench.depth seeds 206-210 read objects 1.13 and 1.16 cm
    with them, 0.91 with neither; with the gauge, depth holds up to ±10 mm / ±2° of pose error (README, the basin)"""
    camera_update_every: int = 1
    """steps between extrinsic-refinement updates — 1, Evo-NeRF A.1 (every step)"""
    refine_cameras: bool = True
    """optimise each frame's extrinsics while training — on, Evo-NeRF A.1"""
    rays_per_batch: int = 4096
    """rays per training step — 4096, our choice for a GPU (Instant-NGP targets 2^18 samples)"""
    max_samples_per_batch: int = 262144
    """cap on ray samples per step; rays are dropped beyond it — 2^18, Instant-NGP's target batch"""
    huber_delta: float = 0.1
    """threshold of the Huber photometric loss after the occupancy grid's warm-up (`grid_warmup_steps`), colour units
    — our choice"""
    huber_delta_warmup: float = 0.1
    """the threshold during the grid's warm-up, while the field finds the scene — our choice"""
    background: Literal["random", "black", "learned"] = "random"
    """colour behind each training ray: random (Instant-NGP, for images with alpha), black, or learned from the
    view direction (for RGB captures whose sky and far table lie outside the scene box)"""
    tv_points: int = 256000
    """TV-regularisation points per step — 256000, Evo-NeRF A.3"""
    tv_min_density: float = 0.01
    """TV points are rejection-sampled where local density is at least this, 1/m — 0.01, Evo-NeRF A.3"""
    tv_radius_m: float = 0.0003
    """distance of each TV point's neighbour, metres — 0.3 mm, Evo-NeRF A.3"""
    tv_weight: float = 15.0
    """TV loss scale λ_TV·N (the loss is this / N times the summed differences of optical thickness σ·dt_min, the
    unit of Instant-NGP's density grid; on σ in 1/m the term was ~300× the photometric loss) — 15/N, Evo-NeRF A.3"""
    tv_start_step: int = 0
    """TV acts from this step on — 0: Evo-NeRF A.3 names no warm-up; a later start lets the photometric loss
    place the surfaces before TV smooths the density around them"""
    sparsity_weight: float = 0.0
    """weight of the mean optical thickness σ·δt of each step's ray samples (an L1 density prior) — 0, the papers
    have none; the cpu preset turns it on because without it a thin fog fills free space (measured)"""
    near_gradient_m: float = 0.5
    """a sample closer than this to its camera gets its gradient scaled by (distance / this)², metres — 0.5 m, our
    choice after "Floaters No More" (Philip & Deschaintre, 2023): the fog a capture leaves stands 15-45 cm from the
    nearest camera, the objects about 55 cm (python -m bench.depth, seeds 201-205: heightmap 2.7 → 1.9 cm, table
    7.0 → 3.8 cm, floaters over 26 → 14 % of the table; 0 turns it off, as in the papers)"""
    distortion_weight: float = 0.0
    """weight of mip-NeRF 360's distortion loss (per-ray weight spread, metres) — 0, the papers have none"""
    depth_transmittance: float = 0.9
    """depth is where transmittance first falls below this — 0.9, Evo-NeRF C.1"""
    depth_max_height_m: float = 0.35
    """density more than this above the work surface is ignored for depth, metres — 0.35 m, Evo-NeRF C.1"""
    floater_gap_m: float = 0.05
    """a region of the top-down heightmap standing higher than this floats when nowhere under it does a ray cast up
    from the table meet a surface lower than this; it reads as no surface, metres — our choice: every object
    stands on the table, fog need not (cpu preset's fits of `python -m bench.depth`, seeds 201-210: the lowest
    underside of every fog region is 7-31 cm up, of every object 4.1 cm or less); 0 keeps floaters"""
    render_chunk_rays: int = 8192
    """rays per chunk when rendering whole images — our choice (memory bound only)"""
    early_stop_transmittance: float = 1e-4
    """rendering stops marching a ray once its transmittance is below this — 1e-4, Instant-NGP/nerfacc"""
    steps: int = 5000
    """training steps of `evonerf nerf fit` — our choice (Evo-NeRF B's dataset NeRFs use 1000)"""
    holdout_every: int = 8
    """every this-th frame is held out for evaluation by `evonerf nerf fit` — our choice (LLFF-style 1/8)"""
    frame_sampling: Literal["uniform", "least_seen"] = "least_seen"
    """how a training ray picks its frame: uniform, or least_seen — frame i with probability ∝ 1 / (1 + e_i),
    e_i = rays drawn from it so far / its trainable pixels (its epochs), so new frames catch up — our choice"""
    reset_open_steps: int = 256
    """after `reset_region`, its cells stay marched this many steps whatever the grid says, so new frames can
    both clear the density left there and grow what is new — our choice (one Instant-NGP warm-up)"""
    reset_frame_weight: float = 4.0
    """while a reset holds its cells open, the frames added since draw this many times their `frame_sampling` share of
    training rays: only they show what is left where the box was — our choice (python -m bench.reset, the loop's
    tables: the share of a removed object's footprint still over 1 cm high after 8 / 16 new frames, at 1 / 4 / 16:
    seed 1's square bowl 16 / 6 / 6 % and 5 / 5 / 3 %, its plastic cup 100 / 100 / 98 % and 32 / 24 / 5 %, seed 2's
    bowl 3 / 0 / 0 % and 0; a neighbour under a reset box of its own within 0.6 cm at each)"""
    depth_rank_weight: float = 0.0
    """weight of RGBGrasp's depth-rank loss against a relative-depth prior — 0 (off); RGBGrasp names no value"""
    depth_rank_margin_m: float = 0.001
    """margin of the depth-rank hinge, metres — 1 mm, our choice (RGBGrasp's value was lost in the text)"""
    sampler: Literal["occupancy", "proposal"] = "occupancy"
    """where rays sample: the occupancy grid (Instant-NGP, Evo-NeRF) or two proposal networks (nerfacto, RGBGrasp's
    option); with proposals the grid still tracks seen cells and stored density, for the TV points and the reset"""
    proposal_samples: tuple[int, int] = (256, 96)
    """samples per ray of the first and second proposal network — 256 and 96, nerfacto"""
    proposal_field_samples: int = 48
    """samples per ray the radiance field evaluates after the proposals — 48, nerfacto"""
    proposal_levels: int = 5
    """hash-grid levels of each proposal network — 5, nerfacto"""
    proposal_finest_resolution: tuple[int, int] = (128, 256)
    """finest hash-grid resolution of the first and second proposal network — 128 and 256, nerfacto"""
    proposal_hidden: int = 16
    """hidden neurons of each proposal network's density MLP — 16, nerfacto"""
    proposal_log2_table_size: int = 17
    """log2 of hash-table entries per level of each proposal network — 2^17, nerfacto"""
    interlevel_weight: float = 1.0
    """weight of mip-NeRF 360's interlevel loss, which trains the proposals to bound the field's weights
    — 1, nerfacto"""
    proposal_anneal_steps: int = 1000
    """steps over which the proposal weights' exponent grows from 0 (uniform sampling) to 1 — 1000, nerfacto"""
    proposal_anneal_slope: float = 10.0
    """slope of that schedule, a(f) = s·f / ((s − 1)·f + 1) of the step fraction f — 10, nerfacto"""
    proposal_histogram_padding: float = 0.01
    """added to each proposal weight before resampling, so no interval is never sampled — 0.01, nerfacto"""


@dataclass
class EvolveConfig:
    """The evolving NeRF between grasps: the box a removed object leaves, and change detection."""

    reset_margin_m: float = 0.02
    """the reset box reaches this far past the removed object's footprint and the open jaws, metres — our choice"""
    reset_height_m: float = 0.35
    """top of the reset box above the table, metres — 0.35 m, the height above which depth ignores density
    (Evo-NeRF C.1)"""
    reset_below_m: float = 0.02
    """bottom of the reset box below the table top, metres, so the table under the object is re-learned — our choice"""
    change_threshold: float = 0.15
    """a pixel of a new frame disagrees with the NeRF's render when the mean absolute RGB difference exceeds
    this, colour units — our choice (well above the ≈0.03 of a converged render)"""
    change_min_pixels: int = 12
    """a disagreement blob of fewer pixels in a view is noise and ignored — our choice"""
    change_min_views: int = 2
    """a table cell is changed when at least this many new views disagree over it — our choice"""
