# Tiny test profile: few iterations, few views (tests and the tiny end-to-end run).
defaults:
  - default
  - _self_
views:
  frame_stride: 1
  max_views: 24
features:
  iters: 300
codebook:
  sizing: fixed            # the test profile keeps its small fixed codebook (the default sizes from the scene)
  k1: 16
  k2: 3
  kmeans_iters: 15
  st_iters: 20
  reassign_every: 10
autoencoder:
  ae_iters: 200
  render_iters: 60
