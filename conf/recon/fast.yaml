# Test profile: a handful of iterations on a few frames (tiny scene end-to-end tests).
defaults:
  - default
  - _self_
frame_stride: 10
iters_current: 3
iters_keyframes: 3
psnr_refresh_every: 5
densify_pixel_stride: 2
n_comparisons: 2
