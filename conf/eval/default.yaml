# Scoring (pipeline/eval/config.py: EvalConfig). GOAT-Core reference rule: top-5, 1.5 m on the ground plane.
success_radius_m: 1.5
top_k: 5
failure:
  box_margin_m: 0.1      # ground-truth box grown by this when testing memory entries
  min_gaussians: 3       # Gaussian means of one entry inside the box to count as "in memory"
  point_radius_m: 0.5    # cube half-size around positions when there are no boxes (GOAT-Core)
plot:
  goals_per_modality: 3
  dpi: 110
evaluate:                # `make evaluate` (pipeline/eval/evaluate.py); docs/evaluation.md "Evaluation over test houses"
  scene: eval_house      # size (5-9 rooms) and layout drawn from each seed, demo quality settings
  split: test            # pipeline/world/splits.py: test = 1000-1999, reporting only
  n_houses: 13           # issue #15 power estimate: a 5-point gap at alpha 0.05, 80 % power
  seeds: []              # explicit seeds instead of the first n_houses of the split
  sweep: []              # extra multirun overrides, e.g. ["memory.seed=0,1"]
  launcher: local_parallel   # conf/hydra/launcher: local_parallel (joblib) | cluster (SLURM, unchanged)
  methods: [lagmemo, vlmaps]
  n_boot: 10000
  ci: 0.95
  boot_seed: 0
  chance_points: 5
  layout_iters: 50
