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
