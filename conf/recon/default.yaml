# SplaTAM-style mapping with known poses (pipeline/splat/mapping.py, docs/reconstruction.md).
# CPU profile for 2 cores (the demo house in under 10 minutes). Paper / GPU values are in
# recon=gpu; where this profile differs, the paper value is given in the comment.
# frame_stride: the "CPU defaults study" (docs/reconstruction.md; dev houses seed 0 = demo and
# seed 1, numba backend) preferred 2 on its first-32-frame runs, but the whole-recording check on the
# demo house (dev) failed the study's own cost rule (stride 2: 252 s mapping for 19.77 dB / 0.291 m;
# stride 4: 96 s for 19.68 dB / 0.309 m; 2.6x the cost for +0.09 dB), so 4 stays.
backend: auto            # auto = gsplat on CUDA, else the compiled numba CPU rasteriser
device: auto
frame_stride: 4          # map every 4th frame (paper: every frame); eval still renders all
resolution_scale: 1.0    # relative to the explore frames (demo: 160x120 already)
depth_downsample: min
seed: 0

iters_current: 4         # p1 (paper: 30); kept by the CPU defaults study (8/16 at stride 2: +0.3 dB for 2x cost)
iters_keyframes: 8       # p2 (paper: 60); kept by the CPU defaults study
keyframes: true
no_keyframes_iters: current   # keyframes=false: p2 iterations go to the current frame
keyframe_power: 4.0
psnr_refresh_every: 10   # full PSNR-table refresh every k mapped frames (paper: "every few")
psnr_floor_db: 1.0

lr_means: 1.0e-4         # SplaTAM learning rates
lr_rgb: 2.5e-3
lr_opacity: 0.05
lr_log_radius: 1.0e-3
adam_eps: 1.0e-15

w_color: 0.5             # L = 0.5 (0.8 L1 + 0.2 (1 - SSIM)) + 1.0 L1(depth)
w_l1: 0.8
w_depth: 1.0
ssim_window: 11
ssim_sigma: 1.5
depth_loss_alpha_min: 0.5
mask_invalid_depth: true   # colour loss + PSNR over valid-depth pixels only

densify_alpha: 0.5
densify_depth_factor: 50.0
densify_pixel_stride: 2  # one candidate per 2x2 block, offset cycling (paper: every pixel = 1); kept (CPU defaults study)
init_opacity: 0.5
init_radius_scale: 1.0

prune_opacity: 0.005
prune_radius_factor: 0.1
scene_radius_depth_ratio: 3.0
prune_radius_init_factor: 1.5   # low-resolution guard (0 = SplaTAM rule alone), see docs

n_comparisons: 4
