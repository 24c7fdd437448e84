# Dev-house tuning study of VLMaps (protocol: both studies start from their method's PAPER
# defaults, same houses, budget, metric and selection rule; lagmemo.yaml is its twin). Written down
# before running. Run: `make tune METHOD=vlmaps` (python -m pipeline.eval.tune method=vlmaps).
# Results: benchmarks/results/tune_vlmaps.{json,md}, with per-house and per-modality success stored
# for every configuration.
# `paper` = VLMaps' original label-set query (mode=labels, closing 3 iterations, VLMaps' mp3dcat
# vocabulary), which was also the default when the study ran. Ties go to the earlier configuration, i.e. to the paper.
# Per-modality query settings (written before the run that uses them): after the overall selection, each
# goal modality takes, among the configurations that build the same grid (every configuration here: they are
# all query settings), the one with the highest success on that modality's goals (rule
# `per_modality_selection`; LagMemo's study has the same rule). `threshold-min-cells-1` and
# `contrast-min-cells-1` are the two other modes with today's min_component_cells; both studies grew from
# 10 to 12 configurations for them.
# Run 2026-12-18: `labels-min-cells-1` was selected (37.2 % vs 36.7 %) and became the default
# (localize.vlmaps.min_component_cells=1). Run 2026-12-22 (the ladder's sensor, the GOAT-Core-like text goals):
# `paper` was selected (59.4 %, tied with `labels-same-0.9` and `current-default`; ties to the earlier) and
# min_component_cells=4 is the default again, so `current-default` has no overrides and the *-min-cells-1
# configurations pin 1; every configuration means what it meant in the run. Per modality: object
# `labels-no-closing`, text `paper`, image `threshold-margin-0.10` (conf/localize/default.yaml by_modality).
method: vlmaps
scene: eval_house          # size and layout drawn from each seed, demo quality settings
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
budget: 12                 # number of configurations, equal for every method
metric: average            # modality of the score used for the selection
start: paper
selection: highest pooled success over all goals of the study houses; ties go to the earlier configuration
per_modality_selection: per goal modality (object, text, image), among the configurations with the selected configuration's overrides outside localize. (the same memory / grid; they differ in query settings only), the highest pooled success on that modality's goals of the study houses; ties go to the selected configuration, then to the earlier one
configs:
  - {name: paper, overrides: [localize.vlmaps.mode=labels, localize.vlmaps.closing_iters=3, localize.vlmaps.min_component_cells=4]}
  - {name: labels-no-closing, overrides: [localize.vlmaps.mode=labels, localize.vlmaps.closing_iters=0, localize.vlmaps.min_component_cells=4]}
  - {name: labels-min-cells-1, overrides: [localize.vlmaps.min_component_cells=1]}
  - {name: labels-same-0.9, overrides: [localize.vlmaps.mode=labels, localize.vlmaps.same_label_cos=0.9, localize.vlmaps.min_component_cells=4]}
  - {name: threshold, overrides: [localize.vlmaps.mode=threshold, localize.vlmaps.min_component_cells=4]}
  - {name: threshold-margin-0.10, overrides: [localize.vlmaps.mode=threshold, localize.vlmaps.threshold_margin=0.10, localize.vlmaps.min_component_cells=4]}
  - {name: threshold-smooth-2, overrides: [localize.vlmaps.mode=threshold, localize.vlmaps.smooth_sigma_cells=2.0, localize.vlmaps.min_component_cells=4]}
  - {name: contrast, overrides: [localize.vlmaps.mode=contrast, localize.vlmaps.min_component_cells=4]}
  - {name: contrast-smooth-2, overrides: [localize.vlmaps.mode=contrast, localize.vlmaps.smooth_sigma_cells=2.0, localize.vlmaps.min_component_cells=4]}
  - {name: current-default, overrides: []}
  - {name: threshold-min-cells-1, overrides: [localize.vlmaps.mode=threshold, localize.vlmaps.min_component_cells=1]}
  - {name: contrast-min-cells-1, overrides: [localize.vlmaps.mode=contrast, localize.vlmaps.min_component_cells=1]}
