# Dev-house tuning study of LagMemo (protocol: both studies start from their method's PAPER
# defaults, same houses, budget, metric and selection rule; vlmaps.yaml is its twin). Written down
# before running. Run: `make tune METHOD=lagmemo` (python -m pipeline.eval.tune method=lagmemo).
# Results: benchmarks/results/tune_lagmemo.{json,md}, with per-house and per-modality success (and
# LagMemo's miss causes) stored for every configuration.
# `paper` = the paper's memory: 32 x 5 codebook, association on the training views only
# (memory.views: every 2nd frame, at most 120), the summed L1 of the paper's association score,
# plain top-5 (no NMS). Each later configuration changes one thing the earlier study never re-tested
# (association views, k2, the distance) or one of today's defaults; `current-default` is today's
# default memory (96 x 10, association over every frame, L1-mean, 1 m NMS), so the study can keep it
# or move back towards the paper. Ties go to the earlier configuration, i.e. to the paper.
# Per-modality query settings (written before the run that uses them): after the overall selection, each
# goal modality takes, among the configurations that build the selected one's memory (same overrides
# outside localize.), the one with the highest success on that modality's goals (rule
# `per_modality_selection`; VLMaps' study has the same rule). `current-nms-0` and `current-mode` vary
# today's memory's query only (the codebook is not rebuilt), so LagMemo has query settings to choose from
# per modality as VLMaps has its modes; both studies grew from 10 to 12 configurations for it.
# Run 2026-12-18: `current-auto-size` was selected (42.8 % vs 41.7 % for the then default) and became the
# default (memory.codebook.sizing=auto), so the configurations now pin sizing=fixed where the run used it
# (the default then) and `current-auto-size` has no overrides; every configuration means what it meant in the run.
method: lagmemo
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
budget: 12
metric: average
start: paper
selection: highest pooled success over all goals of the study houses; ties go to the earlier configuration
per_modality_selection: per goal modality (object, text, image), among the configurations with the selected configuration's overrides outside localize. (the same memory / grid; they differ in query settings only), the highest pooled success on that modality's goals of the study houses; ties go to the selected configuration, then to the earlier one
configs:
  - {name: paper, overrides: [memory.codebook.sizing=fixed, memory.codebook.k1=32, memory.codebook.k2=5, memory.association.frame_stride=2,
      memory.association.max_views=120, memory.association.distance=l1, localize.lagmemo.nms_radius=0.0]}
  - {name: paper-l1-mean, overrides: [memory.codebook.sizing=fixed, memory.codebook.k1=32, memory.codebook.k2=5, memory.association.frame_stride=2,
      memory.association.max_views=120, memory.association.distance=l1_mean, localize.lagmemo.nms_radius=0.0]}
  - {name: paper-all-views, overrides: [memory.codebook.sizing=fixed, memory.codebook.k1=32, memory.codebook.k2=5, memory.association.frame_stride=1,
      memory.association.max_views=0, memory.association.distance=l1, localize.lagmemo.nms_radius=0.0]}
  - {name: paper-k2-10, overrides: [memory.codebook.sizing=fixed, memory.codebook.k1=32, memory.codebook.k2=10, memory.association.frame_stride=2,
      memory.association.max_views=120, memory.association.distance=l1, localize.lagmemo.nms_radius=0.0]}
  - {name: paper-k1-96, overrides: [memory.codebook.sizing=fixed, memory.codebook.k1=96, memory.codebook.k2=5, memory.association.frame_stride=2,
      memory.association.max_views=120, memory.association.distance=l1, localize.lagmemo.nms_radius=0.0]}
  - {name: paper-nms-1, overrides: [memory.codebook.sizing=fixed, memory.codebook.k1=32, memory.codebook.k2=5, memory.association.frame_stride=2,
      memory.association.max_views=120, memory.association.distance=l1, localize.lagmemo.nms_radius=1.0]}
  - {name: paper-assoc-0.3, overrides: [memory.codebook.sizing=fixed, memory.codebook.k1=32, memory.codebook.k2=5, memory.association.frame_stride=2,
      memory.association.max_views=120, memory.association.distance=l1, localize.lagmemo.nms_radius=0.0,
      memory.association.threshold=0.3]}
  - {name: current-default, overrides: [memory.codebook.sizing=fixed]}
  - {name: current-training-views, overrides: [memory.codebook.sizing=fixed, memory.association.frame_stride=2, memory.association.max_views=120]}
  - {name: current-auto-size, overrides: []}
  - {name: current-nms-0, overrides: [localize.lagmemo.nms_radius=0.0]}
  - {name: current-mode, overrides: [localize.lagmemo.location=mode]}
