"""Config schema of geometry reconstruction (SplaTAM-style mapping with known poses).

Every number of the mapper lives here; ``conf/recon/*.yaml`` set them. The dataclass defaults
are those of ``conf/recon/default.yaml`` (tests/foundation/test_config_defaults.py). The
paper (GPU) values are in ``conf/recon/gpu.yaml``; ``default.yaml`` is the CPU
profile (fewer iterations, lower resolution, subsampled densification), and
``fast.yaml`` a handful of iterations for tests. See ``docs/reconstruction.md``.
"""

from dataclasses import dataclass


@dataclass
class ReconConfig:
    # --- backend and data selection -------------------------------------------------
    backend: str = "auto"          # auto | numba | numba32 | torch | dense | gsplat (rasteriser backend; auto = numba on CPU)
    device: str = "auto"           # auto | cpu | cuda (non-semantic)
    frame_stride: int = 4          # map every k-th frame of the recording (eval renders all)
    resolution_scale: float = 1.0  # render resolution relative to the explore frames
    depth_downsample: str = "min"  # min (nearest valid surface in each block) | nearest
    seed: int = 0

    # --- iterations (defaults = conf/recon/default.yaml, the CPU profile; paper / recon=gpu: p1 = 30, p2 = 60)
    iters_current: int = 4         # p1: iterations on the current frame
    iters_keyframes: int = 8       # p2: iterations on past frames drawn by (1/PSNR)^power
    keyframes: bool = True         # false = the paper's ablation (no keyframe replay)
    # where the p2 iterations go when keyframes=false: "current" (spent on the current
    # frame: same optimisation budget, only the replay is removed) | "none" (skipped)
    no_keyframes_iters: str = "current"
    keyframe_power: float = 4.0    # sampling weight (1 / PSNR)^power
    psnr_refresh_every: int = 10   # (paper / recon=gpu: 5) re-render every mapped frame for the PSNR table every k mapped frames
    psnr_floor_db: float = 1.0     # PSNR clamp from below before 1/PSNR (avoids division by ~0)

    # --- learning rates (SplaTAM) ----------------------------------------------------
    lr_means: float = 1.0e-4
    lr_rgb: float = 2.5e-3
    lr_opacity: float = 0.05
    lr_log_radius: float = 1.0e-3
    adam_eps: float = 1.0e-15

    # --- loss: w_color * (w_l1 L1(C) + (1 - w_l1)(1 - SSIM(C))) + w_depth L1(D) ------
    w_color: float = 0.5
    w_l1: float = 0.8
    w_depth: float = 1.0
    ssim_window: int = 11
    ssim_sigma: float = 1.5
    # depth L1 only where observed depth is valid and the rendered silhouette exceeds this
    # (rendered depth is alpha-weighted, i.e. not normalised by the silhouette)
    depth_loss_alpha_min: float = 0.5
    # colour loss and PSNR only over pixels with valid observed depth (nothing can be mapped
    # elsewhere; SplaTAM's evaluation masks PSNR by valid depth too); false = the full image
    mask_invalid_depth: bool = True

    # --- densification ---------------------------------------------------------------
    densify_alpha: float = 0.5          # add where rendered silhouette < this
    densify_depth_factor: float = 50.0  # ... or rendered depth behind observed by > factor x median error
    densify_pixel_stride: int = 2       # (paper / recon=gpu: 1) candidate pixels on a grid of this step (offset cycles per frame)
    init_opacity: float = 0.5
    # new radius = depth / mean focal (render resolution) x densify_pixel_stride x this
    init_radius_scale: float = 1.0

    # --- pruning ---------------------------------------------------------------------
    prune_opacity: float = 0.005
    prune_radius_factor: float = 0.1       # prune radius > factor x scene radius
    scene_radius_depth_ratio: float = 3.0  # scene radius = max valid depth / ratio (SplaTAM)
    # low-resolution guard: the radius threshold is at least this x the largest radius a new
    # Gaussian can get (max depth / mean focal x stride); 0 = SplaTAM's rule alone
    prune_radius_init_factor: float = 1.5

    # --- outputs ---------------------------------------------------------------------
    n_comparisons: int = 4   # rendered-vs-observed PNGs, frames evenly spread
