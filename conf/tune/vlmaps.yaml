# Dev-house tuning study of VLMaps (issue #15, equal tuning). Written down before running; the
# LagMemo study (lagmemo.yaml) has the same houses, budget and selection rule.
# Run: `make tune METHOD=vlmaps` (python -m pipeline.eval.tune method=vlmaps). Results:
# benchmarks/results/tune_vlmaps.{json,md}. The first configuration is today's default.
method: vlmaps
scene: eval_house          # size and layout drawn from each seed, demo quality settings
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
budget: 8                  # number of configurations, equal for every method
metric: average            # modality of the score used for the selection
selection: highest pooled success over all goals of the study houses; ties go to the earlier configuration
configs:
  - {name: default, overrides: []}
  - {name: margin-0.10, overrides: [localize.vlmaps.threshold_margin=0.10]}
  - {name: smooth-2, overrides: [localize.vlmaps.smooth_sigma_cells=2.0]}
  - {name: labels, overrides: [localize.vlmaps.mode=labels]}
  - {name: labels-no-closing, overrides: [localize.vlmaps.mode=labels, localize.vlmaps.closing_iters=0]}
  - {name: contrast, overrides: [localize.vlmaps.mode=contrast]}
  - {name: contrast-smooth-2, overrides: [localize.vlmaps.mode=contrast, localize.vlmaps.smooth_sigma_cells=2.0]}
  - {name: contrast-spacing-1.5, overrides: [localize.vlmaps.mode=contrast, localize.vlmaps.peak_spacing_m=1.5]}
