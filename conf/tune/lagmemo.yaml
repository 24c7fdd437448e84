# Dev-house tuning study of LagMemo (issue #15, equal tuning). Written down before running; the
# VLMaps study (vlmaps.yaml) has the same houses, budget and selection rule.
# Run: `make tune METHOD=lagmemo` (python -m pipeline.eval.tune method=lagmemo). Results:
# benchmarks/results/tune_lagmemo.{json,md}. The first configuration is today's default; `auto`
# is the score-free codebook sizing rule (memory.codebook.sizing=auto) compared with the tuned size.
method: lagmemo
scene: eval_house
houses: [2, 3, 4]          # dev seeds (pipeline/world/splits.py: 0-999); never test seeds
budget: 8
metric: average
selection: highest pooled success over all goals of the study houses; ties go to the earlier configuration
configs:
  - {name: default, overrides: []}
  - {name: auto-size, overrides: [memory.codebook.sizing=auto]}
  - {name: paper-32x5, overrides: [memory.codebook.k1=32, memory.codebook.k2=5]}
  - {name: k1-64, overrides: [memory.codebook.k1=64]}
  - {name: k1-128, overrides: [memory.codebook.k1=128]}
  - {name: nms-0, overrides: [localize.lagmemo.nms_radius=0.0]}
  - {name: assoc-0.3, overrides: [memory.association.threshold=0.3]}
  - {name: location-mode, overrides: [localize.lagmemo.location=mode]}
