# LagMemo language memory, CPU profile (2 cores, about 5 minutes on the demo house).
# Paper / GPU values in the comments; every key is documented in pipeline/memory/config.py.
quantizer: codebook
dim: 6
views:
  frame_stride: 2          # GPU: 1
  max_views: 120           # GPU: 0 (all)
  resolution_scale: 1.0    # demo frames are 160x120 already (GPU: full-resolution recordings)
  min_mask_pixels: 6
  min_weight: 0.005
features:
  iters: 1500              # GPU: 10000
  lr: 0.03
  init_scale: 0.1
  min_silhouette: 0.5
  cohesion_weight: 1.0
  separation_weight: 1.0
  separation_eps: 0.1
  separation_rank_decay: 0.5
  max_pixels_per_mask: 256
codebook:
  # sizing=auto chosen by the dev-house study conf/tune/lagmemo.yaml (from the paper's defaults, budget 10,
  # pooled top-5 over 180 dev goals: auto 42.8 %, fixed 96 x 10 41.7, paper 32 x 5 28.9; benchmarks/results/tune_lagmemo.md).
  # k1 x k2 are used by sizing=fixed only.
  k1: 96                   # paper: 32 (160 entries); 960 entries, see docs/memory.md "Codebook size and association views"
  k2: 10                   # paper: 5
  sizing: auto             # auto (from the scene; docs/evaluation.md "Codebook sizing rule") | fixed (k1 x k2 above)
  area_per_coarse_m2: 2.0  # auto: ~96 coarse cells on the demo house (dev seed 0), not tuned on scores
  area_cell_m: 0.5
  fine_per_mask: 1.0
  k1_range: [16, 256]
  k2_range: [3, 16]
  pos_weight: 1.0
  kmeans_iters: 30
  st_iters: 80             # GPU: 5000
  lr: 0.005
  reassign_every: 20
  min_opacity: 0.0
  min_seen_weight: 0.05
association:
  frame_stride: 1          # association views: every perceived frame (not only the training views)
  max_views: 0             # 0 = no cap
  entry_silhouette: 0.3
  threshold: 0.2           # conf/tune/lagmemo.yaml: paper + 0.3 25.6 vs paper (0.2) 28.9 %
  distance: l1_mean
  min_occupancy: 2
  one_mask_per_entry: true
  weighting: mean
# query settings (nms_radius, location, min_opacity): conf/localize/default.yaml `lagmemo:` (querying never
# rebuilds the memory)
render_backend: auto
seed: 0
