# Paper values (LagMemo / SplaTAM) for a CUDA machine with gsplat. Pair it with full-resolution
# frames from explore (e.g. scene.camera.resolution_scale=1.0 for 640x480).
defaults:
  - default
  - _self_
backend: auto
frame_stride: 1
resolution_scale: 1.0
iters_current: 30        # p1
iters_keyframes: 60      # p2
psnr_refresh_every: 5
densify_pixel_stride: 1
