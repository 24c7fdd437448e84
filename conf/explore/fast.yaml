# Short exploration for tests: fewer steps, coarser mapping rays.
defaults:
  - default
  - _self_
max_steps: 300
ray_stride: 3
replan_every: 6
