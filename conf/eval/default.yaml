# Scoring (pipeline/eval/config.py: EvalConfig). GOAT-Core reference rule: top-5, 1.5 m on the ground plane.
success_radius_m: 1.5
top_k: 5
failure:
  box_margin_m: 0.1      # ground-truth box grown by this when testing memory entries
  min_gaussians: 3       # Gaussian means of one entry inside the box to count as "in memory" ...
  hold_share: 0.5        # ... and at least this share of the entry's Gaussians inside (the entry holds the target)
  near_rank: 20          # ranked_6_20 vs ranked_beyond_20
  point_radius_m: 0.5    # cube half-size around positions when there are no boxes (GOAT-Core)
plot:
  goals_per_modality: 3
  dpi: 110
evaluate:                # `make evaluate` (pipeline/eval/evaluate.py); docs/evaluation.md "Evaluation over test houses"
  scene: eval_house      # size (5-9 rooms) and layout drawn from each seed, demo quality settings
  split: test            # pipeline/world/splits.py: test = 1000-1999, reporting only
  n_houses: 26           # = houses_for_power(power): a 5-point gap, 80 % power, per-house sd 8.7
  seeds: []              # explicit seeds instead of the first n_houses of the split
  sweep: ["memory.seed=0,1"]   # two codebook seeds per house, averaged per goal (seed variance reported)
  launcher: local_parallel   # conf/hydra/launcher: local_parallel (joblib) | cluster (SLURM, unchanged)
  methods: [lagmemo, vlmaps]
  n_boot: 10000
  ci: 0.95
  boot_seed: 0
  perm_exact_max: 20     # sign-flip permutation test over house gaps: exact up to 20 houses, Monte Carlo beyond
  perm_n_mc: 100000
  perm_seed: 0
  power:                 # pipeline/eval/stats.py houses_for_power (paired t over house gaps)
    sd: 0.087            # per-house sd of the LagMemo - VLMaps gap measured on the first 13 test houses:
                         # it sizes the evaluation only and chooses no setting of any method
    delta: 0.05
    alpha: 0.05
    power: 0.8
  chance_points: 5
  layout_iters: 50
  # navigation half: `make evaluate-nav` (pipeline/eval/evaluate_nav.py; docs/evaluation.md "Navigation evaluation")
  nav_n_houses: 13       # the first 13 test houses
  nav_seeds: []          # explicit seeds instead (must lie in `split`)
  nav_methods: [lagmemo, vlmaps, frontier]     # the first is A of every paired gap A - baseline
  nav_ablations: [lagmemo_noverify, oracle_goal, oracle_candidates]   # the oracles read ground truth: ceilings
  nav_ablation_houses: 13   # the ablation multirun on the first this many houses: all 13, paired with every method
  nav_sweep: []          # extra overrides of both navigation multiruns
