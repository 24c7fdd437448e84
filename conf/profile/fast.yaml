# @package _global_
# profile=fast: every group's fast option at once (explore, perception, recon, memory, baseline, nav).
# A cheap run that exercises every stage in minutes; its numbers prove the machinery, not the method.
defaults:
  - override /explore: fast
  - override /perception: fast
  - override /recon: fast
  - override /memory: fast
  - override /baseline: fast
  - override /nav: fast
